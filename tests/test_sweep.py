"""Sweeps: pipeline files, cell expansion, ids predicted up front, executors, failures, estimates.

A tiny pipeline (a 30-episode teacher, a one-iteration tree, 8-episode students) written into
tmp_path keeps every sweep to seconds. What is checked is behaviour: the planned ids are the ids
the stages build, the local pool (1 and 2 jobs) and Ray give the same ids and bytes, a finished
pipeline does no work, a failing cell stops nothing else, the dry run prices the cells from the
store, and malformed files give one line naming the file, the key and the fix.
"""

from __future__ import annotations

import dataclasses
import re
import sys
from pathlib import Path

import pytest

import eaa_cli.sweep as sweep
from eaa_cli.errors import ConfigError, UnknownNameError
from eaa_cli.pipelines import Plan, load_pipeline, plan, resolve_pipeline
from eaa_cli.store import ArtifactStore
from eaa_cli.sweep import build_seconds, estimate, run_plan

SCALES = """
[paper]
description = "paper"
[quick]
description = "quick"
"""

TINY = """
[figure]
id = "tiny"
title = "tiny"
smooth = 0

[teachers.t]
env = "usar-4room-norubble"
seed = 0
episodes = { quick = 30, paper = 40 }
eval_every = 15
eval_episodes = 2

[trees.t]
teacher = "t"
iterations = 1
samples = 200
teacher_episodes = 4
rollouts = 2
heldout_episodes = 2
eval_episodes = 2

[students.s]
teacher = "t"
tree = "t"
seeds = 2
episodes = 8
eval_every = 4
eval_episodes = 2
budget = 40

[[panels]]
title = "tiny {heuristic}"
students = "s"
per_heuristic = ["early"]
series = [
  { label = "EAA-{H}", method = "eaa", seeds = [0] },
  { label = "AA-{H}", method = "aa", seeds = [1] },
]

[[panels]]
title = "later"
series = [ { label = "LtT", method = "ltt", teacher = "t", needs = "#9 (Learn to Teach)" } ]
"""


def write(directory: Path, text: str = TINY, name: str = "tiny.toml") -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "scales.toml").write_text(SCALES)
    path = directory / name
    path.write_text(text)
    return path


def hashes(store: ArtifactStore) -> dict[str, dict[str, str]]:
    """id -> {payload: sha256} of every artefact (events.mcap carries wall time in metadata)."""
    return {
        m.id: {p: o["sha256"] for p, o in m.outputs.items() if p != "events.mcap"}
        for m in store.list()
    }


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ArtifactStore, Plan]:
    """The tiny pipeline built in this process (jobs=1)."""
    root = tmp_path_factory.mktemp("sweep")
    path = write(root / "pipes")
    store = ArtifactStore(root / "store")
    the_plan = plan([path], "quick", store)
    report = run_plan(the_plan, store, jobs=1)
    assert report.ok and report.count("built") == 4
    return path, store, the_plan


def test_plan_expands_cells_and_predicts_the_stage_ids(built) -> None:
    path, store, the_plan = built
    # teacher, tree, EAA seed 0, AA seed 1; the LtT cell is missing (#9)
    assert the_plan.counts() == {
        "finished": 0,
        "todo": 4,
        "missing": 1,
        "invalid": 0,
        "blocked": 0,
    }
    kinds = [pc.cell.kind for pc in the_plan.by_status("todo")]
    assert kinds == ["teacher", "tree", "run", "run"]
    # every id predicted before anything ran is the id the stage built
    predicted = {pc.id for pc in the_plan.by_status("todo")}
    assert predicted == {m.id for m in store.list()}
    run = store.resolve("quick-run-s-aa-early-s1", kind="run")
    assert run.inputs == [store.resolve("quick-teacher-t").id]  # AA reads no tree
    assert run.config["seed"] == 1 and run.config["budget"] == 40
    missing = the_plan.by_status("missing")[0]
    assert missing.reason == "needs #9 (Learn to Teach)" and missing.id is None


BASELINES = TINY.replace(
    '[[panels]]\ntitle = "later"',
    '[[panels]]\ntitle = "baselines"\nstudents = "s"\nseries = [\n'
    '  { label = "Reusing budget", method = "reuse-budget", seeds = [0] },\n'
    '  { label = "No advice", method = "none", seeds = [0] },\n]\n\n'
    '[[panels]]\ntitle = "later"',
)


def test_baseline_cells_read_no_tree_and_are_the_hand_built_runs(tmp_path, cli) -> None:
    path = write(tmp_path / "pipes", BASELINES)
    store = ArtifactStore(tmp_path / "store")
    the_plan = plan([path], "quick", store)
    assert run_plan(the_plan, store, jobs=1).ok
    teacher, tree = store.resolve("quick-teacher-t").id, store.resolve("quick-tree-t").id
    inputs = {
        pc.cell.name: store.resolve(pc.id, kind="run").inputs
        for pc in the_plan.by_status("todo")
        if pc.cell.kind == "run"
    }
    # the memory baselines and no advice never read the students' tree, so their cells take
    # only the teacher; EAA reads it, and AA (its teacher's network advising) does not
    assert inputs["run s reuse-budget s0"] == [teacher]
    assert inputs["run s none s0"] == [teacher]
    assert inputs["run s eaa-early s0"] == [teacher, tree]
    assert inputs["run s aa-early s1"] == [teacher]
    # `eaa advise` without --tree is the sweep's cell: it finds the run instead of building one
    args = ["advise", "--teacher", "quick-teacher-t", "--method", "reuse-budget", "--seed", "0"]
    args += ["--episodes", "8", "--budget", "40", "--eval-every", "4", "--eval-episodes", "2"]
    result = cli(*args, "--json", store=tmp_path / "store")
    assert result.exit_code == 0, result.output
    cell_id = store.resolve("quick-run-s-reuse-budget-s0", kind="run").id
    assert cell_id in result.output
    assert len(store.list(kind="run")) == 4


def test_rerun_of_a_finished_pipeline_does_no_work(built, monkeypatch) -> None:
    path, store, _ = built
    before = hashes(store)

    def boom(task):
        raise AssertionError(f"{task.name} was run again")

    monkeypatch.setattr(sweep, "run_cell", boom)
    again = plan([path], "quick", store)
    assert again.counts()["finished"] == 4 and again.counts()["todo"] == 0
    report = run_plan(again, store, jobs=1)
    assert report.ok and report.outcomes == {}
    assert hashes(store) == before


def test_local_pool_with_two_jobs_gives_the_same_ids_and_bytes(built, tmp_path) -> None:
    path, store, _ = built
    other = ArtifactStore(tmp_path / "store2")
    report = run_plan(plan([path], "quick", other), other, executor="local", jobs=2)
    assert report.ok and report.count("built") == 4 and report.jobs == 2
    assert hashes(other) == hashes(store)


def test_ray_gives_the_same_ids_and_bytes(built, tmp_path) -> None:
    pytest.importorskip("ray")
    path, store, _ = built
    other = ArtifactStore(tmp_path / "store-ray")
    report = run_plan(plan([path], "quick", other), other, executor="ray", jobs=2)
    assert report.ok and report.count("built") == 4
    assert {o.status for o in report.outcomes.values()} == {"built"}
    assert hashes(other) == hashes(store)


def test_slurm_local_cluster_gives_the_same_ids_and_bytes(built, tmp_path) -> None:
    """Every cell is a submitit job (here subprocesses of this machine, as on SLURM nodes)."""
    pytest.importorskip("submitit")
    from eaa_cli.stages.executors import SlurmConfig

    path, store, _ = built
    other = ArtifactStore(tmp_path / "store-slurm")
    slurm = SlurmConfig(cluster="local", folder=str(tmp_path / "logs"))
    report = run_plan(plan([path], "quick", other), other, executor="slurm", jobs=2, slurm=slurm)
    assert report.ok and report.count("built") == 4 and report.jobs == 2
    assert report.executor == "slurm"
    assert hashes(other) == hashes(store)
    [run_dir] = (tmp_path / "logs").iterdir()  # one folder per sweep, 4 jobs' logs in it
    assert len(list(run_dir.glob("*_0_log.err"))) == 4


def test_slurm_executor_errors_are_one_line_before_any_work(
    built, tmp_path, monkeypatch, cli
) -> None:
    from eaa_cli.stages import executors

    path, _, _ = built
    store = tmp_path / "s"
    sweep_slurm = ["sweep", str(path), "--scale", "quick", "--executor", "slurm"]

    def one_line(args, message, code=2):
        result = cli(*args, store=store)
        assert result.exit_code == code, result.output
        assert result.stderr.strip() == f"error: {message}"
        assert "Traceback" not in result.output
        assert not store.exists()  # nothing planned, aliased or built

    monkeypatch.setattr(executors.shutil, "which", lambda name: None)  # a machine without SLURM
    one_line(
        sweep_slurm,
        "`sbatch` not found on the PATH; run on a SLURM login node, or pass --slurm-cluster local "
        "to run the jobs as subprocesses here",
    )
    local = [*sweep_slurm, "--slurm-cluster", "local"]
    one_line(
        [*local, "--slurm-option", "partition:cpu"],
        "--slurm-option 'partition:cpu' is not KEY=VALUE; pass e.g. --slurm-option partition=cpu "
        "or --slurm-option time=120",
    )
    result = cli(*local, "--slurm-option", "acount=proj", store=store)
    assert result.exit_code == 2 and not store.exists()
    assert result.stderr.startswith(
        "error: --slurm-option acount: unknown SLURM parameter 'acount'. Did you mean 'account'?"
    )
    one_line(
        ["sweep", str(path), "--slurm-option", "partition=cpu"],
        "--slurm-option applies to --executor slurm only; pass --executor slurm or drop it",
    )
    monkeypatch.setitem(sys.modules, "submitit", None)  # `import submitit` now raises ImportError
    one_line(
        local,
        "submitit is not installed; install the [slurm] extra (`pip install -e '.[slurm]'`) or "
        "use --executor local",
        code=1,  # a user error, as Ray's: exit 1
    )


FAILING = TINY.replace(
    '[teachers.t]\nenv = "usar-4room-norubble"',
    '[teachers.bad]\nenv = "usar-4room-norubble"\nepisodes = 30\n'
    "env_overrides = { n_rubble = 99 }\n"
    '\n[trees.bad]\nteacher = "bad"\n\n[teachers.t]\nenv = "usar-4room-norubble"',
).replace(
    '[[panels]]\ntitle = "later"',
    '[[panels]]\ntitle = "bad"\nseries = [\n'
    '  { label = "bad teacher", method = "eaa", teacher = "bad", tree = "bad" },\n'
    '  { label = "bad budget", method = "aa", teacher = "t", budget = -1 },\n'
    '  { label = "no tree", method = "aa", teacher = "t", teacher_mode = "tree" },\n]\n\n'
    '[[panels]]\ntitle = "later"',
)


def test_a_failing_cell_does_not_stop_the_others(tmp_path, cli) -> None:
    path = write(tmp_path / "pipes", FAILING)
    store = ArtifactStore(tmp_path / "store")
    the_plan = plan([path], "quick", store)
    # values the stages refuse are found before anything runs; what reads them is blocked
    assert [pc.reason for pc in the_plan.by_status("invalid")] == [
        "teacher bad: 'n_rubble' must be None or an int in [0, 4] for layout '4room'; got 99.",
        "run t aa s0 (bad budget): 'budget' must be an int >= 0; got -1.",
    ]
    assert [pc.reason for pc in the_plan.by_status("blocked")] == [
        "reads teacher bad, which is invalid",
        "reads teacher bad, which is invalid",
    ]
    # the tree-mode AA run without a tree fails inside its stage, at run time
    wide = {"COLUMNS": "250"}  # the title below must fit on one line
    result = cli(
        "sweep", str(path), "--scale", "quick", "--jobs", "1", store=tmp_path / "store", env=wide
    )
    assert result.exit_code == 1
    assert "Traceback" not in result.output
    assert "invalid: teacher bad: 'n_rubble' must be None or an int in [0, 4]" in result.output
    assert "blocked: reads teacher bad, which is invalid" in result.output
    assert (
        "FAILED   run t aa s0 (no tree): teacher_mode 'tree' needs a tree; pass --tree"
        in result.output
    )
    # the summary's title keeps the pipeline's whole path on one line (not wrapped to the table)
    assert f"sweep {path} (quick scale)" in result.output.splitlines()
    # everything else was built: the good teacher, its tree, EAA s0 and AA s1
    kinds = sorted(m.kind for m in store.list())
    assert kinds == ["run", "run", "teacher", "tree"]
    teacher = store.resolve("quick-teacher-t")
    assert teacher.kind == "teacher"
    # each built cell's line: name, id, wall time and (in brackets) its build's CPU time
    built = [line for line in result.output.splitlines() if line.startswith("built    ")]
    assert len(built) == 4
    assert re.fullmatch(
        rf"built    teacher t  {teacher.id}  [0-9.]+ (s|min) \(CPU [0-9.]+ (s|min)\)",
        next(line for line in built if " teacher t " in line),
    )


def test_failed_and_dead_slurm_jobs_are_failed_cells(tmp_path, monkeypatch, cli) -> None:
    """On submitit's local cluster: a cell whose stage refuses its config fails with its one
    line; a job whose process dies fails with a line naming the job and its log, and the cells
    that read it are skipped; the rest is built."""
    pytest.importorskip("submitit")
    path = write(tmp_path / "pipes", FAILING)

    def kill_the_tree(task):  # runs in the job's process, where run_cell is the real one
        import os

        import eaa_cli.sweep

        if task.stage == "distill":
            os._exit(9)  # as the OOM killer would
        return eaa_cli.sweep.run_cell(task)

    monkeypatch.setattr(sweep, "run_cell", kill_the_tree)
    args = ["sweep", str(path), "--scale", "quick", "--executor", "slurm", "--jobs", "2"]
    args += ["--slurm-cluster", "local", "--slurm-folder", str(tmp_path / "logs")]
    result = cli(*args, store=tmp_path / "store")
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    failed = sorted(line for line in result.stderr.splitlines() if line.startswith("FAILED"))
    assert failed[0] == (
        "FAILED   run t aa s0 (no tree): teacher_mode 'tree' needs a tree; pass --tree"
    )
    assert failed[1].startswith("FAILED   tree t: submitit local job ")
    assert "ended without a result; see its log " in failed[1]
    assert Path(failed[1].rsplit(" ", 1)[1]).is_file()
    assert "SKIPPED  run s eaa-early s0: reads tree t, which failed" in result.stderr
    # the AA run reads no tree, so it is built anyway
    assert sorted(m.kind for m in ArtifactStore(tmp_path / "store").list()) == ["run", "teacher"]


def test_cells_that_read_a_failed_cell_are_skipped(tmp_path, monkeypatch) -> None:
    path = write(tmp_path / "pipes")
    store = ArtifactStore(tmp_path / "store")
    real = sweep.run_cell

    def fail_the_tree(task):
        if task.stage == "distill":
            return sweep.CellOutcome(task.key, task.name, "failed", error="disk full")
        return real(task)

    monkeypatch.setattr(sweep, "run_cell", fail_the_tree)
    ended = []
    report = run_plan(
        plan([path], "quick", store), store, jobs=1, progress=lambda p: ended.append(p)
    )
    statuses = {o.name: (o.status, o.error) for o in report.outcomes.values()}
    assert statuses == {
        "teacher t": ("built", None),
        "tree t": ("failed", "disk full"),
        "run s eaa-early s0": ("skipped", "reads tree t, which failed"),
        "run s aa-early s1": ("built", None),  # AA reads no tree
    }
    assert not report.ok
    last = ended[-1]
    assert (last.total, last.done, last.failed, last.skipped, last.running) == (4, 4, 1, 1, ())
    assert sorted(m.kind for m in store.list()) == ["run", "teacher"]


def test_a_failed_teacher_skips_its_tree_and_every_run_once(tmp_path, monkeypatch) -> None:
    path = write(tmp_path / "pipes")
    store = ArtifactStore(tmp_path / "store")

    def fail_the_teacher(task):
        assert task.stage == "train-teacher", f"{task.name} ran after its teacher failed"
        return sweep.CellOutcome(task.key, task.name, "failed", error="killed")

    monkeypatch.setattr(sweep, "run_cell", fail_the_teacher)
    report = run_plan(plan([path], "quick", store), store, jobs=1)
    # the runs read both the teacher and the tree: each is skipped once
    assert {o.name: o.status for o in report.outcomes.values()} == {
        "teacher t": "failed",
        "tree t": "skipped",
        "run s eaa-early s0": "skipped",
        "run s aa-early s1": "skipped",
    }
    assert report.count("skipped") == 3


def test_dry_run_prices_the_cells_from_the_store(built, tmp_path, cli) -> None:
    path, store, _ = built
    # an empty store: nothing is built, the estimate comes from the rate table
    empty = tmp_path / "empty"
    result = cli("sweep", str(path), "--scale", "quick", "--dry-run", store=empty)
    assert result.exit_code == 0, result.output
    assert "0 finished, 4 to do, 1 missing, 0 invalid, 0 blocked" in result.output
    assert "missing: 1 cell (needs #9 (Learn to Teach))" in result.output
    assert "estimate: quick scale: 4 cells to build" in result.output
    assert "0 of 4 priced from comparable" in result.output
    assert "estimate: paper scale: 4 cells to build" in result.output  # paper: 40 episodes
    assert not empty.exists()
    # the built store: the paper-scale teacher (40 episodes) is priced by the quick one's rate
    paper = plan([path], "paper", store)
    est = estimate(paper, store, jobs=2)
    teacher = next(pc for pc in paper.by_status("todo") if pc.cell.kind == "teacher")
    quick_teacher = store.resolve("quick-teacher-t")
    assert quick_teacher.cpu_time_s is not None
    rate = (30 + 3 * 2) / quick_teacher.cpu_time_s  # 30 episodes + 3 evaluations of 2
    assert teacher.estimate_source == "store"
    assert teacher.estimate_s == pytest.approx((40 + 3 * 2) / rate)
    assert est.cell_s == pytest.approx(sum(pc.estimate_s for pc in paper.by_status("todo")))
    assert est.wall_s == pytest.approx(max(est.cell_s / 2, est.critical_path_s))
    assert est.all_cell_s >= est.cell_s  # plus nothing finished at paper scale yet


def test_cells_are_priced_from_cpu_time_else_wall_time(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path / "s")
    with store.build(
        kind="teacher", stage="train-teacher", config={"seed": 0}, inputs=[], seed=0, command=[]
    ) as b:
        (b.dir / "x").write_bytes(b"x")
        b.wall_time_s = 30.0  # a cell that waited for its core: wall time 30 s
    m = store.resolve(b.id)
    assert m.cpu_time_s is not None and m.cpu_time_s < 30.0
    assert build_seconds(m) == m.cpu_time_s
    before = dataclasses.replace(m, cpu_time_s=None)  # a manifest of an older store
    assert build_seconds(before) == 30.0
    assert build_seconds(dataclasses.replace(before, wall_time_s=None)) == 0.0


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "episodes = { quick = 30, paper = 40 }",
            "episode = 30",
            "tiny.toml: [teachers.t] has unknown key 'episode'. Did you mean 'episodes'?",
        ),
        (
            'teacher = "t"\ntree = "t"\nseeds',
            'teacher = "tt"\ntree = "t"\nseeds',
            "tiny.toml: [students.s] teacher = 'tt' names no [teachers.tt] (did you mean 't'?); "
            "declared: t",
        ),
        (
            "episodes = { quick = 30, paper = 40 }",
            "episodes = { quik = 30, paper = 40 }",
            "tiny.toml: [teachers.t].episodes has scale 'quik' (did you mean 'quick'?), which "
            "scales.toml does not declare; use one of paper, quick",
        ),
        ("[figure]", "[figure", "tiny.toml: invalid TOML ("),
        (
            'env = "usar-4room-norubble"\n',
            "",
            "tiny.toml: [teachers.t] has no 'env'; add env =",
        ),
        (
            "seeds = 2",
            "seeds = [0, 0]",
            "tiny.toml: [students.s] seeds must be a count >= 1 (seeds 0..n-1) or a list",
        ),
        (
            'title = "later"',
            'title = "later"\ncolour = "red"',
            "tiny.toml: [[panels]] #2 has unknown key 'colour'.",
        ),
        (
            "seeds = 2",
            "seeds = 2\nsource_episodes = 100",
            "tiny.toml: [students.s] has 'source_episodes', which only stage 'transfer' (method "
            "'continue') reads; remove it or set stage = \"transfer\"",
        ),
    ],
)
def test_bad_pipeline_files_give_one_line(tmp_path, old, new, message, cli) -> None:
    assert old in TINY
    path = write(tmp_path / "pipes", TINY.replace(old, new))
    with pytest.raises(ConfigError) as info:
        load_pipeline(path)
    assert message in str(info.value)
    assert "\n" not in str(info.value)
    result = cli("sweep", str(path), "--dry-run", store=tmp_path / "store")
    assert result.exit_code == 1
    assert result.output.startswith("error: ") and message in result.output
    assert "Traceback" not in result.output


def test_unknown_method_without_needs_is_invalid_not_missing(tmp_path) -> None:
    old = 'method = "ltt", teacher = "t", needs = "#9 (Learn to Teach)"'
    path = write(tmp_path / "pipes", TINY.replace(old, 'method = "eea", teacher = "t"'))
    the_plan = plan([path], "quick", ArtifactStore(tmp_path / "store"))
    [bad] = the_plan.by_status("invalid")
    assert bad.reason.startswith("run t eea s0: unknown method 'eea'. Did you mean 'eaa'?")
    assert the_plan.counts()["missing"] == 0


def test_figure_ids_resolve_to_the_pipeline_files() -> None:
    assert resolve_pipeline("fig4").name == "fig4.toml"
    with pytest.raises(UnknownNameError, match="no pipeline file or figure 'fig44'. Did you mean"):
        resolve_pipeline("fig44")


def test_the_paper_pipelines_declare_every_figure(tmp_path) -> None:
    store = ArtifactStore(tmp_path / "empty")
    paths = [resolve_pipeline(f"fig{n}") for n in (4, 5, 6, 7)]
    paper = plan(paths, "paper", store)
    fig4 = paper.figures[0]
    assert len(fig4.panels) == 20  # 5 rows (4-room without and with rubble) x 4 heuristics
    assert [s.label for s in fig4.panels[0].series] == ["EAA-E", "AA-E"]

    def todo(the_plan: Plan) -> dict[str, int]:
        out: dict[str, int] = {}
        for pc in the_plan.by_status("todo"):
            if "hfo" not in pc.cell.name:  # HFO 2v2 (#8) is counted once it exists
                out[pc.cell.stage] = out.get(pc.cell.stage, 0) + 1
        return out

    # teachers: pacman, 4-room, 14-room, 4-room no rubble. advise: fig4 Pac-Man 8 x 3 seeds and
    # USAR 8 x 5 seeds three times (4-room without and with rubble, 14-room); fig5 the three
    # reuse baselines on Pac-Man (3 seeds) and 14-room (5) and Learn to Teach on 14-room (5,
    # reading one train-ltt cell), its EAA-Median reusing fig4's EAA runs; fig7 the 5 source EAA
    # runs. transfer: fig6's 13 distinct series (panel (c) shares EAA-M with (a) and (b)) and
    # fig7's 2, x 5 seeds
    assert todo(paper) == {
        "train-teacher": 4,
        "distill": 4,
        "advise": 24 + 40 + 40 + 40 + 3 * 3 + 3 * 5 + 5 + 5,
        "transfer": 13 * 5 + 2 * 5,
        "train-ltt": 1,
    }
    reasons = {pc.reason for pc in paper.by_status("missing")}
    assert reasons - {"needs #8 (advising SARSA students)"} == set()
    quick = plan(paths, "quick", store)
    # every fig4 row 2 seeds (fig4, fig5); the transfer figures 3 seeds
    assert todo(quick) == {
        "train-teacher": 4,
        "distill": 4,
        "advise": 4 * 8 * 2 + 2 * 3 * 2 + 3 + 2,
        "transfer": 13 * 3 + 2 * 3,
        "train-ltt": 1,
    }


def test_ray_executor_without_ray_is_a_one_line_error(built, tmp_path, monkeypatch, cli) -> None:
    path, _, _ = built
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    result = cli("sweep", str(path), "--scale", "quick", "--executor", "ray", store=tmp_path / "s")
    assert result.exit_code == 1
    assert result.output.startswith("error: Ray is not installed; install the [ray] extra")
    assert "Traceback" not in result.output


def test_the_pacman_reference_pipeline_shares_fig5s_cells(tmp_path) -> None:
    store = ArtifactStore(tmp_path / "empty")
    alone = plan([resolve_pipeline("fig5-pacman")], "paper", store)
    stages = [pc.cell.stage for pc in alone.by_status("todo")]
    assert stages.count("train-teacher") == 1 and stages.count("distill") == 1
    assert stages.count("train-ltt") == 1
    # EAA with 4 heuristics, 3 memory baselines, LtT, random, none x 3 seeds
    assert stages.count("advise") == 10 * 3
    papers = plan([resolve_pipeline(f"fig{n}") for n in (4, 5)], "paper", store)
    # cell keys are content keys, so they compare across plans
    in_papers = {pc.cell.key for pc in papers.by_status("todo")}
    added = [pc.cell for pc in alone.by_status("todo") if pc.cell.key not in in_papers]
    # only LtT (its teacher and 3 students), random and no advice are new; the rest: Fig. 4/5 cells
    assert sorted(c.stage for c in added) == ["advise"] * 9 + ["train-ltt"]


def test_a_killed_driver_takes_its_pool_workers_with_it(tmp_path) -> None:
    """SIGKILL of the process that owns a local pool (e.g. `eaa sweep --jobs 2`) ends its
    workers too, instead of leaving them to finish their cells."""
    import os
    import signal
    import subprocess
    import sys
    import time

    script = Path(__file__).with_name("_pool_driver.py")
    driver = subprocess.Popen([sys.executable, str(script), str(tmp_path)])
    pid_file = tmp_path / "worker.pid"
    try:
        deadline = time.monotonic() + 60
        while not pid_file.exists():
            assert driver.poll() is None, "the driver exited early"
            assert time.monotonic() < deadline, "the worker did not start in 60 s"
            time.sleep(0.05)
        worker = int(pid_file.read_text())
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait(timeout=10)
        deadline = time.monotonic() + 20
        while True:
            try:
                os.kill(worker, 0)  # still there?
            except ProcessLookupError:
                break
            if time.monotonic() > deadline:
                os.kill(worker, signal.SIGKILL)
                raise AssertionError("the pool worker outlived its killed driver by 20 s")
            time.sleep(0.1)
    finally:
        driver.kill()


def test_an_unreachable_ray_address_is_a_prompt_one_line_error(built, tmp_path, cli) -> None:
    """Nothing listens on the port: the sweep says so at once, naming the address."""
    import socket

    path, _, _ = built
    with socket.socket() as s:  # a port that was free a moment ago, and is closed now
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"127.0.0.1:{port}"
    args = ["sweep", str(path), "--executor", "ray", "--address", address]
    result = cli(*args, store=tmp_path / "s")
    assert result.exit_code == 1, result.output
    assert result.stderr.strip().startswith(f"error: cannot reach the Ray cluster at '{address}'")
    assert "check --address" in result.stderr  # before Ray is even imported (it is not here)


def test_an_evaluation_episode_costs_a_fraction_of_a_training_one_where_games_are_batched() -> None:
    from dataclasses import asdict

    from eaa_cli.stages.advise import AdviseConfig
    from eaa_cli.sweep import EVAL_EPISODE_COST, work_units

    def doc(method: str, family: str, learner: str) -> dict:
        config = AdviseConfig(method=method, episodes=600, eval_every=3, eval_episodes=20)
        return {**config.to_dict(family, learner), "settings": asdict(config.settings(family))}

    points = 600 // 3 + 1
    assert EVAL_EPISODE_COST["coma"] == 0.05
    eaa = work_units("advise", doc("eaa", "4room", "coma"))
    assert eaa == pytest.approx(600 + points * 20 * 2 * 0.05)  # the policy and deployed curves
    aa = work_units("advise", doc("aa", "4room", "coma"))
    assert aa == pytest.approx(600 + points * 20 * 0.05)  # one curve
    sarsa = work_units("advise", doc("eaa", "hfo", "sarsa"))
    assert sarsa == pytest.approx(600 + points * 20 * 2 * EVAL_EPISODE_COST["sarsa"])
    assert 0.05 < EVAL_EPISODE_COST["sarsa"] < 1.0  # batched, but the simulator's cycles are not


def test_a_nested_config_table_changes_only_the_fields_it_names() -> None:
    """``coma = {...}`` in a pipeline keeps the stage's other COMA defaults, as ``--set`` does:
    advise's ADVISED_COMA, a transfer cell's per-method one."""
    import dataclasses

    from eaa_cli.pipelines.files import make_config
    from eaa_cli.stages.advise import ADVISED_COMA, TRANSFER_COMA, AdviseConfig
    from eaa_cli.stages.transfer import CONTINUE_COMA, TransferConfig

    a = make_config(AdviseConfig, {"coma": {"advice_replay": 5, "lr_actor": 1}}, "students.x")
    assert a.coma == dataclasses.replace(ADVISED_COMA, advice_replay=5, lr_actor=1.0)
    assert a.coma.guided_imitation == 1.0 and a.coma.guided_advantage == "nonnegative"
    rubble = {"target_env": "usar-4room-rubble3"}
    t = make_config(
        TransferConfig, {**rubble, "method": "continue", "coma": {"td_lambda": 0.5}}, "s"
    )
    assert t.coma == dataclasses.replace(CONTINUE_COMA, td_lambda=0.5)
    e = make_config(TransferConfig, {**rubble, "coma": {"td_lambda": 0.5}}, "s")
    assert e.coma == dataclasses.replace(TRANSFER_COMA, td_lambda=0.5)
    with pytest.raises(ConfigError, match="unknown option 'lr' for students.x.coma"):
        make_config(AdviseConfig, {"coma": {"lr": 1}}, "students.x")


def test_a_scale_rate_prices_the_cells_of_its_scale(tmp_path) -> None:
    """Paper-scale Pac-Man students play longer episodes than the quick ones: their cells are
    priced by SCALE_RATES, the quick ones by RATES."""
    from eaa_cli.sweep import RATES, SCALE_RATES, work_units

    fig5 = Path(__file__).resolve().parents[1] / "pipelines" / "fig5.toml"
    store = ArtifactStore(tmp_path / "empty")
    for scale in ("paper", "quick"):
        the_plan = plan([fig5], scale, store)
        estimate(the_plan, store)
        cell = next(
            pc
            for pc in the_plan.by_status("todo")
            if pc.cell.stage == "advise"
            and pc.doc is not None
            and pc.doc["env"] == "pacman-classic"
        )
        assert cell.doc is not None and cell.estimate_source == "table"
        rate = SCALE_RATES.get(
            ("advise", "pacman-classic", scale), RATES[("advise", "pacman-classic")]
        )
        assert cell.estimate_s == pytest.approx(work_units("advise", cell.doc) / rate)
    assert SCALE_RATES[("advise", "pacman-classic", "paper")] < RATES[("advise", "pacman-classic")]
