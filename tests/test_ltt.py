"""Learn to Teach (issue #9 item 2): features, the heuristics as points of the family, the PGPE
step, the session loop and its convergence constraint, executors, the artefact, the CLI, the sweep
cells and unchanged ids of the other methods."""

from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

import eaa_cli.stages.train_ltt as ltt_mod
from eaa_cli.advising.heuristics import HeuristicConfig, make_heuristic
from eaa_cli.advising.ltt import (
    FEATURE_NAMES,
    LttContext,
    LttHeuristic,
    LttPolicy,
    LttReferences,
    converged,
    heuristic_theta,
    pgpe_update,
    rank_transform,
    session_return,
    teacher_features,
)
from eaa_cli.advising.teacher import Teacher
from eaa_cli.errors import ConfigError
from eaa_cli.events import read_events, summarize
from eaa_cli.learners.coma import ComaConfig
from eaa_cli.learners.ppo import PPOConfig
from eaa_cli.pipelines import plan
from eaa_cli.seeding import make_rng
from eaa_cli.stages.advise import AdviseConfig, advise
from eaa_cli.stages.ltt_teachers import load_ltt
from eaa_cli.stages.teachers import load_teacher
from eaa_cli.stages.train_ltt import (
    SESSION_SEED_BASE,
    LttConfig,
    ltt_store_config,
    run_session,
    session_seed,
    train_ltt,
)
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher
from eaa_cli.store import ArtifactStore, canonical_json
from eaa_cli.sweep import estimate, run_plan

REFS = LttReferences(i_ref=2.0, r_ref=10.0)
TINY = dict(
    iterations=1,
    perturbations=1,
    checkpoints=3,
    session_episodes=2,
    eval_episodes=2,
    budget=30,
)


def _ctx(**kw) -> LttContext:
    base = dict(
        agent_idx=1,
        teacher_importance=3.0,
        teacher_action=2,
        student_action=2,
        student_importance=1.0,
        budget_left=30,
        budget=40,
        episode=50,
        horizon_episodes=200,
        last_eval_return=4.0,
    )
    return LttContext(**{**base, **kw})


# --- features and the policy family ---------------------------------------------------------------


def test_features_on_hand_made_contexts() -> None:
    assert len(FEATURE_NAMES) == 9 and FEATURE_NAMES[0] == "bias"
    phi = teacher_features(_ctx(), REFS)
    # 1, 3/2-1, agree, 0, 1/2-1, 30/40, 50/200, 4/10, engineer
    assert phi.tolist() == [1.0, 0.5, 0.0, 0.0, -0.5, 0.75, 0.25, 0.4, 0.0]
    phi = teacher_features(_ctx(agent_idx=0, student_action=0, teacher_importance=1.0), REFS)
    assert phi.tolist() == [1.0, -0.5, 1.0, -0.5, -0.5, 0.75, 0.25, 0.4, 1.0]


def test_policy_advises_iff_the_score_is_positive_and_zero_never_advises() -> None:
    phi = teacher_features(_ctx(), REFS)
    assert not LttPolicy(np.zeros(9)).advises(phi)
    assert LttPolicy([0, 0, 0, 0, 0, 1, 0, 0, 0]).advises(phi)  # β = 0.75 > 0
    assert not LttPolicy([0, 0, 0, 0, 0, 0, 0, -1, 0]).advises(phi)  # −ρ < 0
    assert LttPolicy([0.1] * 9).score(phi) == pytest.approx(0.1 * sum(phi))
    with pytest.raises(ConfigError, match="'theta' must be 9 finite numbers"):
        LttPolicy([1.0, 2.0])
    with pytest.raises(ConfigError, match="'r_ref' must be a number > 0; got 0.0."):
        LttReferences(i_ref=1.0, r_ref=0.0)


@pytest.mark.parametrize("name,threshold", [("early", None), ("importance", 1.5), ("mistake", 3.0)])
def test_heuristics_are_points_of_the_family(name: str, threshold: float | None) -> None:
    heuristic = make_heuristic(name, HeuristicConfig(threshold=threshold), n_agents=2)
    policy = LttPolicy(heuristic_theta(name, threshold=threshold, i_ref=REFS.i_ref))
    rng = make_rng(0, "points")
    for _ in range(500):
        imp = float(rng.uniform(0.0, 6.0))
        if threshold is not None and abs(imp - threshold) < 1e-9:
            continue  # the heuristics fire at I = t, the policy only above it
        a_t, a_s = (int(a) for a in rng.integers(0, 3, size=2))
        ctx = _ctx(
            agent_idx=int(rng.integers(2)),
            teacher_importance=imp,
            teacher_action=a_t,
            student_action=a_s,
            student_importance=float(rng.uniform(0, 6)),
            budget_left=int(rng.integers(1, 41)),
            episode=int(rng.integers(0, 400)),
            last_eval_return=float(rng.uniform(-5, 15)),
        )
        assert policy.decide(ctx, REFS) == heuristic.fires(ctx.agent_idx, imp, a_t, a_s)
    with pytest.raises(ConfigError, match="alternative counts calls"):
        heuristic_theta("alternative", i_ref=1.0)


# --- PGPE and the session return ------------------------------------------------------------------


def test_rank_transform_centres_ranks_and_averages_ties() -> None:
    assert rank_transform([3.0, 1.0, 2.0, 2.0]).tolist() == [0.5, -0.5, 0.0, 0.0]
    assert rank_transform([7.0]).tolist() == [0.0]


def test_pgpe_update_on_a_hand_made_return_vector() -> None:
    eps = np.zeros((2, 9))
    eps[0, 0], eps[1, 1] = 1.0, 1.0
    # u over [4, 1 | 2, 3] = [1/2, −1/2 | −1/6, 1/6]; u⁺ − u⁻ = [2/3, −2/3]; α/(2mσ) = 0.15
    theta = pgpe_update(np.zeros(9), eps, [4.0, 1.0], [2.0, 3.0], step_size=0.3, sigma=0.5)
    assert theta[:2] == pytest.approx([0.1, -0.1]) and not theta[2:].any()
    same = pgpe_update(np.ones(9), eps, [5.0, 5.0], [5.0, 5.0], step_size=0.3, sigma=0.5)
    assert same.tolist() == [1.0] * 9  # equal returns: no step


def test_convergence_stop_fill_and_kappa() -> None:
    r = [5.0, 9.6, 9.5, 9.5]
    assert not converged(r[:2], r_ref=10.0) and not converged(r[:3], r_ref=10.0)
    assert converged(r, r_ref=10.0)  # mean(9.6, 9.5, 9.5) >= 9.5
    g, rewards = session_return(r, checkpoints=6, r_ref=10.0, kappa=0.25, converged_at=4)
    assert rewards.tolist() == pytest.approx([0.5, 0.96, 0.95, 0.95, 0.95, 0.95])
    assert g == pytest.approx((0.5 + 0.96 + 4 * 0.95) / 6)  # filled with r_kc, no penalty
    g, _ = session_return([1.0, 2.0, 3.0], checkpoints=3, r_ref=10.0, kappa=0.25, converged_at=None)
    assert g == pytest.approx(0.2 - 0.25)


# --- the teacher with the learned policy ----------------------------------------------------------


class _FixedNet:
    """A stand-in teacher network: fixed logits, action 2 best."""

    n_agents, obs_dim, n_actions, recurrent = 2, 4, 3, False

    def start_episode(self) -> None: ...

    def step_logits(self, obs):
        return np.tile(np.array([0.0, 1.0, 4.0], dtype=np.float32), (2, 1))

    def record_actions(self, actions) -> None: ...


def test_budget_fraction_reaches_the_policy_and_the_budget_is_never_exceeded() -> None:
    # advise iff β = B/B₀ > 0.5: with B₀ = 4 that is at B = 4 and B = 3, then never
    heuristic = LttHeuristic(
        LttPolicy([-0.5, 0, 0, 0, 0, 1, 0, 0, 0]), REFS, budget=4, horizon_episodes=10
    )
    teacher = Teacher(network=_FixedNet(), tree=None, heuristic=heuristic, budget=4, explain=False)
    masks = np.ones((2, 3), dtype=np.int8)
    student_logits = np.array([[0.0, 0.0, 1.0], [0.0, 3.0, 0.0]], dtype=np.float32)
    advised = []
    for _ in range(5):
        teacher.observe(np.zeros((2, 4), np.float32), masks, None, student_logits=student_logits)
        for i in (0, 1):
            advice = teacher.advise(i, student_action=0, tree_input=None, training=True)
            advised.append(None if advice is None else advice.budget_left)
    assert [a for a in advised if a is not None] == [3, 2] and teacher.budget == 2
    ctx = heuristic.context(1, 4.0, 2, 0, student_importance=3.0, budget_left=2)
    assert teacher_features(ctx, REFS)[4] == pytest.approx(0.5)  # I_S = 3 over I_ref = 2
    early = LttPolicy(heuristic_theta("early", i_ref=1.0))
    heuristic = LttHeuristic(early, REFS, budget=3, horizon_episodes=10)
    teacher = Teacher(network=_FixedNet(), tree=None, heuristic=heuristic, budget=3, explain=False)
    n = 0
    for _ in range(4):
        teacher.observe(np.zeros((2, 4), np.float32), masks, None, student_logits=student_logits)
        for i in (0, 1):
            n += teacher.advise(i, student_action=0, tree_input=None, training=True) is not None
    assert n == 3 and teacher.budget == 0 and heuristic.n_calls == 3


# --- sessions, the stage, executors ---------------------------------------------------------------


def test_map_ordered_serial_keeps_order_and_raises_and_checks_its_arguments() -> None:
    from eaa_cli.stages.executors import map_ordered

    seen: list[int] = []
    out = map_ordered(abs, [-2, 3, -1], jobs=1, on_done=lambda i, r: seen.append(i))
    assert out == [2, 3, 1] and seen == [0, 1, 2]
    with pytest.raises(ValueError, match="invalid literal"):
        map_ordered(int, ["1", "x"], jobs=1)
    with pytest.raises(
        ConfigError, match="'executor' must be one of local, ray, slurm; got 'dask'."
    ):
        map_ordered(abs, [1], executor="dask")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="'jobs' must be an int >= 1; got 0."):
        map_ordered(abs, [1], jobs=0)


@pytest.fixture(scope="module")
def store(tiny_teacher_store: ArtifactStore) -> ArtifactStore:
    """The session's tiny teacher (``tiny-teacher``: 600 episodes, greedy return 1.0 > 0) and a
    20-episode ``other-teacher``."""
    st = tiny_teacher_store
    other = train_teacher(TrainTeacherConfig(episodes=20, eval_every=20, eval_episodes=1), st)
    st.set_name("other-teacher", other.id)
    return st


@pytest.fixture(scope="module")
def trained(store: ArtifactStore):
    return train_ltt(LttConfig(**TINY), "tiny-teacher", store, jobs=1, name="tiny-ltt")


def test_session_loop_on_a_tiny_budget_spends_only_training_advice(store, monkeypatch) -> None:
    loaded = load_teacher(store, "tiny-teacher")
    config = LttConfig(**TINY)
    settings = config.settings("4room")
    calls = {"eval_teacher": 0, "advise_eval": 0}
    real_eval, real_advise = ltt_mod.run_eval_episode, Teacher.advise

    def eval_spy(*args, **kwargs):
        calls["eval_teacher"] += kwargs.get("teacher") is not None
        return real_eval(*args, **kwargs)

    def advise_spy(self, *args, **kwargs):
        calls["advise_eval"] += not kwargs["training"]
        return real_advise(self, *args, **kwargs)

    monkeypatch.setattr(ltt_mod, "run_eval_episode", eval_spy)
    monkeypatch.setattr(Teacher, "advise", advise_spy)
    early = heuristic_theta("early", i_ref=1.0)
    res = run_session(loaded, config, settings, REFS, early, SESSION_SEED_BASE + 1)
    assert calls == {"eval_teacher": 0, "advise_eval": 0}  # evaluation never advises
    assert res.episodes == 6 and len(res.eval_returns) == 3 and res.converged_at is None
    assert 0 < res.advice_used <= 30
    assert res.session_return == pytest.approx(np.mean(res.eval_returns) / 10.0 - 0.25)
    again = run_session(loaded, config, settings, REFS, early, SESSION_SEED_BASE + 1)
    assert again.eval_returns == res.eval_returns and again.env_steps == res.env_steps
    silent = run_session(loaded, config, settings, REFS, np.zeros(9), SESSION_SEED_BASE + 1)
    assert silent.advice_used == 0


def test_a_converged_session_stops_and_fills(store, monkeypatch) -> None:
    loaded = load_teacher(store, "tiny-teacher")
    config = LttConfig(**{**TINY, "checkpoints": 5})
    monkeypatch.setattr(ltt_mod, "converged", lambda r, **kw: len(r) == 2)
    res = run_session(loaded, config, config.settings("4room"), REFS, np.zeros(9), 2**31)
    assert res.converged_at == 2 and res.episodes == 4 and len(res.eval_returns) == 2
    r1, r2 = (v / 10.0 for v in res.eval_returns)
    assert res.session_return == pytest.approx((r1 + 4 * r2) / 5)  # no κ


def test_artefact_theta_is_the_pgpe_step_of_its_sessions(store, trained) -> None:
    doc = json.loads(store.file(trained, "teacher_theta.json").read_text())
    assert doc["feature_names"] == list(FEATURE_NAMES) and doc["iterations"][0]["theta"] == [0] * 9
    assert doc["teacher"] == store.resolve("tiny-teacher").id and doc["horizon_episodes"] == 6
    rows = list(csv.DictReader(io.StringIO(store.file(trained, "sessions.csv").read_text())))
    assert [(r["j"], r["i"], r["sign"]) for r in rows] == [("0", "0", "1"), ("0", "0", "-1")]
    assert rows[0]["seed"] == rows[1]["seed"] == str(session_seed(0, 0, 0))  # common numbers
    assert int(rows[0]["seed"]) >= SESSION_SEED_BASE
    eps = make_rng(0, "ltt-perturbations", 0).standard_normal((1, 9))
    g = [float(r["G"]) for r in rows]
    expected = pgpe_update(np.zeros(9), eps, [g[0]], [g[1]], step_size=0.3, sigma=0.5)
    assert doc["theta"] == pytest.approx(expected.tolist())
    assert trained.metrics["sessions"] == 2 and trained.metrics["theta"] == doc["theta"]
    assert trained.metrics["total_env_steps"] == sum(int(r["env_steps"]) for r in rows)
    assert all(0 <= int(r["advice_used"]) <= 30 for r in rows)
    summary = summarize(store.file(trained, "events.mcap"))
    assert summary["n_episodes"] == 2 and summary["counts"]["/eval"] == 1
    loaded = load_ltt(store, "tiny-ltt")
    assert loaded.theta.tolist() == doc["theta"] and loaded.refs.r_ref == doc["r_ref"] > 0


def test_serial_and_pool_give_the_same_teacher(store, trained) -> None:
    theta_bytes = store.file(trained, "teacher_theta.json").read_bytes()
    rows = store.file(trained, "sessions.csv").read_text()
    events = [e for _, e in read_events(store.file(trained, "events.mcap"))]
    pooled = train_ltt(LttConfig(**TINY), "tiny-teacher", store, jobs=2, force=True)
    assert pooled.id == trained.id
    assert store.file(pooled, "teacher_theta.json").read_bytes() == theta_bytes

    def no_seconds(text: str) -> list[list[str]]:
        return [line.split(",")[:-1] for line in text.splitlines()]

    assert no_seconds(store.file(pooled, "sessions.csv").read_text()) == no_seconds(rows)
    assert [e for _, e in read_events(store.file(pooled, "events.mcap"))] == events


def test_slurm_jobs_give_the_same_teacher(store, trained, tmp_path) -> None:
    """Each session a submitit job (the local cluster: subprocesses, as SLURM nodes would run)."""
    pytest.importorskip("submitit")
    from eaa_cli.stages.executors import SlurmConfig

    theta_bytes = store.file(trained, "teacher_theta.json").read_bytes()
    slurm = SlurmConfig(cluster="local", folder=str(tmp_path / "logs"))
    config = LttConfig(**TINY)
    jobs = train_ltt(config, "tiny-teacher", store, executor="slurm", slurm=slurm, force=True)
    assert jobs.id == trained.id
    assert store.file(jobs, "teacher_theta.json").read_bytes() == theta_bytes
    [run_dir] = (tmp_path / "logs").iterdir()
    assert len(list(run_dir.glob("*_0_log.err"))) == 2  # 2m = 2 sessions, one job each


def test_an_interrupted_run_resumes_with_only_the_missing_sessions(store, monkeypatch) -> None:
    import eaa_cli.stages.train_ltt as ltt_stage

    config = LttConfig(**{**TINY, "perturbations": 2})  # 4 sessions
    uninterrupted = train_ltt(config, "tiny-teacher", store, jobs=1)
    expected = store.file(uninterrupted, "teacher_theta.json").read_bytes()
    real = ltt_stage.run_session
    calls: list[int] = []

    def flaky(*args, **kwargs):
        calls.append(args[-1])
        if len(calls) == 3:
            raise RuntimeError("worker lost")
        return real(*args, **kwargs)

    monkeypatch.setattr(ltt_stage, "run_session", flaky)
    with pytest.raises(RuntimeError, match="worker lost"):
        train_ltt(config, "tiny-teacher", store, jobs=1, force=True)
    kept = sorted(p.name for p in store._scratch_dir(uninterrupted.id).glob("session-*.json"))
    assert kept == ["session-000-000.json", "session-000-001.json"]  # serial stops at the loss
    calls.clear()
    resumed = train_ltt(config, "tiny-teacher", store, jobs=1, force=True, resume=True)
    assert calls == [session_seed(0, 0, 1)] * 2  # only the lost pair ran again
    assert resumed.id == uninterrupted.id
    assert store.file(resumed, "teacher_theta.json").read_bytes() == expected
    assert not store._scratch_dir(resumed.id).exists()  # dropped when the artefact commits


def test_a_kept_session_of_another_task_is_not_reused(store, monkeypatch) -> None:
    import eaa_cli.stages.train_ltt as ltt_stage

    config = LttConfig(**TINY)
    manifest = train_ltt(config, "tiny-teacher", store, jobs=1)
    scratch = store._scratch_dir(manifest.id)
    scratch.mkdir(parents=True)
    doc = {"task": {"theta": [9.0] * 9, "seed": 1}, "result": {}}
    (scratch / "session-000-000.json").write_text(json.dumps(doc))
    (scratch / "session-000-001.json").write_text("{not json")
    calls: list[int] = []
    real = ltt_stage.run_session

    def counted(*args, **kwargs):
        calls.append(args[-1])
        return real(*args, **kwargs)

    monkeypatch.setattr(ltt_stage, "run_session", counted)
    again = train_ltt(config, "tiny-teacher", store, jobs=1, force=True, resume=True)
    assert len(calls) == 2 and again.id == manifest.id


def test_advise_with_the_learned_teacher(store, trained) -> None:
    cfg = AdviseConfig(method="ltt", episodes=6, eval_every=3, eval_episodes=2, budget=40)
    m = advise(cfg, "tiny-teacher", None, store, ltt="tiny-ltt")
    assert m.inputs == [store.resolve("tiny-teacher").id, trained.id]
    assert m.config["heuristic"] is None and m.config["method"] == "ltt"
    s = summarize(store.file(m, "events.mcap"))
    assert s["counts"]["/advice"] == m.metrics["n_advice"] == 40 - m.metrics["budget_left"]
    assert set(s["advice_per_heuristic"]) <= {"ltt"} and s["counts"]["/explanation"] == 0
    assert advise(cfg, "tiny-teacher", None, store, ltt=trained.id).id == m.id
    with pytest.raises(ConfigError, match="needs a Learn to Teach teacher; pass --ltt"):
        advise(cfg, "tiny-teacher", None, store)
    with pytest.raises(ConfigError, match="was trained for teacher .* pass an LtT teacher"):
        advise(cfg, "other-teacher", None, store, ltt="tiny-ltt")
    with pytest.raises(ConfigError, match="--ltt applies to --method ltt only"):
        advise(AdviseConfig(method="aa"), "tiny-teacher", None, store, ltt="tiny-ltt")
    with pytest.raises(ConfigError, match="'seed' must be an int < 2\\*\\*31 for method 'ltt'"):
        AdviseConfig(method="ltt", seed=SESSION_SEED_BASE)
    with pytest.raises(ConfigError, match="drop --legacy-eval"):
        AdviseConfig(method="ltt", legacy_eval=True)


# Hashes of AdviseConfig(...).to_dict(family, learner) computed with the code before LtT existed:
# the other methods' stored configs (and so their run ids) must not change.
_GOLDEN = {
    ("4room", "coma", "eaa", ()): "9823b4dea36e793d",
    ("4room", "coma", "aa", (("heuristic", "early"),)): "83bbbf5eee2ac599",
    ("4room", "coma", "none", ()): "66671911f8b30e7f",
    ("4room", "coma", "qchange", ()): "b0d721a559a37849",
    ("4room", "coma", "decay-reuse", (("reuse_variant", "zhu"),)): "5eaaa041c5e4460b",
    ("4room", "coma", "random", ()): "bb0c6c05de557332",
    # Pacman runs before the students' buffer took the advisor's probability (train_on
    # "executed-behaviour"): the same hash with train_on="executed"
    ("pacman", "ppo", "eaa", (("ppo", PPOConfig(n_envs=1, rollout_fragment_length=5000)),)): (
        "9c32228d508d0fd0"
    ),
    ("pacman", "ppo", "eaa", ()): "dd3909d266c2af8e",
}


@pytest.mark.parametrize(
    "key", list(_GOLDEN), ids=lambda k: "-".join([k[0], k[2], *(e[0] for e in k[3])])
)
def test_other_methods_keep_their_stored_config(key) -> None:
    family, learner, method, extra = key
    # COMA students: the original update (ComaConfig()) keeps the ids of before the imitation term
    original = {"coma": ComaConfig()} if learner == "coma" else {}
    doc = AdviseConfig(method=method, **original, **dict(extra)).to_dict(family, learner)
    assert hashlib.sha256(canonical_json(doc).encode()).hexdigest()[:16] == _GOLDEN[key]


def test_the_advised_coma_default_differs_from_the_original_only_by_its_guided_fields() -> None:
    default = AdviseConfig().to_dict("4room", "coma")
    original = AdviseConfig(coma=ComaConfig()).to_dict("4room", "coma")
    assert default["coma"].pop("guided_imitation") == 1.0
    assert default["coma"].pop("guided_advantage") == "nonnegative"
    assert default["coma"].pop("advice_replay") == 1000
    assert default == original


# --- CLI ------------------------------------------------------------------------------------------


def test_cli_train_ltt_then_advise(store, trained, monkeypatch, cli) -> None:
    flags = ["--iterations", "1", "--perturbations", "1", "--checkpoints", "3"]
    flags += ["--session-episodes", "2", "--eval-episodes", "2", "--budget", "30"]
    result = cli("train-ltt", "--teacher", "tiny-teacher", *flags, "--json", store=store)
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["kind"] == "ltt" and doc["id"] == trained.id  # the same cell as the stage's
    assert cli("artifacts", "show", doc["id"], "--json", store=store).exit_code == 0
    logs = cli("logs", "summary", doc["id"], store=store)
    assert logs.exit_code == 0 and "n_episodes" in logs.stdout
    run = ["advise", "--teacher", "tiny-teacher", "--method", "ltt", "--episodes", "4"]
    run += ["--eval-every", "2", "--eval-episodes", "2", "--budget", "20"]
    result = cli(*run, "--ltt", doc["id"], "--json", store=store)
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["inputs"][-1] == doc["id"]
    # without --ltt: the default LtT config of this teacher is trained (here: faked) first
    seen = []

    def fake_train(config, teacher, st, **kw):
        seen.append((config, teacher))
        return trained

    monkeypatch.setattr(ltt_mod, "train_ltt", fake_train)
    result = cli(*run, "--json", store=store)
    assert result.exit_code == 0, result.output
    assert seen == [(LttConfig(), "tiny-teacher")]
    assert json.loads(result.stdout)["inputs"][-1] == trained.id


def test_cli_errors_are_one_line(store, trained, cli) -> None:
    cases = {
        ("tiny-teacher", "aa", "tiny-ltt"): "error: --ltt applies to --method ltt only",
        ("other-teacher", "ltt", "tiny-ltt"): "error: LtT teacher",
        ("tiny-teacher", "ltt", "tiny-teacher"): "error: artefact",  # a teacher, not an ltt
    }
    for (teacher, method, ltt), message in cases.items():
        args = ["advise", "--teacher", teacher, "--method", method, "--ltt", ltt]
        result = cli(*args, store=store)
        assert result.exit_code == 1 and result.output.startswith(message), result.output
        assert result.output.count("\n") == 1 and "Traceback" not in result.output


# --- sweep cells ----------------------------------------------------------------------------------

PIPELINE = """
[figure]
id = "lttfig"
smooth = 0

[teachers.t]
env = "usar-4room"
episodes = 600
eval_every = 600
eval_episodes = 5

[ltts.l]
teacher = "t"
iterations = 1
perturbations = 1
checkpoints = 3
session_episodes = 2
eval_episodes = 2
budget = 30

[students.s]
teacher = "t"
ltt = "l"
seeds = 1
episodes = 4
eval_every = 2
eval_episodes = 2
budget = 25

[[panels]]
title = "LtT"
students = "s"
series = [ { label = "Learn to Teach", method = "ltt" } ]
"""


def test_sweep_builds_the_ltt_cell_with_the_stage_ids(store, trained, tmp_path: Path) -> None:
    pipes = tmp_path / "pipes"
    pipes.mkdir()
    (pipes / "scales.toml").write_text('[paper]\ndescription = "p"\n')
    (pipes / "lttfig.toml").write_text(PIPELINE)
    the_plan = plan([pipes / "lttfig.toml"], "paper", store)
    by_stage = {pc.cell.stage: pc for pc in the_plan.cells.values()}
    assert by_stage["train-teacher"].status == "finished"  # the fixture's teacher
    assert by_stage["train-ltt"].id == trained.id and by_stage["train-ltt"].status == "finished"
    run = by_stage["advise"]
    assert run.status == "todo" and run.cell.deps[-1] == by_stage["train-ltt"].cell.key
    assert estimate(the_plan, store).n_cells == 1
    report = run_plan(the_plan, store, jobs=1)
    assert report.ok and report.count("built") == 1
    built = store.resolve("paper-run-s-ltt-s0", kind="run")
    assert built.id == run.id and built.inputs == [store.resolve("tiny-teacher").id, trained.id]
    cfg = AdviseConfig(method="ltt", episodes=4, eval_every=2, eval_episodes=2, budget=25)
    assert advise(cfg, "tiny-teacher", None, store, ltt="tiny-ltt").id == run.id
    # without an LtT teacher the series cannot be built: invalid, or missing with needs
    broken = PIPELINE.replace('ltt = "l"\n', "")
    (pipes / "lttfig.toml").write_text(broken)
    [bad] = plan([pipes / "lttfig.toml"], "paper", store).by_status("invalid")
    assert "method 'ltt' reads a Learn to Teach teacher; add ltt" in bad.reason
    waits = broken.replace('method = "ltt" }', 'method = "ltt", needs = "#9" }')
    (pipes / "lttfig.toml").write_text(waits)
    assert plan([pipes / "lttfig.toml"], "paper", store).counts()["missing"] == 1


def test_dry_run_prices_an_ltt_cell(store, tmp_path: Path, cli) -> None:
    from eaa_cli.sweep import EVAL_EPISODE_COST

    pipes = tmp_path / "pipes"
    pipes.mkdir()
    (pipes / "scales.toml").write_text('[paper]\ndescription = "p"\n')
    (pipes / "lttfig.toml").write_text(PIPELINE.replace("iterations = 1", "iterations = 2"))
    the_plan = plan([pipes / "lttfig.toml"], "paper", store)
    est = estimate(the_plan, store)
    [cell] = [pc for pc in the_plan.by_status("todo") if pc.cell.stage == "train-ltt"]
    # 2 iterations x 2 sessions x (2*3 training + 4*2 evaluation episodes, a COMA evaluation
    # episode priced at EVAL_EPISODE_COST training episodes) + 100 reference
    units = 2 * 2 * (6 + 8 * EVAL_EPISODE_COST["coma"]) + 100
    assert cell.estimate_s == pytest.approx(units / _ltt_rate(store))
    assert est.by_kind["ltt"][0] == 1
    result = cli("sweep", str(pipes / "lttfig.toml"), "--dry-run", store=store)
    assert result.exit_code == 0 and "ltt l" in result.output


def _ltt_rate(store: ArtifactStore) -> float:
    """The rate the estimate uses for train-ltt on usar-4room (measured in the store, if any)."""
    from eaa_cli.sweep import RATES, _measured_rates

    default = RATES[("train-ltt", "usar-4room")]
    return _measured_rates(store).get(("train-ltt", "usar-4room", ""), default)


def test_session_students_replay_advice_as_advise_students_do() -> None:
    from eaa_cli.stages.advise import ADVISED_COMA

    assert LttConfig().coma == ADVISED_COMA and ADVISED_COMA.advice_replay == 1000
    doc = ltt_store_config(LttConfig(), "usar-4room", None)
    assert doc["coma"]["advice_replay"] == 1000
