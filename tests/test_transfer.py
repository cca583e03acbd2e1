"""Transfer: feature shifts, the reflection rule, the transfer stage and its baselines, the CLI."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
import torch

from eaa_cli.advising.reflection import (
    SOURCE_ONLY,
    TARGET_ONLY,
    FeatureShift,
    Reflection,
    env_feature_set,
)
from eaa_cli.envs import make
from eaa_cli.errors import ConfigError
from eaa_cli.events import read_events, summarize
from eaa_cli.stages.advise import AdviseConfig, advise
from eaa_cli.stages.distill import DistillConfig, distill
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher
from eaa_cli.stages.transfer import TransferConfig, transfer
from eaa_cli.store import ArtifactStore

SOURCE, TARGET = "usar-4room-norubble", "usar-4room-rubble3"
RUBBLE = {f"room {r}: rubble seen" for r in range(4)}
SMALL = {"episodes": 40, "eval_every": 20, "eval_episodes": 3}


# --- feature sets and the reflection rule ----------------------------------------------------


def test_feature_shift_norubble_to_rubble_is_the_rubble_features() -> None:
    shift = FeatureShift.between(make(SOURCE), make(TARGET), source=SOURCE, target=TARGET)
    assert shift.source_only == frozenset()
    assert shift.target_only == RUBBLE
    back = FeatureShift.between(make(TARGET), make(SOURCE))
    assert back.source_only == RUBBLE and back.target_only == frozenset()
    same = FeatureShift.between(make("usar-4room"), make(TARGET))
    assert same.source_only == same.target_only == frozenset()
    assert shift.to_dict()["target_only"] == sorted(RUBBLE)


def test_pacman_declares_every_feature_and_a_fully_local_view() -> None:
    env = make("pacman-classic")
    assert env_feature_set(env) == frozenset(env.feature_names)
    assert env.local_features(0, np.zeros(13)) == tuple(range(13))


def _belief(**rooms: tuple[int, ...]) -> np.ndarray:
    """A 4-room belief: rooms=(victim, rubble, medic, engineer) flags per room r{k}."""
    x = np.zeros(16, np.float32)
    for key, flags in rooms.items():
        r = int(key[1:])
        x[4 * r : 4 * r + 4] = flags
    return x


def test_usar_local_view_is_the_room_the_agent_stands_in() -> None:
    env = make(TARGET)
    x = _belief(r1=(0, 0, 1, 0), r2=(0, 0, 0, 1))
    assert env.local_features(0, x) == (4, 5, 6, 7)  # medic in room 1
    assert env.local_features(1, x) == (8, 9, 10, 11)  # engineer in room 2


def test_reflection_rejects_active_target_only_features_in_the_local_view_only() -> None:
    env = make(TARGET)
    reflection = Reflection(FeatureShift.between(make(SOURCE), env), env)
    # rubble seen in the medic's own room 1 -> rejected, naming the feature
    here = _belief(r1=(1, 1, 1, 0))
    rej = reflection.check(0, here, ["room 1: medic here"])
    assert rej is not None and rej.reason == TARGET_ONLY
    assert rej.features == ("room 1: rubble seen",)
    # rubble remembered in room 3 while the medic is in room 1 -> not local -> accepted
    elsewhere = _belief(r1=(0, 0, 1, 0), r3=(0, 1, 0, 0))
    assert reflection.check(0, elsewhere, ["room 3: rubble seen"]) is None
    # the engineer of the first state stands nowhere with rubble
    assert reflection.check(1, _belief(r1=(1, 1, 1, 0), r0=(0, 0, 0, 1))) is None


def test_reflection_rejects_explanations_that_test_source_only_features() -> None:
    env = make(SOURCE)
    shift = FeatureShift.between(make(TARGET), env)  # rubble → no rubble: rubble is source-only
    reflection = Reflection(shift, env)
    x = _belief(r0=(1, 0, 1, 0))
    rej = reflection.check(0, x, ["room 0: medic here", "room 2: rubble seen"])
    assert rej is not None and rej.reason == SOURCE_ONLY
    assert rej.features == ("room 2: rubble seen",)
    assert reflection.check(0, x, ["room 0: medic here", "room 0: victim seen"]) is None
    assert reflection.check(0, x) is None


def test_reflection_verdicts_are_remembered_and_equal_fresh_ones() -> None:
    env = make(TARGET)
    shift = FeatureShift.between(make(SOURCE), env)
    names = list(env.feature_names)
    rng = np.random.default_rng(3)
    rows = (rng.random((40, env.obs_dim)) < 0.4).astype(np.float32)
    calls = [(int(rng.integers(2)), rows[int(rng.integers(40))]) for _ in range(400)]
    tested = [tuple(rng.choice(names, size=3, replace=False)) for _ in range(400)]
    kept = Reflection(shift, env)
    for (agent, row), feats in zip(calls, tested, strict=True):
        assert kept.check(agent, row, feats) == Reflection(shift, env).check(agent, row, feats)
    reverse = Reflection(FeatureShift.between(env, make(SOURCE)), make(SOURCE))  # source-only
    for (agent, row), feats in zip(calls, tested, strict=True):
        fresh = Reflection(FeatureShift.between(env, make(SOURCE)), make(SOURCE))
        assert reverse.check(agent, row, iter(feats)) == fresh.check(agent, row, list(feats))


# --- the stage ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> ArtifactStore:
    """A tmp store with a tiny no-rubble teacher, its tree, and a short EAA source run."""
    st = ArtifactStore(tmp_path_factory.mktemp("store"))
    teacher = train_teacher(
        TrainTeacherConfig(env=SOURCE, episodes=600, eval_every=600, eval_episodes=5), st
    )
    st.set_name("src-teacher", teacher.id)
    distill(
        DistillConfig(
            iterations=2,
            samples=800,
            teacher_episodes=20,
            rollouts=10,
            heldout_episodes=10,
            eval_episodes=10,
        ),
        teacher.id,
        st,
        name="src-tree",
    )
    advise(
        AdviseConfig(heuristic="early", budget=300, **SMALL),
        "src-teacher",
        "src-tree",
        st,
        name="src-eaa",
    )
    return st


def _transfer(store: ArtifactStore, *, teacher="src-teacher", tree="src-tree", **kw):
    return transfer(
        TransferConfig(target_env=TARGET, **{**SMALL, **kw}),
        store,
        teacher=teacher,
        tree=tree,
    )


def _events(store: ArtifactStore, manifest, topic: str) -> list[dict]:
    return [ev for _, ev in read_events(store.file(manifest, "events.mcap"), topics=topic)]


def test_eaa_transfer_rejects_advice_without_spending_budget(store: ArtifactStore) -> None:
    m = _transfer(store, heuristic="early", budget=5000)
    assert m.stage == "transfer" and m.config["feature_shift"]["target_only"] == sorted(RUBBLE)
    s = summarize(store.file(m, "events.mcap"))
    rejects = _events(store, m, "/reject")
    advice = _events(store, m, "/advice")
    assert rejects, "the rubble target must trigger reflection"
    assert s["counts"]["/reject"] == len(rejects) == m.metrics["n_reject"]
    # early always fires: every consulted (agent, step) is advice, and budget = advice only
    assert m.metrics["n_advice"] == len(advice) == 5000 - m.metrics["budget_left"]
    advised = {(e["episode"], e["step"], e["agent"]) for e in advice}
    for e in rejects:
        assert e["features"] and set(e["features"]) <= RUBBLE
        if e["source"] == "advice":
            assert (e["episode"], e["step"], e["agent"]) not in advised
    curves = json.loads(store.file(m, "curves.json").read_text())
    assert sum(curves["training"]["n_reject"]) == m.metrics["n_reject"]
    assert curves["points"][-1]["n_reject"] == m.metrics["n_reject"]


def test_always_accept_never_rejects(store: ArtifactStore) -> None:
    m = _transfer(store, heuristic="early", always_accept=True)
    assert "n_reject" not in m.metrics
    assert _events(store, m, "/reject") == []
    assert m.metrics["n_advice"] > 0


def test_tree_mode_never_queries_a_network(
    store: ArtifactStore, monkeypatch: pytest.MonkeyPatch
) -> None:
    from eaa_cli.learners.coma import ComaLearner
    from eaa_cli.stages import transfer as transfer_mod

    calls = Counter()
    real_load = transfer_mod.load_teacher

    def load_teacher_spy(st, ref):
        loaded = real_load(st, ref)
        teacher_learner = loaded.learner

        def forbidden(*a, **k):
            calls["teacher network"] += 1
            raise AssertionError("tree mode queried the teacher network")

        teacher_learner.step_logits = forbidden  # type: ignore[method-assign]
        assert isinstance(teacher_learner, ComaLearner)
        return loaded

    monkeypatch.setattr(transfer_mod, "load_teacher", load_teacher_spy)
    m = _transfer(store, heuristic="early", teacher_mode="tree", seed=3)
    assert calls["teacher network"] == 0
    assert m.metrics["n_advice"] > 0 and m.config["teacher_mode"] == "tree"


def _weights(store: ArtifactStore, manifest, name: str) -> dict[str, dict[str, torch.Tensor]]:
    return torch.load(store.file(manifest, name), weights_only=True, map_location="cpu")


def test_nn_transfer_performs_no_update_and_nn_pretrain_does(store: ArtifactStore) -> None:
    teacher = store.resolve("src-teacher")
    start = _weights(store, teacher, "policy.pt")
    frozen = _transfer(store, method="nn-transfer", tree=None)
    after = _weights(store, frozen, "student.pt")
    for part in ("actor", "critic"):
        for key, value in start[part].items():
            assert torch.equal(after[part][key], value), f"nn-transfer changed {part}.{key}"
    assert _events(store, frozen, "/episode") == []  # nothing trained
    returns = [
        p["policy_return"]
        for p in json.loads(store.file(frozen, "curves.json").read_text())["points"]
    ]
    assert len(set(returns)) == 1  # the same greedy policy on the same starts
    pre = _transfer(store, method="nn-pretrain", tree=None)
    moved = _weights(store, pre, "student.pt")
    assert any(not torch.equal(moved["actor"][k], v) for k, v in start["actor"].items())
    assert len(_events(store, pre, "/episode")) == SMALL["episodes"]


def test_scratch_has_no_teacher_and_no_advice(store: ArtifactStore) -> None:
    m = _transfer(store, method="scratch", tree=None)
    s = summarize(store.file(m, "events.mcap"))
    assert s["counts"]["/advice"] == s["counts"]["/reuse"] == s["counts"]["/reject"] == 0
    assert m.metrics["budget"] == 0


def test_continue_without_teacher_explores_only_with_reflect(store: ArtifactStore) -> None:
    src = store.resolve("src-eaa")
    plain = transfer(
        TransferConfig(target_env=TARGET, method="continue", **SMALL), store, from_run="src-eaa"
    )
    explore = transfer(
        TransferConfig(
            target_env=TARGET, method="continue", reflect=True, explore_episodes=20, **SMALL
        ),
        store,
        from_run="src-eaa",
    )
    assert plain.inputs == explore.inputs == [src.id]
    assert _events(store, plain, "/advice") == [] == _events(store, explore, "/advice")
    assert _events(store, plain, "/reject") == []
    # the student kept its source internal models
    models = json.loads(store.file(plain, "internal_model.json").read_text())["models"]
    src_models = json.loads(store.file(src, "internal_model.json").read_text())["models"]
    assert [m["n_nodes"] for m in models] == [m["n_nodes"] for m in src_models]
    rejects = _events(store, explore, "/reject")
    assert all(e["source"] == "internal_model" for e in rejects)
    assert len(rejects) == explore.metrics["n_reject"]


def test_transfer_is_deterministic(store: ArtifactStore) -> None:
    a = _transfer(store, heuristic="mistake", seed=5)
    b = _transfer(store, heuristic="mistake", seed=5)
    assert a.id == b.id
    curves = [json.loads(store.file(m, "curves.json").read_text()) for m in (a, b)]
    assert curves[0] == curves[1]


# --- bad input --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ("usar-14room", "target env usar-14room has 10 actions but the teacher's env"),
        ("pacman-classic", "target env pacman-classic has 4 actions"),
    ],
)
def test_a_target_env_of_other_sizes_is_one_line_error(
    store: ArtifactStore, target: str, message: str
) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        transfer(
            TransferConfig(target_env=target, **SMALL),
            store,
            teacher="src-teacher",
            tree="src-tree",
        )
    assert "\n" not in str(info.value)


def test_bad_combinations_are_refused(store: ArtifactStore) -> None:
    with pytest.raises(ConfigError, match="needs the source student: pass --from-run"):
        transfer(TransferConfig(target_env=TARGET, method="continue"), store)
    with pytest.raises(ConfigError, match="'reflect' is for method 'continue'"):
        TransferConfig(target_env=TARGET, method="eaa", reflect=True)
    with pytest.raises(ConfigError, match="'always_accept' needs advice"):
        TransferConfig(target_env=TARGET, method="scratch", always_accept=True)
    with pytest.raises(ConfigError, match="'method' must be one of"):
        TransferConfig(target_env=TARGET, method="finetune")
    with pytest.raises(ConfigError, match="--from-run needs an EAA run"):
        scratch = _transfer(store, method="scratch", tree=None)
        transfer(TransferConfig(target_env=TARGET, method="continue"), store, from_run=scratch.id)


def test_cli_transfer_runs_and_reports_errors(store: ArtifactStore, cli) -> None:
    base = ["transfer", "--teacher", "src-teacher"]
    small = ["--episodes", "20", "--eval-every", "10", "--eval-episodes", "2"]
    ok = cli(*base, "--target-env", TARGET, "--method", "scratch", *small, "--json", store=store)
    assert ok.exit_code == 0, ok.output
    doc = json.loads(ok.stdout)
    assert doc["kind"] == "run" and doc["stage"] == "transfer"
    bad = cli(*base, "--tree", "src-tree", "--target-env", "usar-14room", store=store)
    assert bad.exit_code != 0
    assert "has 10 actions" in bad.output


def test_legacy_eval_gives_free_advice_only_where_reflection_accepts_it(
    store: ArtifactStore, monkeypatch
) -> None:
    """The original's protocol in a transfer: the teacher advises evaluation episodes for free,
    and, as in training, is not consulted where reflection rejects its advice (a rubble room)."""
    from eaa_cli.advising.reflection import Reflection
    from eaa_cli.advising.teacher import Teacher

    calls: list[tuple[str, int, bool]] = []
    check, advise = Reflection.check, Teacher.advise

    def spy_check(self, agent_idx, obs_row, tested_features=()):
        verdict = check(self, agent_idx, obs_row, tested_features)
        calls.append(("check", agent_idx, verdict is None))
        return verdict

    def spy_advise(self, agent_idx, **kw):
        calls.append(("advise", agent_idx, kw["training"]))
        return advise(self, agent_idx, **kw)

    monkeypatch.setattr(Reflection, "check", spy_check)
    monkeypatch.setattr(Teacher, "advise", spy_advise)
    m = _transfer(store, heuristic="early", budget=50_000, legacy_eval=True)
    points = json.loads(store.file(m, "curves.json").read_text())["points"]
    assert all("legacy_return" in p for p in points)
    free = [k for k, c in enumerate(calls) if c[0] == "advise" and not c[2]]
    assert free, "the legacy evaluation asks the teacher"
    for k in free:  # the check just before a free piece of advice accepted it, for that agent
        kind, agent, accepted = calls[k - 1]
        assert kind == "check" and agent == calls[k][1] and accepted
    assert any(c[0] == "check" and not c[2] for c in calls), "rubble rooms are rejected"
    # the budget pays for training advice only
    assert m.metrics["n_advice"] == 50_000 - m.metrics["budget_left"]
    # ids of runs without it are those from before the option existed
    assert "legacy_eval" not in _transfer(store, heuristic="early").config
    assert m.config["legacy_eval"] is True
    with pytest.raises(ConfigError, match="'legacy_eval' evaluates with the teacher's advice"):
        TransferConfig(target_env=TARGET, method="scratch", legacy_eval=True)


def test_eval_games_stepped_together_reflect_as_the_episodes_one_at_a_time(
    store: ArtifactStore, action_recorder
) -> None:
    """In the target env, a deployed student that reflects on its stored branches (EAA Explore)
    takes the same actions in its evaluation episodes batched as one at a time."""
    from eaa_cli.advising.evaluation import run_eval_episode, run_eval_team_games
    from eaa_cli.seeding import child_seed
    from eaa_cli.stages.advise import load_run

    student = load_run(store, store.resolve("src-eaa").id).student
    assert min(student.model_sizes) > 0
    seeds = [child_seed(9, "eval", k) for k in range(16)]
    played = {}
    for reflect in (False, True):
        env = make(TARGET)
        student.reflection = Reflection(FeatureShift.between(make(SOURCE), env), env)
        student.reflect_reuse = reflect
        alone = []
        for s in seeds:
            one = action_recorder(make(TARGET))
            res = run_eval_episode(one, student, seed=s, deployed=True)
            alone.append((res.episode_return, res.length, one.actions))
        envs = [action_recorder(make(TARGET)) for _ in seeds]
        together = run_eval_team_games(envs, student, seeds, deployed=True)
        assert [(r, n, e.actions) for (r, n), e in zip(together, envs, strict=True)] == alone
        played[reflect] = alone
        # both curves in one batch: a deployed game takes its policy twin's logits until the
        # internal model first changes an action, and still plays its own episode
        policy = []
        for s in seeds:
            one = action_recorder(make(TARGET))
            res = run_eval_episode(one, student, seed=s, deployed=False)
            policy.append((res.episode_return, res.length, one.actions))
        envs = [action_recorder(make(TARGET)) for _ in range(2 * len(seeds))]
        both = run_eval_team_games(
            envs, student, seeds * 2, deployed=[False] * len(seeds) + [True] * len(seeds)
        )
        assert [(r, n, e.actions) for (r, n), e in zip(both, envs, strict=True)] == policy + alone
        assert policy != alone  # the deployed games leave their twins
        # replayable envs: a twin's env skips the steps it shares and catches up when it leaves
        envs = [action_recorder(make(TARGET), replayable=True) for _ in range(2 * len(seeds))]
        shared = run_eval_team_games(
            envs, student, seeds * 2, deployed=[False] * len(seeds) + [True] * len(seeds)
        )
        assert shared == both
        for (_, _, actions), env in zip(policy + alone, envs, strict=True):
            assert env.actions in (actions, [])  # its own steps, or none (a twin all along)
        assert sum(len(e.actions) for e in envs) < sum(n for _, n in both)
    assert played[True] != played[False]  # reflection changes some actions


def test_transfer_students_replay_no_advice_by_default() -> None:
    """The source teacher's advice can be wrong in the target: transfer students do not replay
    it unless asked (``--advice-replay``); 0 keeps the ids of runs before replay existed."""
    from eaa_cli.stages.transfer import transfer_store_config

    for method in ("eaa", "aa", "continue", "scratch"):
        config = TransferConfig(target_env="usar-4room-rubble3", method=method)
        assert config.coma is not None and config.coma.advice_replay == 0
        assert "advice_replay" not in transfer_store_config(config, "usar-4room", {})["coma"]
