"""SARSA(0) with CMAC tile coding (the HFO learner): tiles, updates, decision epochs, resume."""

from __future__ import annotations

import copy
import io

import numpy as np
import pytest
import torch

import eaa_cli
from eaa_cli.advising.student import METHODS, Student, run_training_episode
from eaa_cli.envs import make
from eaa_cli.errors import ConfigError
from eaa_cli.events import open_log
from eaa_cli.learners import LEARNERS
from eaa_cli.learners.sarsa import (
    SarsaConfig,
    SarsaLearner,
    TileCoder,
    Transition,
    epsilon_greedy,
    hash_tiles,
    quantize,
    run_episode,
    tile_coordinates,
)
from eaa_cli.seeding import child_seed, make_rng
from eaa_cli.stages.teachers import DEFAULT_LEARNERS, load_teacher
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher
from eaa_cli.store import ArtifactStore, artifact_id

KICK = [1, 1, 1, 0, 0]  # HFO masks: SHOOT, DRIBBLE, PASS when kickable ...
MOVE = [0, 0, 0, 1, 0]  # ... else only MOVE


def obs_with(features: list[float], agent_rows: int = 2) -> np.ndarray:
    """A (2, 24) HFO observation whose SARSA features (raw 6-13) are ``features`` in row 0."""
    obs = np.zeros((agent_rows, 24), dtype=np.float32)
    obs[0, 6:14] = features
    return obs


def sutton_coordinate(q: int, j: int, n_tilings: int) -> int:
    """Sutton's ``tiles`` for one float, tiling j (base = j), as written in tiles.C."""
    if q >= j:
        return q - ((q - j) % n_tilings)
    return q + 1 + ((j - q - 1) % n_tilings) - n_tilings


# --- tile coding ---------------------------------------------------------------------------------


def test_quantize_and_tile_coordinates_by_hand() -> None:
    q = quantize(np.array([0.25, -0.05, 0.0, 1.0, -1.0, 0.3]), resolution=0.1, n_tilings=32)
    assert q.tolist() == [80, -16, 0, 320, -320, 96]
    k = tile_coordinates(np.array([80, -16, 0]), 32)
    assert k[0, :17].tolist() == [2] * 17 and k[0, 17:].tolist() == [1] * 15
    # ⌊(−16 − j)/32⌋: −1 up to j = 16, then −2
    assert k[1, :17].tolist() == [-1] * 17 and k[1, 17:].tolist() == [-2] * 15
    assert k[2, 0] == 0 and k[2, 1:].tolist() == [-1] * 31
    # the coordinate j + 32·k is Sutton's, for negative and positive q alike
    for q_value in range(-70, 71):
        for j in (0, 1, 13, 31):
            coordinate = j + 32 * int(tile_coordinates(np.array([q_value]), 32)[0, j])
            assert coordinate == sutton_coordinate(q_value, j, 32)


def test_collision_free_rows_by_hand() -> None:
    coder = TileCoder(SarsaConfig(), n_actions=5)
    assert (coder.k_min, coder.n_tiles, coder.n_weights) == (-11, 22, 8 * 32 * 22 * 5)
    features = np.zeros((1, 8))
    features[0, 0] = 0.25
    rows = coder.tile_rows(features)
    # row = (v·32 + j)·22 + k − (−11): v0 j0 k2, v0 j17 k1, v1 j0 k0, v1 j5 k−1
    assert rows[0, [0, 17, 32, 37]].tolist() == [13, 386, 715, 824]
    assert len(np.unique(rows)) == 256  # every (feature, tiling) has its own tile
    slots = coder.indices(features)
    assert slots.shape == (1, 5, 256)
    assert slots[0, 2, 0] == 13 * 5 + 2
    assert len(np.unique(slots)) == 5 * 256
    clamped = coder.tile_rows(np.array([[1.7, -3.0, 0, 0, 0, 0, 0, 0]]))
    edge = coder.tile_rows(np.array([[1.0, -1.0, 0, 0, 0, 0, 0, 0]]))
    assert np.array_equal(clamped, edge)


def test_hashing_is_stable_and_in_range() -> None:
    # keys (coordinate j + 32·k, tiling j, feature v, action a)
    slots = hash_tiles(
        np.array([0, 66, -352]),
        np.array([0, 2, 0]),
        np.array([0, 3, 7]),
        np.array([0, 1, 4]),
        2**20,
    )
    assert slots.tolist() == [524904, 897926, 608324]  # fixed forever: stored weights depend on it
    coder = TileCoder(SarsaConfig(memory_size=2**20), n_actions=5)
    idx = coder.indices(np.full((3, 8), 0.25))
    assert idx.shape == (3, 5, 256) and idx.min() >= 0 and idx.max() < 2**20
    assert np.array_equal(idx[0], idx[2])
    assert idx[0, 1, :3].tolist() == [441599, 713992, 995766]
    # feature 0, tiling 0 of 0.25 has coordinate 0 + 32·2 = 64; action 1
    assert idx[0, 1, 0] == hash_tiles(64, 0, 0, 1, 2**20)


def test_hashed_table_learns_the_same_way() -> None:
    """The update is the same with a hashed table; a small one shares weights across tiles."""
    s = np.full(8, 0.25)
    for memory_size, shared in ((2**20, False), (64, True)):
        learner = SarsaLearner(24, 5, SarsaConfig(memory_size=memory_size), seed=0)
        learner.update(Transition(0, s, 1, 1.0))
        # every listed tile's slot moved once (replacing traces), so Q(s, 1) = 256 · 0.1/256
        assert learner.q_value(0, s, 1) == pytest.approx(0.1)
        assert (learner.q_value(0, s, 0) != 0.0) == shared


# --- updates -------------------------------------------------------------------------------------


def test_q_update_on_hand_made_transitions() -> None:
    learner = SarsaLearner(24, 5, seed=0)
    s = np.full(8, 0.0)
    s[0] = 0.25
    s_next = s.copy()
    s_next[0] = 0.30  # shares 16 of feature 0's 32 tiles with s, the other 224 tiles all
    stats = learner.update(Transition(agent_idx=0, features=s, action=1, reward=1.0))
    assert stats["td_error"] == 1.0 and stats["target"] == 1.0
    q = learner.q_values(obs_with(list(s)))
    assert q[0] == pytest.approx([0.0, 0.1, 0.0, 0.0, 0.0], abs=1e-12)  # 256 · 0.1/256 · 1
    assert q[1] == pytest.approx([0.0] * 5)  # the other agent learns nothing
    assert learner.q_value(0, s_next, 1) == pytest.approx(240 * 0.1 / 256)  # 0.09375
    # δ = 0 + γ·Q(s, 1) − Q(s', 1) = 0.1 − 0.09375; Q(s, 1) += 240 · 0.1/256 · δ
    stats = learner.update(Transition(0, s_next, 1, 0.0, next_features=s, next_action=1))
    assert stats["td_error"] == pytest.approx(0.00625)
    assert learner.q_value(0, s, 1) == pytest.approx(0.1005859375)
    assert learner.n_updates == 2


def test_gamma_discounts_the_bootstrap() -> None:
    learner = SarsaLearner(24, 5, SarsaConfig(gamma=0.5, alpha=0.2), seed=0)
    s, s_next = np.full(8, 0.5), np.full(8, -0.5)  # no shared tile
    learner.update(Transition(0, s_next, 2, 1.0))  # Q(s', 2) = 0.2
    stats = learner.update(Transition(0, s, 0, 0.25, next_features=s_next, next_action=2))
    assert stats["target"] == pytest.approx(0.25 + 0.5 * 0.2)
    assert learner.q_value(0, s, 0) == pytest.approx(0.2 * 0.35)


def test_updates_only_at_decision_epochs_and_terminal_update() -> None:
    learner = SarsaLearner(24, 5, seed=0)
    rec = learner.online_recorder(1000)
    s0, s2 = [0.5] * 8, [-0.5] * 8  # tile-disjoint states
    masks = {
        "kick_move": np.array([KICK, MOVE], np.int8),
        "move_move": np.array([MOVE, MOVE], np.int8),
    }
    rec.start(obs_with(s0), masks["kick_move"], None)
    # agent 0 decides DRIBBLE at s0; agent 1 only moves
    rec.step(np.array([1, 3]), 0.0, obs_with([0.1] * 8), masks["move_move"], None)
    assert learner.n_updates == 0  # the first decision has nothing to update
    # nobody can kick: a reward here is carried to agent 0's transition
    rec.step(np.array([3, 3]), 0.5, obs_with(s2), masks["kick_move"], None)
    assert learner.n_updates == 0
    # agent 0 decides PASS at s2: (s0, DRIBBLE) is updated, δ = 0.5 + Q(s2, PASS) − 0
    rec.step(np.array([2, 3]), 1.0, obs_with([0.0] * 8), masks["move_move"], None, terminated=True)
    assert learner.n_updates == 1
    assert learner.q_value(0, np.array(s0), 1) == pytest.approx(0.05)
    _, stats = rec.finish(terminated=True)  # (s2, PASS) toward R = 1, no bootstrap
    assert learner.n_updates == 2
    assert learner.q_value(0, np.array(s2), 2) == pytest.approx(0.1)
    assert learner.q_value(0, np.array(s0), 1) == pytest.approx(0.05)
    assert not learner.weights[1].any()  # agent 1 never decided: no update
    assert stats == {"decisions": 2.0, "updates": 2.0, "td_abs_mean": pytest.approx(0.75)}
    assert rec.episode_return == 1.5


def test_an_episode_without_the_ball_updates_nothing() -> None:
    learner = SarsaLearner(24, 5, seed=0)
    rec = learner.online_recorder(1000)
    move = np.array([MOVE, MOVE], np.int8)
    rec.start(obs_with([0.0] * 8), move, None)
    rec.step(np.array([3, 3]), -1.0, obs_with([0.0] * 8), move, None, terminated=True)
    _, stats = rec.finish(terminated=True)
    assert learner.n_updates == 0 and not learner.weights.any()
    assert stats["decisions"] == 0.0


# --- acting and importance -----------------------------------------------------------------------


def test_importance_is_the_spread_over_available_actions() -> None:
    learner = SarsaLearner(24, 5, seed=0)
    q = np.array([[0.3, -0.2, 0.1, 5.0, -7.0], [0.3, -0.2, 0.1, 5.0, -7.0]])
    masks = np.array([KICK, MOVE], np.int8)
    assert learner.importance(q, masks).tolist() == pytest.approx([0.5, 0.0])
    s = [0.25] * 8
    learner.update(Transition(0, np.array(s), 1, 1.0))
    q = learner.step_logits(obs_with(s))
    assert learner.importance(q, masks)[0] == pytest.approx(0.1)


def test_epsilon_greedy_draws_and_ties() -> None:
    masks = np.array([KICK], np.int8)
    # all tied at ε = 0: one ε draw, then a reservoir draw per tie (argmaxQ)
    rng, ref = np.random.default_rng(5), np.random.default_rng(5)
    got = [int(epsilon_greedy(np.zeros((1, 5)), masks, 0.0, rng)[0]) for _ in range(50)]
    expected = []
    for _ in range(50):
        ref.random()  # the exploration test (never < 0)
        best = 0
        if ref.random() < 1 / 2:
            best = 1
        if ref.random() < 1 / 3:
            best = 2
        expected.append(best)
    assert got == expected
    # within the 1e-4 tolerance is a tie; beyond it the larger value wins
    rng = np.random.default_rng(0)
    near = [
        epsilon_greedy(np.array([[0.0, 5e-5, -1, 9, 9]]), masks, 0.0, rng)[0] for _ in range(400)
    ]
    assert set(near) == {0, 1}
    far = epsilon_greedy(np.array([[0.0, 1e-3, -1, 9, 9]] * 20), np.array([KICK] * 20), 0.0, rng)
    assert set(far.tolist()) == {1}
    # ε = 1: uniform over the available actions only
    explored = epsilon_greedy(np.zeros((3000, 5)), np.array([KICK] * 3000), 1.0, rng)
    counts = np.bincount(explored, minlength=5)
    assert counts[3:].sum() == 0 and counts[:3].min() > 900
    # an agent with one available action takes it and draws nothing
    rng = np.random.default_rng(1)
    before = rng.bit_generator.state
    assert epsilon_greedy(np.ones((2, 5)), np.array([MOVE, MOVE], np.int8), 0.5, rng).tolist() == [
        3,
        3,
    ]
    assert rng.bit_generator.state == before
    # seeded: the same generator seed gives the same actions
    q = np.random.default_rng(2).normal(size=(200, 5))
    a1 = epsilon_greedy(q, np.array([KICK] * 200), 0.3, np.random.default_rng(7))
    a2 = epsilon_greedy(q, np.array([KICK] * 200), 0.3, np.random.default_rng(7))
    assert np.array_equal(a1, a2)


# --- resume, student loop, stage -----------------------------------------------------------------


def _train(learner: SarsaLearner, env, episodes: range) -> None:
    for e in episodes:
        run_episode(
            env, learner, seed=child_seed(3, "env", e), rng=make_rng(3, "act", e), explore=True
        )


def test_state_dict_round_trip_is_an_exact_resume() -> None:
    env = make("hfo-2v2")
    straight = SarsaLearner(24, 5, seed=0)
    _train(straight, env, range(6))
    first = SarsaLearner(24, 5, seed=0)
    _train(first, env, range(3))
    buffer = io.BytesIO()
    torch.save(first.state_dict(), buffer)
    buffer.seek(0)
    resumed = SarsaLearner(24, 5, seed=0)
    resumed.load_state_dict(torch.load(buffer, weights_only=True))
    _train(resumed, env, range(3, 6))
    assert straight.n_updates > 0
    assert np.array_equal(resumed.weights, straight.weights)
    assert resumed.n_updates == straight.n_updates
    with pytest.raises(ConfigError, match="another SarsaConfig"):
        SarsaLearner(24, 5, SarsaConfig(alpha=0.2), seed=0).load_state_dict(first.state_dict())
    with pytest.raises(ConfigError, match="shape"):
        SarsaLearner(24, 5, n_agents=1, seed=0).load_policy_state_dict(first.policy_state_dict())


def test_a_copied_learner_learns_on_its_own() -> None:
    learner = SarsaLearner(24, 5, seed=0)
    twin = copy.deepcopy(learner)
    s = np.full(8, 0.25)
    twin.update(Transition(0, s, 1, 1.0))
    assert twin.step_logits(obs_with(list(s)))[0, 1] == pytest.approx(0.1)
    assert learner.step_logits(obs_with(list(s)))[0, 1] == 0.0


@pytest.mark.parametrize("memory_size", [None, 2**12])
def test_games_stepped_together_give_each_game_its_own_q_values(memory_size) -> None:
    """The batched Q-values of the evaluation games are, bit for bit, those of step_logits in
    an episode of each game's own, on a trained table (collision-free and hashed)."""
    env = make("hfo-2v2")
    learner = SarsaLearner(24, 5, SarsaConfig(memory_size=memory_size), seed=0)
    _train(learner, env, range(4))
    assert learner.n_updates > 0
    rng = np.random.default_rng(1)
    obs = rng.uniform(-1.0, 1.0, (3, 7, 2, 24)).astype(np.float32)
    games = learner.start_games(7)
    before = learner.weights.copy()
    for t in range(3):
        together = games.step_logits(obs[t])
        assert together.shape == (7, 2, 5) and together.dtype == np.float64
        games.record_actions(np.zeros((7, 2), np.int64))
        for g in range(7):
            assert learner.step_logits(obs[t, g]).tobytes() == together[g].tobytes(), (t, g)
        some = np.array([1, 4, 6])  # a subset of the games: their rows of the whole batch
        assert games.step_logits(obs[t], some).tobytes() == together[some].tobytes()
    learner.update(Transition(0, np.full(8, 0.25), 1, 1.0))  # the games keep their snapshot
    assert np.array_equal(games.weights, before)
    assert not np.array_equal(learner.weights, before)


def test_student_loop_drives_sarsa_like_its_own_loop() -> None:
    """The advised student's step (method none) makes the same draws and updates as
    ``run_episode``: step_logits → propose → step → finish."""
    env = make("hfo-2v2")
    own = SarsaLearner(24, 5, seed=0)
    _train(own, env, range(3))
    driven = SarsaLearner(24, 5, seed=0)
    student = Student(
        learner=driven,
        agents=tuple(env.possible_agents),
        method=METHODS.get("none"),
        n_features=24,
        n_actions=5,
        input_mode="obs",
    )
    for e in range(3):
        res = run_training_episode(
            env,
            student,
            None,
            episode_idx=e,
            seed=child_seed(3, "env", e),
            rng=make_rng(3, "act", e),
        )
        assert res.batch is None and res.stats["updates"] == res.stats["decisions"] > 0
    assert np.array_equal(driven.weights, own.weights)


def _hashes(manifest) -> dict[str, str]:
    return {path: out["sha256"] for path, out in manifest.outputs.items()}


HFO_CONFIG = TrainTeacherConfig(env="hfo-2v2", episodes=12, eval_every=6, eval_episodes=3, seed=3)


def test_train_teacher_on_hfo_builds_a_sarsa_teacher(tmp_path) -> None:
    assert DEFAULT_LEARNERS["hfo"] == "sarsa" and LEARNERS.get("sarsa") is SarsaLearner
    store = ArtifactStore(tmp_path / "a")
    manifest = train_teacher(HFO_CONFIG, store)
    assert manifest.kind == "teacher" and manifest.config["learner"] == "sarsa"
    assert {"sarsa", "episodes"} <= set(manifest.config)
    assert not {"coma", "ppo", "iterations"} & set(manifest.config)
    loaded = load_teacher(store, manifest.id)
    assert isinstance(loaded.learner, SarsaLearner) and loaded.env_id == "hfo-2v2"
    # the stored weights are those of the same 12 episodes played here
    replay = SarsaLearner(24, 5, seed=0)
    lengths = []
    for e in range(12):
        res = run_episode(
            make("hfo-2v2"),
            replay,
            seed=child_seed(3, "train-env", e),
            rng=make_rng(3, "train-act", e),
            explore=True,
        )
        lengths.append(res.length)
    assert np.array_equal(loaded.learner.weights, replay.weights)
    assert manifest.metrics["env_steps"] == sum(lengths)
    log = open_log(store.file(manifest, "events.mcap"))
    assert log.counts == {"/episode": 12, "/eval": 3}
    episodes = [e for _, e in log.iter(topics="/episode")]
    assert [e["length"] for e in episodes] == lengths
    assert episodes[0]["epsilon"] == pytest.approx(0.01)

    # an interrupted run resumes to the same bytes
    other = ArtifactStore(tmp_path / "b")

    def crash_at_9(progress) -> None:
        if progress.episode == 9:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_teacher(HFO_CONFIG, other, checkpoint_every=4, progress=crash_at_9)
    seen: list[int] = []
    resumed = train_teacher(
        HFO_CONFIG,
        other,
        resume=True,
        checkpoint_every=4,
        progress=lambda p: seen.append(p.episode),
    )
    assert seen[0] == 9  # continued after the episode-8 checkpoint
    assert resumed.id == manifest.id and _hashes(resumed) == _hashes(manifest)


def test_other_learners_configs_and_ids_do_not_move() -> None:
    usar = TrainTeacherConfig(env="usar-4room-norubble", episodes=16000, seed=0).to_dict()
    assert set(usar) == {
        "env", "env_overrides", "learner", "episodes", "seed", "eval_every", "eval_episodes", "coma"
    }  # fmt: skip
    pacman = TrainTeacherConfig(env="pacman-classic").to_dict()
    assert "sarsa" not in pacman and "coma" not in pacman and "ppo" in pacman
    if eaa_cli.__version__ == "0.1.0":  # the stored USAR teacher's id
        assert artifact_id("train-teacher", usar, [], eaa_cli.__version__) == "f78b37a2e015"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_tilings": 0}, "'n_tilings' must be an int >= 1; got 0."),
        ({"alpha": 0.0}, "'alpha' must be a float > 0; got 0.0."),
        ({"resolution": -0.1}, "'resolution' must be a float > 0; got -0.1."),
        ({"epsilon": 1.5}, "'epsilon' must be a float in [0, 1]; got 1.5."),
        ({"gamma": -1}, "'gamma' must be a float in [0, 1]; got -1."),
        ({"memory_size": 0}, "'memory_size' must be an int >= 1 or None; got 0."),
        ({"tie_tolerance": -1e-4}, "'tie_tolerance' must be a float >= 0; got -0.0001."),
        ({"feature_high": -1.0}, "'feature_high' must be a float > feature_low (-1.0); got -1.0."),
        (
            {"feature_low": -1e6},
            "the collision-free tile table over [-1000000.0, 1.0] at 'resolution' 0.1 needs "
            "81,920,082,176 lookup entries (max 50,000,000); narrow the feature range or hash the "
            "tiles with 'memory_size' (e.g. 2**20)",
        ),
        (
            {"feature_indices": (6, 6)},
            "'feature_indices' must be a non-empty tuple of distinct ints >= 0; got (6, 6).",
        ),
    ],
)
def test_bad_config_raises_config_error(kwargs, message) -> None:
    with pytest.raises(ConfigError) as err:
        SarsaConfig(**kwargs)
    assert str(err.value) == message


def test_bad_sizes_raise_config_error() -> None:
    with pytest.raises(ConfigError, match=r"'feature_indices' must index the 8 observation"):
        SarsaLearner(8, 5, seed=0)
    with pytest.raises(ConfigError, match=r"^'n_agents' must be an int >= 1; got 0\.$"):
        SarsaLearner(24, 5, n_agents=0, seed=0)
    with pytest.raises(ConfigError, match=r"^'episodes' must be an int >= 1; got 0\.$"):
        TrainTeacherConfig(env="hfo-2v2", episodes=0)
    assert SarsaConfig(feature_indices=[6, 7]).feature_indices == (6, 7)  # read back from JSON
