"""VIPER on a tiny corridor env with fake teachers: resampling, DAgger relabelling, legacy mode."""

from __future__ import annotations

import numpy as np
import pytest

from eaa_cli.errors import ConfigError
from eaa_cli.seeding import child_seed
from eaa_cli.trees.viper import (
    EVAL_SEED_KEY,
    OracleAnswer,
    Rollouts,
    TeacherOracle,
    ViperConfig,
    _legacy_keep,
    dummy_rows,
    evaluate_policy,
    resample_indices,
    sample_tree_actions,
    viper,
    viper_loss,
)

LEFT, RIGHT, STAY = 0, 1, 2
N_CELLS = 4


class Corridor:
    """Two agents on cells 0..3; obs = one-hot cell; +1 and termination when both sit on cell 3."""

    def __init__(self, limit: int = 6) -> None:
        self.limit = limit
        self.seeds: list[int | None] = []

    def _obs(self):
        obs = np.zeros((2, N_CELLS), np.float32)
        obs[[0, 1], self.pos] = 1.0
        masks = np.ones((2, 3), np.int8)
        masks[self.pos == 0, LEFT] = 0
        masks[self.pos == N_CELLS - 1, RIGHT] = 0
        return obs, masks

    def reset_arrays(self, seed=None):
        self.seeds.append(seed)
        self.pos = np.random.default_rng(seed).integers(0, N_CELLS - 1, size=2)
        self.t = 0
        return self._obs()

    def step_arrays(self, actions):
        for i, a in enumerate(actions):
            if a == LEFT and self.pos[i] > 0:
                self.pos[i] -= 1
            elif a == RIGHT and self.pos[i] < N_CELLS - 1:
                self.pos[i] += 1
        self.t += 1
        done = bool(np.all(self.pos == N_CELLS - 1))
        obs, masks = self._obs()
        return obs, masks, 1.0 if done else 0.0, done, (not done) and self.t >= self.limit


class GoRight:
    """A Markov teacher: right until the last cell, then stay. Logs every call."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def start_episode(self) -> None:
        self.calls.append(("start",))

    def label(self, obs) -> np.ndarray:
        cell = obs.argmax(axis=1)
        return np.where(cell == N_CELLS - 1, STAY, RIGHT).astype(np.int64)

    def query(self, obs, masks, *, rng=None, episode_idx=0) -> OracleAnswer:
        self.calls.append(("query", obs.copy()))
        actions = self.label(obs)
        if rng is not None:  # "training exploration": a random available action half the time
            explore = rng.random(2) < 0.5
            random = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
            actions = np.where(explore, random, actions)
        return OracleAnswer(actions=actions, importance=1.0 + obs.argmax(axis=1).astype(float))

    def record(self, actions) -> None:
        self.calls.append(("record", np.asarray(actions).copy()))


class Parity(GoRight):
    """History-dependent: right on even steps, else stay (not a function of the observation)."""

    def start_episode(self) -> None:
        super().start_episode()
        self.t = 0

    def label(self, obs) -> np.ndarray:
        at_end = obs.argmax(axis=1) == N_CELLS - 1
        return np.where(at_end | (self.t % 2 == 1), STAY, RIGHT).astype(np.int64)

    def record(self, actions) -> None:
        super().record(actions)
        self.t += 1


SMALL = dict(
    n_iterations=3, n_teacher_episodes=5, n_rollouts=5, n_samples=200, n_heldout_episodes=5
)


def run(oracle, **kw):
    config = ViperConfig(**{**SMALL, **kw})
    return viper(
        config,
        env=Corridor(),
        oracle=oracle,
        agents=("a", "b"),
        feature_names=[f"cell {k}" for k in range(N_CELLS)],
        action_names=("left", "right", "stay"),
    )


# --- helpers -----------------------------------------------------------------------------------


def test_viper_loss_importance_or_q_spread() -> None:
    masks = np.array([[1, 1, 0], [1, 0, 1]])
    answer = OracleAnswer(actions=np.array([0, 0]), importance=np.array([2.0, -1.0]))
    assert viper_loss(answer, masks).tolist() == [2.0, 0.0]  # negative importance clips to 0
    q = np.array([[1.0, 4.0, 100.0], [3.0, -50.0, 2.5]])
    with_q = OracleAnswer(actions=np.array([0, 0]), importance=np.zeros(2), q_values=q)
    # V - min Q over the AVAILABLE actions: agent 0 {1, 4} -> 3; agent 1 {3, 2.5} -> 0.5
    assert viper_loss(with_q, masks).tolist() == [3.0, 0.5]


def test_resample_proportional_to_loss() -> None:
    idx = resample_indices(np.array([0.0, 1.0, 3.0]), 40000, np.random.default_rng(0))
    counts = np.bincount(idx, minlength=3)
    assert counts[0] == 0
    assert counts[2] / counts[1] == pytest.approx(3.0, rel=0.05)
    uniform = resample_indices(np.zeros(4), 40000, np.random.default_rng(1))
    assert np.bincount(uniform).min() > 9000


def test_dummy_rows_force_missing_classes() -> None:
    X, y = dummy_rows(np.array([1, 1, 3]), n_features=2, n_actions=5)
    assert y.tolist() == [0, 2, 4]
    assert X.shape == (3, 2) and not X.any()


def test_sample_tree_actions_masks_and_uniform_fallback() -> None:
    rng = np.random.default_rng(0)
    probs = np.array([[0.5, 0.5, 0.0], [0.0, 0.0, 1.0]])
    masks = np.array([[0, 1, 1], [1, 1, 0]])
    draws = np.array([sample_tree_actions(probs, masks, rng) for _ in range(3000)])
    assert set(draws[:, 0]) == {1}  # the only available action with mass
    # agent 1: no available action has mass -> uniform over ALL actions (the original's fallback)
    assert set(draws[:, 1]) == {0, 1, 2}


def test_legacy_filters() -> None:
    config = ViperConfig(legacy=True, legacy_max_length=9, legacy_min_return=20.0)

    def part(length: int, ret: float) -> Rollouts:
        z = np.zeros((length, 2), np.int64)
        return Rollouts(
            obs=np.zeros((length, 2, 1), np.float32),
            prev_actions=z,
            step=np.arange(length),
            masks=np.ones((length, 2, 1), np.int8),
            teacher_actions=z,
            executed=z,
            loss=z.astype(float),
            returns=np.array([ret]),
            lengths=np.array([length]),
        )

    # teacher data: length < 9 and return >= 20; tree data: length <= 9 and return > 20
    assert _legacy_keep(part(8, 20.0), config, teacher=True)
    assert not _legacy_keep(part(9, 20.0), config, teacher=True)
    assert _legacy_keep(part(9, 30.0), config, teacher=False)
    assert not _legacy_keep(part(9, 20.0), config, teacher=False)
    assert not _legacy_keep(part(10, 30.0), config, teacher=False)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"max_depth": 0}, "'max_depth' must be an int >= 1 or None; got 0."),
        ({"n_samples": 0}, "'n_samples' must be an int >= 1; got 0."),
        ({"input_mode": "rgb"}, "'input_mode' must be one of obs, obs+last_action, "),
        ({"criterion": "mse"}, "'criterion' must be one of gini, entropy, log_loss; got 'mse'."),
    ],
)
def test_config_validation(kwargs, message) -> None:
    with pytest.raises(ConfigError) as info:
        ViperConfig(**kwargs)
    assert str(info.value).startswith(message)


# --- the algorithm -----------------------------------------------------------------------------


def test_fake_oracle_satisfies_protocol() -> None:
    assert isinstance(GoRight(), TeacherOracle)


def test_markov_teacher_is_matched_exactly() -> None:
    result = run(GoRight(), input_mode="obs")
    assert result.heldout_fidelity == 1.0
    assert result.heldout_fidelity_per_agent == [1.0, 1.0]
    teacher_return = np.mean(result.log[0]["teacher_return"])
    assert all(r["rollout_return"] == teacher_return for r in result.log[1:])
    # the kept tree is the best one by rollout return (all tie here: fidelity, then the last one)
    assert result.best_iteration == 3
    tree = result.policy.tree("a")
    assert tree.features_used == (3,)  # "am I on the last cell?" is all the teacher uses


def test_oracle_observes_every_step_with_executed_actions() -> None:
    oracle = Parity()
    result = run(oracle, input_mode="obs", n_iterations=1)
    kinds = [c[0] for c in oracle.calls]
    # every episode: start, then (query, record) pairs
    text = "".join({"start": "S", "query": "q", "record": "r"}[k] for k in kinds)
    assert text.replace("qr", "").replace("S", "") == ""
    n_episodes = SMALL["n_heldout_episodes"] + SMALL["n_teacher_episodes"] + SMALL["n_rollouts"]
    assert kinds.count("start") == n_episodes
    # during the tree rollouts (the last episodes) the recorded actions are the TREE's actions
    last_start = len(kinds) - kinds[::-1].index("start") - 1
    queries = [c[1] for c in oracle.calls[last_start:] if c[0] == "query"]
    records = [c[1] for c in oracle.calls[last_start:] if c[0] == "record"]
    for t, (obs, executed) in enumerate(zip(queries, records, strict=True)):
        masks = np.ones((2, 3), np.int8)
        cells = obs.argmax(axis=1)
        masks[cells == 0, LEFT] = 0
        masks[cells == N_CELLS - 1, RIGHT] = 0
        assert executed.tolist() == result.policy.act(obs, masks, None, t).tolist()


def test_dagger_relabels_visited_states_with_the_teacher() -> None:
    result = run(Parity(), input_mode="obs")
    data = result.data
    np.testing.assert_array_equal(result.labels, data.teacher_actions)
    # an observation-only tree cannot follow the parity teacher, so it strays from the labels...
    assert np.any(data.executed != data.teacher_actions)
    # ...and the relabels are the teacher's: right on even steps, stay on odd ones and at the end
    at_end = data.obs.argmax(axis=2) == N_CELLS - 1
    expected = np.where(at_end | (data.step[:, None] % 2 == 1), STAY, RIGHT)
    np.testing.assert_array_equal(data.teacher_actions, expected)
    assert result.heldout_fidelity < 1.0


def test_step_input_lets_the_tree_match_a_parity_teacher() -> None:
    result = run(Parity(), input_mode="obs+last_action+step")
    assert result.heldout_fidelity == 1.0
    assert result.policy.feature_names[-1] == "steps taken"


def test_same_seed_same_trees_and_log() -> None:
    a, b = run(Parity(), seed=3), run(Parity(), seed=3)
    assert a.policy.to_dict() == b.policy.to_dict()
    assert a.log == b.log


def test_legacy_mode_keeps_tree_labels_and_refits_candidates() -> None:
    result = run(
        GoRight(),
        legacy=True,
        input_mode="obs",
        legacy_teacher_steps=60,
        legacy_n_candidates=3,
        legacy_candidate_episodes=4,
    )
    phases = [r["phase"] for r in result.log]
    assert phases == ["teacher", "viper", "viper", "viper", "candidate", "candidate", "candidate"]
    n_teacher = result.log[0]["n_rows"]
    # teacher rows: the executed (ε-sampled) teacher actions; tree rows: the tree's own actions
    np.testing.assert_array_equal(result.labels[:n_teacher], result.data.executed[:n_teacher])
    np.testing.assert_array_equal(result.labels[n_teacher:], result.data.executed[n_teacher:])
    assert result.best_iteration in (0, 1, 2)
    # dummy rows make every action a class, even "left", which no sampled label may contain
    for tree in result.policy.trees:
        assert tree.classes.tolist() == [LEFT, RIGHT, STAY]


def test_evaluate_policy_uses_the_teachers_episode_seeds() -> None:
    result = run(GoRight(), input_mode="obs", n_iterations=1)
    env = Corridor()
    returns = evaluate_policy(env, result.policy, n_episodes=4, seed=11)
    assert env.seeds == [child_seed(11, EVAL_SEED_KEY, k) for k in range(4)]
    assert returns.tolist() == [1.0, 1.0, 1.0, 1.0]
