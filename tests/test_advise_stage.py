"""The advise stage: run artefact contents, event log = counters, budget, determinism, errors."""

from __future__ import annotations

import dataclasses
import json

import pytest

from eaa_cli.errors import ConfigError, UnknownNameError
from eaa_cli.events import read_events, summarize
from eaa_cli.stages.advise import AdviseConfig, advise, area_under_curve, check_inputs
from eaa_cli.stages.distill import DistillConfig, distill, load_tree
from eaa_cli.stages.teachers import load_teacher
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher
from eaa_cli.store import ArtifactStore

SMALL = {"episodes": 60, "eval_every": 20, "eval_episodes": 3}


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> ArtifactStore:
    """A tmp store with a tiny teacher (1000 episodes) and its tree (2 VIPER iterations)."""
    st = ArtifactStore(tmp_path_factory.mktemp("store"))
    teacher = train_teacher(TrainTeacherConfig(episodes=1000, eval_every=1000, eval_episodes=5), st)
    st.set_name("tiny-teacher", teacher.id)
    distill(
        DistillConfig(
            iterations=2,
            samples=1000,
            teacher_episodes=20,
            rollouts=10,
            heldout_episodes=10,
            eval_episodes=10,
        ),
        teacher.id,
        st,
        name="tiny-tree",
    )
    return st


def _run(store: ArtifactStore, **kw):
    return advise(AdviseConfig(**{**SMALL, **kw}), "tiny-teacher", "tiny-tree", store)


def _curves(store: ArtifactStore, manifest) -> dict:
    return json.loads(store.file(manifest, "curves.json").read_text())


def test_run_artefact_and_event_log_match_the_counters(store: ArtifactStore) -> None:
    m = _run(store, heuristic="early", budget=150)
    assert m.kind == "run" and m.inputs == [
        store.resolve("tiny-teacher").id,
        store.resolve("tiny-tree").id,
    ]
    assert {"curves.json", "events.mcap", "internal_model.json", "student.pt"} <= set(m.outputs)
    s = summarize(store.file(m, "events.mcap"))
    assert s["complete"] and s["n_episodes"] == 60
    assert s["counts"]["/advice"] == m.metrics["n_advice"] == 150 - m.metrics["budget_left"]
    assert s["counts"]["/explanation"] == m.metrics["n_explanations"] == s["explanations_stored"]
    assert s["explanations_attached"] == m.metrics["n_explanations"]
    assert s["counts"]["/reuse"] == m.metrics["n_reuse"]
    assert s["counts"]["/eval"] == 2 * 4  # deployed + policy at episodes 0, 20, 40, 60
    curves = _curves(store, m)
    assert [p["episode"] for p in curves["points"]] == [0, 20, 40, 60]
    training = curves["training"]
    assert sum(training["n_advice"]) == m.metrics["n_advice"]
    assert sum(training["n_reuse"]) == m.metrics["n_reuse"]
    assert curves["points"][-1]["n_advice"] == m.metrics["n_advice"]
    # the internal model JSON holds what the metrics report
    models = json.loads(store.file(m, "internal_model.json").read_text())
    for doc in models["models"]:
        assert doc["n_nodes"] == m.metrics[f"internal_model_size_{doc['agent']}"]
    received = sum(d["n_received"] for d in models["models"])
    assert received == m.metrics["n_explanations"]


@pytest.mark.parametrize("method", ["eaa", "aa", "none"])
def test_curves_report_how_own_advised_and_reused_steps_entered_the_updates(
    store: ArtifactStore, method: str
) -> None:
    m = _run(store, heuristic="early", budget=150, method=method)
    points = _curves(store, m)["points"]
    windows = [p["learning"] for p in points[1:]]  # every window after episode 0 has updates
    assert len(windows) == 3 and "learning" not in points[0]
    rows = {
        src: sum(w.get(src, {}).get("rows", 0.0) for w in windows)
        for src in ("own", "advice", "reuse")
    }
    # each advised / reused (agent, step) pair is one guided row of one update
    assert rows["advice"] == m.metrics["n_advice"]
    assert rows["reuse"] == m.metrics["n_reuse"]
    assert sum(rows.values()) == m.metrics["env_steps"] * 2
    assert (rows["advice"] > 0) == (method != "none")
    assert (rows["reuse"] > 0) == (method == "eaa")
    for w in windows:
        sources = [w[src] for src in ("own", "advice", "reuse") if src in w]
        assert sum(v["share"] for v in sources) == pytest.approx(1.0)
        for stats in sources:
            assert 0.0 <= stats["negative"] <= 1.0 and 0.0 <= stats["agree"] <= 1.0
            assert 0.0 < stats["pi_taken"] <= 1.0
        if "replay" in w:  # the default advice replay: its rows are advised rows seen again
            assert method != "none" and w["replay"]["rows"] > 0
            assert 0.0 <= w["replay"]["agree"] <= 1.0
    if method != "none":  # the default: a guided row's weight is max(A, 0) + 1
        for w in windows:
            for src in ("advice", "reuse"):
                if src in w:
                    assert w[src]["weight"] >= -1e-6
                    assert w[src]["weight"] >= w[src]["advantage"] - 1e-6
                    # + 1 exactly on the rows whose action was not yet the greedy one
                    lower = w[src]["advantage"] + (1.0 - w[src]["agree"])
                    assert w[src]["weight"] >= lower - 1e-6
                    assert w[src]["weight"] >= 1.0 - 1e-6  # until "always": + 1 on every row


def test_the_original_update_is_one_option_away_and_changes_the_id(store: ArtifactStore) -> None:
    from eaa_cli.learners.coma import ComaConfig
    from eaa_cli.stages.advise import ADVISED_COMA

    assert ADVISED_COMA.guided_imitation == 1.0
    assert ADVISED_COMA.guided_advantage == "nonnegative"
    assert ADVISED_COMA.guided_imitation_until == "always"
    advised = _run(store, heuristic="early", budget=150)
    original = _run(store, heuristic="early", budget=150, coma=ComaConfig())
    assert advised.id != original.id
    assert "guided_imitation" not in original.config["coma"]
    assert advised.config["coma"]["guided_imitation"] == 1.0
    w = _curves(store, original)["points"][1]["learning"]["advice"]
    assert w["weight"] == pytest.approx(w["advantage"])  # the plain counterfactual advantage


def test_advice_replay_keeps_imitating_the_advised_steps_after_the_budget_is_spent(
    store: ArtifactStore,
) -> None:
    import dataclasses

    from eaa_cli.stages.advise import ADVISED_COMA

    replay = dataclasses.replace(ADVISED_COMA, advice_replay=100)
    m = _run(store, heuristic="early", budget=40, method="aa", coma=replay)
    curves = _curves(store, m)
    assert curves["budget_exhaustion_episode"] is not None
    assert curves["budget_exhaustion_episode"] <= 20  # so the later windows have no advice
    assert m.config["coma"]["advice_replay"] == 100
    windows = [p["learning"] for p in curves["points"][1:]]
    for w in windows[1:]:
        assert "advice" not in w  # no fresh advice any more, yet the replay goes on
        assert w["replay"]["rows"] > 0 and 0.0 <= w["replay"]["agree"] <= 1.0
    # over the run the replayed rows are the stored advised ones, many times over
    assert sum(w["replay"]["rows"] for w in windows) > m.metrics["n_advice"]
    off = dataclasses.replace(ADVISED_COMA, advice_replay=0)
    plain = _run(store, heuristic="early", budget=40, method="aa", coma=off)
    assert plain.id != m.id
    assert "advice_replay" not in plain.config["coma"]  # 0: the id of a run before replay
    assert all("replay" not in p.get("learning", {}) for p in _curves(store, plain)["points"])
    # the default replays the last 1,000 advised episodes: the same run as asking for them
    default = _run(store, heuristic="early", budget=40, method="aa")
    assert ADVISED_COMA.advice_replay == 1000 and default.config["coma"]["advice_replay"] == 1000
    thousand = dataclasses.replace(ADVISED_COMA, advice_replay=1000)
    assert _run(store, heuristic="early", budget=40, method="aa", coma=thousand).id == default.id


def test_budget_reaches_exactly_zero_and_the_exhaustion_episode_is_recorded(
    store: ArtifactStore,
) -> None:
    m = _run(store, heuristic="early", method="aa", budget=40)
    curves = _curves(store, m)
    left = curves["training"]["budget_left"]
    assert min(left) == 0 and m.metrics["budget_left"] == 0 and m.metrics["n_advice"] == 40
    first_zero = left.index(0) + 1
    assert curves["budget_exhaustion_episode"] == m.metrics["budget_exhaustion_episode"]
    assert m.metrics["budget_exhaustion_episode"] == first_zero
    # early + AA: every (agent, step) is advised until the budget is gone
    lengths = curves["training"]["length"]
    assert (
        sum(2 * n for n in lengths[: first_zero - 1])
        < 40
        <= sum(2 * n for n in lengths[:first_zero])
    )
    # evaluation spends nothing: the budget at each point is the training budget at that episode
    for p in curves["points"][1:]:
        assert p["budget_left"] == left[p["episode"] - 1]
    # AA: no internal model, so the deployed student is its policy
    assert all(p["deployed_return"] == p["policy_return"] for p in curves["points"])
    assert m.metrics["n_explanations"] == m.metrics["n_reuse"] == 0


def test_legacy_eval_adds_a_curve_and_spends_no_budget(store: ArtifactStore) -> None:
    m = _run(store, heuristic="alternative", budget=30, legacy_eval=True)
    curves = _curves(store, m)
    assert all("legacy_return" in p for p in curves["points"])
    s = summarize(store.file(m, "events.mcap"))
    assert set(s["eval"]) == {"deployed", "legacy", "policy"}
    assert s["counts"]["/advice"] == 30 - m.metrics["budget_left"]


def test_same_seed_gives_byte_identical_events_and_curves(store: ArtifactStore) -> None:
    a = _run(store, heuristic="mistake", seed=3)
    events_a = store.file(a, "events.mcap").read_bytes()
    curves_a = store.file(a, "curves.json").read_bytes()
    b = advise(
        AdviseConfig(**SMALL, heuristic="mistake", seed=3),
        "tiny-teacher",
        "tiny-tree",
        store,
        force=True,
    )
    assert b.id == a.id
    assert store.file(b, "events.mcap").read_bytes() == events_a
    assert store.file(b, "curves.json").read_bytes() == curves_a
    other = _run(store, heuristic="mistake", seed=4)
    assert store.file(other, "events.mcap").read_bytes() != events_a


def test_events_carry_feature_names_and_the_tree_id(store: ArtifactStore) -> None:
    m = _run(store, heuristic="early", budget=20)
    tree_id = store.resolve("tiny-tree").id
    explanations = [
        e for _, e in read_events(store.file(m, "events.mcap"), topics=["/explanation"])
    ]
    assert explanations and all(e["tree_id"] == tree_id for e in explanations)
    names = set(load_tree(store, "tiny-tree").policy.feature_names)
    assert all(c["feature_name"] in names for e in explanations for c in e["conditions"])


def test_bad_input_is_one_line_errors(store: ArtifactStore) -> None:
    with pytest.raises(UnknownNameError, match="Did you mean 'mistake'"):
        AdviseConfig(heuristic="mistak")
    with pytest.raises(UnknownNameError, match="method"):
        AdviseConfig(method="eea")
    with pytest.raises(ConfigError, match="'budget' must be an int >= 0; got -5."):
        AdviseConfig(budget=-5)
    teacher, tree = load_teacher(store, "tiny-teacher"), load_tree(store, "tiny-tree")
    other_env = dataclasses.replace(tree, env_id="usar-14room")
    with pytest.raises(ConfigError, match="distilled on env usar-14room"):
        check_inputs(AdviseConfig(), teacher, other_env)
    foreign = dataclasses.replace(tree, teacher_id="0123456789ab")
    with pytest.raises(ConfigError, match="--allow-foreign-tree"):
        check_inputs(AdviseConfig(), teacher, foreign)
    check_inputs(AdviseConfig(allow_foreign_tree=True), teacher, foreign)  # accepted
    with pytest.raises(ConfigError, match="needs a tree") as missing:
        advise(AdviseConfig(**SMALL), "tiny-teacher", None, store)
    assert "\n" not in str(missing.value)


def test_area_under_curve_is_the_mean_height() -> None:
    assert area_under_curve([0, 10, 20], [0.0, 10.0, 10.0]) == pytest.approx(7.5)
    assert area_under_curve([0], [3.0]) == 3.0


# --- CLI ----------------------------------------------------------------------------------------


def test_cli_advise_and_trees_show_internal(store: ArtifactStore, cli) -> None:
    args = ["advise", "--teacher", "tiny-teacher", "--tree", "tiny-tree", "--heuristic", "early"]
    small = ["--episodes", "20", "--eval-every", "10", "--eval-episodes", "2", "--budget", "30"]
    result = cli(*args, *small, "--name", "cli-run", "--json", store=store)
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["kind"] == "run" and doc["names"] == ["cli-run"]
    assert doc["metrics"]["n_advice"] == 30 - doc["metrics"]["budget_left"]
    shown = cli("trees", "show", "cli-run", "--internal", "--agent", "medic", store=store)
    assert shown.exit_code == 0, shown.output
    size = doc["metrics"]["internal_model_size_medic"]
    assert shown.stdout.startswith(f"medic (internal model of run {doc['id']}")
    assert f"{size} nodes" in shown.stdout
    bad = cli(*args, *small[:-2], "--budget", "-3", store=store)
    assert bad.exit_code == 1
    assert bad.output.strip() == "error: 'budget' must be an int >= 0; got -3."
    unknown = cli("trees", "show", "cli-run", "--internal", "--agent", "medik", store=store)
    assert unknown.exit_code == 1 and "Did you mean 'medic'" in unknown.output


def test_logs_summary_reports_exhaustion_and_reuse_rate(store: ArtifactStore) -> None:
    aa = _run(store, heuristic="early", budget=40, method="aa")
    s = summarize(store.file(aa, "events.mcap"))
    assert s["budget_exhaustion_episode"] == aa.metrics["budget_exhaustion_episode"] is not None
    assert s["reuse_rate"] == 0.0
    eaa = _run(store, heuristic="early", budget=150)
    s = summarize(store.file(eaa, "events.mcap"))
    assert s["reuse_rate"] == pytest.approx(eaa.metrics["reuse_rate"]) and s["reuse_rate"] > 0


def test_evaluate_run_acts_as_the_deployed_student(store: ArtifactStore) -> None:
    from eaa_cli.stages.evaluate import evaluate_artifact

    m = _run(store, heuristic="early", budget=150)
    points = _curves(store, m)["points"]
    report = evaluate_artifact(store, m.id, n_episodes=5, seed=0)
    assert report.kind == "run" and report.env == "usar-4room" and len(report.returns) == 5
    again = evaluate_artifact(store, m.id, n_episodes=5, seed=0)
    assert again.returns == report.returns
    assert points[-1]["deployed_return"] >= 0.0


def test_plot_curves_writes_png_and_the_plotted_numbers(
    store: ArtifactStore, tmp_path, cli
) -> None:
    eaa = _run(store, heuristic="early", budget=150)
    aa = _run(store, heuristic="early", budget=150, method="aa")
    out = tmp_path / "fig" / "curves.png"
    result = cli("plot", "curves", eaa.id, aa.id, "--out", str(out), store=store)
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = out.with_suffix(".csv").read_text().splitlines()
    assert rows[0] == "run_id,label,episode,deployed_return"
    expected = [
        f"{m.id},{label},{p['episode']},{p['deployed_return']}"
        for m, label in ((eaa, "EAA-early (seed 0)"), (aa, "AA-early (seed 0)"))
        for p in _curves(store, m)["points"]
    ]
    assert rows[1:] == expected
    bad = cli("plot", "curves", eaa.id, "--out", str(tmp_path / "x.jpg"), store=store)
    assert (
        bad.exit_code == 1
        and bad.stderr.strip()
        == "error: 'out' must be a .png path; got " + repr(str(tmp_path / "x.jpg")) + "."
    )


def test_reuse_decay_per_follow_is_stored_only_when_chosen() -> None:
    # the default ("episode") stays out of the stored config, so older run ids are unchanged
    assert "reuse_decay_per" not in AdviseConfig().to_dict("4room", "coma")
    doc = AdviseConfig(reuse_decay=0.997, reuse_decay_per="follow").to_dict("hfo", "sarsa")
    assert doc["reuse_decay_per"] == "follow" and doc["reuse_decay"] == 0.997
    with pytest.raises(ConfigError, match="'reuse_decay_per' must be one of episode, follow"):
        AdviseConfig(reuse_decay_per="cycle")


def test_sigterm_stops_advise_cleanly(store: ArtifactStore) -> None:
    """SIGTERM unwinds like Ctrl-C: exit 130, one line, no run and no temp build left behind."""
    import signal
    import subprocess
    import sys
    import time

    def runs() -> list[str]:
        return sorted(p.name for p in (store.root / "run").glob("*"))

    before = runs()
    cmd = [sys.executable, "-m", "eaa_cli.cli", "--store", str(store.root), "advise"]
    cmd += ["--teacher", "tiny-teacher", "--tree", "tiny-tree", "--heuristic", "early"]
    cmd += ["--episodes", "1000000", "--eval-every", "1000000", "--seed", "77"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list((store.root / ".tmp").glob("*/events.mcap")):  # the run is under way
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "advise did not start its build in 60 s"
            time.sleep(0.05)
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert err.strip().splitlines()[-1] == "interrupted; nothing was stored"
    assert runs() == before
    assert not list((store.root / ".tmp").iterdir())


def test_the_deployed_student_follows_its_internal_model_as_the_decay_lets_it(store) -> None:
    """With γ = 0 the student reuses in its first training episode only; from then on the
    deployed student is its policy, at every evaluation point and in `eaa evaluate`."""
    from eaa_cli.advising.evaluation import run_eval_episode
    from eaa_cli.envs import make
    from eaa_cli.seeding import child_seed
    from eaa_cli.stages.advise import load_run
    from eaa_cli.stages.evaluate import evaluate_artifact

    kept = _run(store, heuristic="early", budget=150)
    decayed = _run(store, heuristic="early", budget=150, reuse_decay=0.0)
    assert json.loads(store.file(kept, "student.json").read_text())["follow"] == [1.0, 1.0]
    info = json.loads(store.file(decayed, "student.json").read_text())
    assert info["follow"] == [0.0, 0.0]
    kept_points = _curves(store, kept)["points"]
    assert any(p["deployed_return"] != p["policy_return"] for p in kept_points[1:])
    for p in _curves(store, decayed)["points"][1:]:
        assert p["deployed_return"] == p["policy_return"]
    assert decayed.metrics["n_reuse"] > 0 and decayed.metrics["internal_model_size_medic"] > 0
    run = load_run(store, decayed.id)
    assert run.follow == [0.0, 0.0]

    def returns(run, deployed: bool) -> list[float]:
        env = make(run.env_id, **run.env_overrides)
        return [
            run_eval_episode(
                env,
                run.student,
                seed=child_seed(child_seed(3, "evaluate"), "coma-eval", k),
                deployed=deployed,
                follow=run.follow,
            ).episode_return
            for k in range(8)
        ]

    report = evaluate_artifact(store, decayed.id, n_episodes=8, seed=3)
    assert report.returns == returns(run, deployed=False)  # the deployed student = its policy
    kept_run = load_run(store, kept.id)
    assert evaluate_artifact(store, kept.id, n_episodes=8, seed=3).returns == returns(
        kept_run, deployed=True
    )


@pytest.mark.parametrize("reuse_decay", [None, 0.99])
def test_eval_games_stepped_together_are_the_episodes_played_one_at_a_time(
    store: ArtifactStore, reuse_decay: float | None, action_recorder
) -> None:
    """The batched COMA evaluation gives every seed the return and length of its own episode,
    for the policy and the deployed student, with and without the follow coins (γ < 1)."""
    from eaa_cli.advising.evaluation import run_eval_episode, run_eval_team_games
    from eaa_cli.envs import make
    from eaa_cli.seeding import child_seed
    from eaa_cli.stages.advise import load_run

    kw = {} if reuse_decay is None else {"reuse_decay": reuse_decay}
    run = load_run(store, _run(store, heuristic="early", budget=150, **kw).id)
    assert run.student.model_sizes[0] > 0
    follow = run.follow
    if reuse_decay is not None:
        assert follow is not None and 0.0 < min(follow) < 1.0
    seeds = [child_seed(5, "eval", k) for k in range(12)]
    played = {}
    for deployed in (False, True):
        alone = []
        for s in seeds:
            one = action_recorder(make(run.env_id, **run.env_overrides))
            res = run_eval_episode(one, run.student, seed=s, deployed=deployed, follow=follow)
            alone.append((res.episode_return, res.length, one.actions))
        envs = [action_recorder(make(run.env_id, **run.env_overrides)) for _ in seeds]
        together = run_eval_team_games(envs, run.student, seeds, deployed=deployed, follow=follow)
        assert [(r, n, e.actions) for (r, n), e in zip(together, envs, strict=True)] == alone
        played[deployed] = alone
    assert played[True] != played[False]  # the internal model changes some actions


def test_eval_games_refuse_mismatched_inputs(store: ArtifactStore) -> None:
    from eaa_cli.advising.evaluation import run_eval_team_games
    from eaa_cli.envs import make
    from eaa_cli.stages.advise import load_run

    run = load_run(store, _run(store, heuristic="early", budget=150).id)
    env = make(run.env_id, **run.env_overrides)
    with pytest.raises(ValueError, match="one env per game"):
        run_eval_team_games([env], run.student, [1, 2], deployed=True)
    with pytest.raises(ValueError, match="one follow probability per agent"):
        run_eval_team_games([env], run.student, [1], deployed=True, follow=[0.5])


def _alone(policy, env):
    """A student of ``policy`` with no teacher and no internal model (how a teacher is evaluated
    alone)."""
    from eaa_cli.advising.student import METHODS, Student

    return Student(
        learner=policy,
        agents=tuple(env.possible_agents),
        method=METHODS.get("none"),
        n_features=env.obs_dim,
        n_actions=env.n_actions,
        input_mode="obs",
    )


def test_a_run_reports_its_teacher_on_its_own_evaluation_episodes(store: ArtifactStore) -> None:
    """curves.json and the metrics hold the teacher's greedy return on the run's evaluation
    episodes: the reference to judge the student's curve against (the same starts)."""
    from eaa_cli.advising.evaluation import run_eval_episode
    from eaa_cli.seeding import child_seed
    from eaa_cli.stages.teachers import load_teacher

    manifest = _run(store, heuristic="early", budget=150, seed=4, eval_episodes=16)
    teacher = load_teacher(store, "tiny-teacher")
    env = teacher.make_env()
    alone = _alone(teacher.learner, env)
    seeds = [child_seed(4, "eval", k) for k in range(16)]
    returns = [run_eval_episode(env, alone, seed=s, deployed=False).episode_return for s in seeds]
    want = pytest.approx(sum(returns) / len(returns))
    assert _curves(store, manifest)["teacher_eval_return"] == want
    assert manifest.metrics["teacher_eval_return"] == want


def test_the_teacher_reference_plays_the_episodes_a_teacher_alone_plays(
    store: ArtifactStore, action_recorder
) -> None:
    from eaa_cli.advising.evaluation import run_eval_episode, teacher_eval_results
    from eaa_cli.stages.teachers import load_teacher

    teacher = load_teacher(store, "tiny-teacher")
    seeds = list(range(100, 112))
    envs = [action_recorder(teacher.make_env()) for _ in seeds]
    together = teacher_eval_results(teacher.learner, teacher.make_env(), seeds, team_envs=envs)
    env = teacher.make_env()
    alone = _alone(teacher.learner, env)
    for s, (ret, length), recorded in zip(seeds, together, envs, strict=True):
        one = action_recorder(teacher.make_env())
        res = run_eval_episode(one, alone, seed=s, deployed=False)
        assert (res.episode_return, res.length, one.actions) == (ret, length, recorded.actions)
    assert len({tuple(e.actions) for e in envs}) > 1  # the games differ: the check can fail
