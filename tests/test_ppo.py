"""PPO learner: GAE, sampling, importance, the RLlib loss, adaptive KL, resume, learning on toys."""

from __future__ import annotations

import dataclasses
import io
import math

import numpy as np
import pytest
import torch

from eaa_cli.errors import ConfigError
from eaa_cli.learners import LEARNERS, Learner
from eaa_cli.learners.ppo import (
    EpisodeSeeds,
    PPOBatch,
    PPOConfig,
    PPOLearner,
    RolloutBuffer,
    adapt_kl_coeff,
    collect,
    evaluate_greedy,
    gae,
    greedy_actions,
    importance,
    log_softmax,
    ppo_loss,
    sample_actions,
    train,
)
from eaa_cli.seeding import child_seed, make_rng, single_threaded


@pytest.fixture(autouse=True)
def _one_thread():
    """Torch with 2 threads on small tensors is ~7x slower on a busy 2-core machine."""
    with single_threaded():
        yield


# --------------------------------------------------------------------------------------------------
# Toy vector envs (the VecEnv protocol)
# --------------------------------------------------------------------------------------------------


def _seed_list(seeds: int | list[int], n: int) -> list[int]:
    return [child_seed(seeds, g) for g in range(n)] if isinstance(seeds, int) else list(seeds)


class BanditVec:
    """Contextual bandit: obs = one-hot context c; reward 1 iff action == c; 1-step episodes.

    The context of an episode is drawn from its reset seed. Optimal return: 1.
    """

    def __init__(self, n_games: int, n_contexts: int = 4) -> None:
        self.n_games, self.k = n_games, n_contexts
        self.ctx = np.zeros(n_games, dtype=np.int64)
        self.seeds_seen: list[int] = []

    def _context(self, seed: int) -> int:
        self.seeds_seen.append(int(seed))
        return int(make_rng(int(seed), "bandit").integers(self.k))

    def _obs(self) -> np.ndarray:
        return np.eye(self.k, dtype=np.float32)[self.ctx]

    def reset(self, seeds):
        self.ctx = np.array([self._context(s) for s in _seed_list(seeds, self.n_games)])
        return self._obs()

    def step(self, actions):
        reward = (np.asarray(actions) == self.ctx).astype(np.float32)
        return self._obs(), reward, np.ones(self.n_games, bool), np.zeros(self.n_games, bool)

    def reset_games(self, mask, seeds):
        for g in np.flatnonzero(mask):
            self.ctx[g] = self._context(int(seeds[g]))
        return self._obs()


class ChainVec:
    """Chain of ``length`` cells, actions 0 = left, 1 = right; obs = one-hot position.

    Start cell = ``seed % (length - 1)``; reward −1 per step; terminated on reaching the right
    end, truncated after ``limit`` steps. Always-right return: −(length − 1 − start).
    Stepping a finished game raises, as a strict env may.
    """

    def __init__(self, n_games: int, length: int = 5, limit: int = 10) -> None:
        self.n_games, self.length, self.limit = n_games, length, limit
        self.pos = np.zeros(n_games, dtype=np.int64)
        self.t = np.zeros(n_games, dtype=np.int64)
        self.over = np.zeros(n_games, dtype=bool)

    def _obs(self) -> np.ndarray:
        return np.eye(self.length, dtype=np.float32)[self.pos]

    def reset(self, seeds):
        self.pos = np.array([s % (self.length - 1) for s in _seed_list(seeds, self.n_games)])
        self.t[:] = 0
        self.over[:] = False
        return self._obs()

    def step(self, actions):
        assert not self.over.any(), "stepped a finished game"
        a = np.asarray(actions)
        self.pos = np.clip(self.pos + np.where(a == 1, 1, -1), 0, self.length - 1)
        self.t += 1
        terminated = self.pos == self.length - 1
        truncated = ~terminated & (self.t >= self.limit)
        self.over = terminated | truncated
        reward = np.full(self.n_games, -1.0, dtype=np.float32)
        return self._obs(), reward, terminated, truncated

    def reset_games(self, mask, seeds):
        m = np.asarray(mask, bool)
        self.pos[m] = np.asarray(seeds)[m] % (self.length - 1)
        self.t[m] = 0
        self.over[m] = False
        return self._obs()


def _rigged(learner: PPOLearner, action_bias: list[float]) -> PPOLearner:
    """Make the learner's logits constant = ``action_bias`` (actor weights zeroed)."""
    state = learner.policy_state_dict()
    state["actor.weight"].zero_()
    state["actor.bias"] = torch.tensor(action_bias, dtype=torch.float32)
    learner.load_policy_state_dict(state)
    return learner


SMALL = {
    "n_envs": 16,
    "rollout_fragment_length": 8,
    "train_batch_size": 128,
    "sgd_minibatch_size": 32,
    "num_sgd_iter": 6,
    "hidden": 32,
    "lr": 3e-3,
}


def _weights(learner: PPOLearner) -> dict[str, torch.Tensor]:
    return learner.policy_state_dict()


def _random_batch(learner: PPOLearner, n: int, seed: int) -> PPOBatch:
    rng = make_rng(seed, "test-batch")
    obs = (rng.random((n, learner.obs_dim)) > 0.5).astype(np.float32)
    logits, values = learner.policy(obs)
    actions = sample_actions(logits, None, rng)
    return PPOBatch(
        obs=obs,
        actions=actions,
        logp=log_softmax(logits)[np.arange(n), actions].astype(np.float32),
        logits=logits.copy(),
        values=values.copy(),
        advantages=rng.normal(size=n).astype(np.float32),
        value_targets=(values + rng.normal(size=n)).astype(np.float32),
    )


# --------------------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------------------


def test_config_defaults_are_the_originals() -> None:
    cfg = PPOConfig()
    assert (cfg.lr, cfg.gamma, cfg.gae_lambda, cfg.clip_param) == (5e-4, 0.99, 0.8, 0.2)
    assert (cfg.vf_clip_param, cfg.vf_loss_coeff, cfg.entropy_coeff) == (10.0, 0.5, 0.01)
    assert (cfg.kl_coeff, cfg.kl_target) == (0.5, 0.01)
    assert (cfg.train_batch_size, cfg.sgd_minibatch_size, cfg.num_sgd_iter) == (5000, 500, 20)
    assert (cfg.hidden, cfg.dropout, cfg.grad_clip) == (256, 0.5, None)
    assert cfg.n_envs * cfg.rollout_fragment_length == cfg.train_batch_size
    assert (cfg.bootstrap_truncated, cfg.train_on) == (False, "executed")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"lr": 0.0}, "'lr' must be a float > 0; got 0.0."),
        ({"gamma": 1.5}, "'gamma' must be a float in [0, 1]; got 1.5."),
        ({"dropout": 1.0}, "'dropout' must be a float in [0, 1); got 1.0."),
        ({"entropy_coeff": -0.1}, "'entropy_coeff' must be a float >= 0; got -0.1."),
        ({"grad_clip": 0}, "'grad_clip' must be a float > 0 or None; got 0."),
        ({"num_sgd_iter": 0}, "'num_sgd_iter' must be an int >= 1; got 0."),
        (
            {"train_on": "advised"},
            "'train_on' must be one of 'executed', 'executed-behaviour', 'sampled'; got 'advised'.",
        ),
        (
            {"n_envs": 10},
            "'train_batch_size' must equal n_envs × rollout_fragment_length "
            "(10 × 100 = 1000); got 5000.",
        ),
        (
            {"sgd_minibatch_size": 6000},
            "'sgd_minibatch_size' must be an int <= train_batch_size (5000); got 6000.",
        ),
    ],
)
def test_config_validation(kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        PPOConfig(**kwargs)
    assert str(info.value) == message


def test_registered_and_follows_the_protocol() -> None:
    assert LEARNERS.get("ppo") is PPOLearner
    learner = PPOLearner(13, 4, seed=0)
    assert isinstance(learner, Learner)
    assert (learner.obs_dim, learner.n_actions, learner.n_agents) == (13, 4, 1)


# --------------------------------------------------------------------------------------------------
# GAE
# --------------------------------------------------------------------------------------------------

# Four games, three steps, γ = 0.9, λ = 0.5 (γλ = 0.45); hand computation in the comments.
GAE_REWARDS = np.array([[1, 1, 1, 0], [2, 1, 0, 0], [3, 1, 0, 2]], dtype=np.float32)
GAE_VALUES = np.array([[0.5, 0.5, 1, 0], [1, 0.5, 1, 0], [1.5, 0.5, 1, 1]], dtype=np.float32)
GAE_TERM = np.array([[0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=bool)
GAE_TRUNC = np.array([[0, 0, 1, 0], [0, 0, 0, 0], [0, 0, 0, 1]], dtype=bool)
GAE_LAST = np.array([2.0, 2.0, 0.0, 2.0], dtype=np.float32)
GAE_FINAL = np.array([[0, 0, 4, 0], [0, 0, 0, 0], [0, 0, 0, 7]], dtype=np.float32)


def _gae_expected(bootstrap: bool) -> np.ndarray:
    # game 0, no episode end: bootstrap from last_values at the fragment end
    #   A2 = 3 + .9·2 − 1.5 = 3.3; A1 = 2 + .9·1.5 − 1 + .45·3.3 = 3.835;
    #   A0 = 1 + .9·1 − .5 + .45·3.835 = 3.12575
    # game 1, terminated at t=1: A2 = 1 + 1.8 − .5 = 2.3; A1 = 1 − .5 = .5 (no bootstrap, chain
    #   cut); A0 = 1 + .45 − .5 + .45·.5 = 1.175
    # game 2, truncated at t=0 (final value 4): A2 = −1; A1 = .9 − 1 + .45·(−1) = −.55;
    #   A0 = 1 − 1 = 0 without the bootstrap, 1 + .9·4 − 1 = 3.6 with it
    # game 3, terminated AND truncated at t=2 (final value 7): terminated wins, A2 = 2 − 1 = 1;
    #   A1 = .9·1 + .45·1 = 1.35; A0 = .45·1.35 = .6075
    return np.array(
        [
            [3.12575, 1.175, 3.6 if bootstrap else 0.0, 0.6075],
            [3.835, 0.5, -0.55, 1.35],
            [3.3, 2.3, -1.0, 1.0],
        ]
    )


@pytest.mark.parametrize("bootstrap", [False, True])
def test_gae_by_hand(bootstrap: bool) -> None:
    adv, targets = gae(
        GAE_REWARDS,
        GAE_VALUES,
        GAE_TERM,
        GAE_TRUNC,
        GAE_LAST,
        gamma=0.9,
        gae_lambda=0.5,
        final_values=GAE_FINAL if bootstrap else None,
    )
    expected = _gae_expected(bootstrap)
    assert adv.dtype == np.float32 and adv.shape == (3, 4)
    np.testing.assert_allclose(adv, expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(targets, expected + GAE_VALUES, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("bootstrap", [False, True])
def test_buffer_returns_and_batch_layout(bootstrap: bool) -> None:
    buffer = RolloutBuffer(
        3, 4, 2, n_actions=3, gamma=0.9, gae_lambda=0.5, bootstrap_truncated=bootstrap
    )
    for t in range(3):
        assert not buffer.full
        buffer.add(
            np.full((4, 2), t, np.float32),
            np.array([0, 1, 2, t]),
            np.full(4, -float(t)),
            GAE_VALUES[t],
            GAE_REWARDS[t],
            GAE_TERM[t],
            GAE_TRUNC[t],
            logits=np.zeros((4, 3)),
            final_values=GAE_FINAL[t] if bootstrap else None,
        )
    assert buffer.full
    adv, _ = buffer.compute_returns(GAE_LAST)
    np.testing.assert_allclose(adv, _gae_expected(bootstrap), rtol=1e-6, atol=1e-6)
    batch = buffer.batch()
    assert len(batch) == 12
    # time-major flattening: row t·n_envs + env
    np.testing.assert_array_equal(batch.actions, [0, 1, 2, 0, 0, 1, 2, 1, 0, 1, 2, 2])
    np.testing.assert_array_equal(batch.obs[:, 0], np.repeat([0, 1, 2], 4))
    np.testing.assert_allclose(batch.advantages, _gae_expected(bootstrap).reshape(-1), atol=1e-6)
    with pytest.raises(AssertionError, match="full"):
        buffer.add(*([np.zeros(4)] * 7), logits=np.zeros((4, 3)))


def test_reward_scale_scales_the_learning_signal_only() -> None:
    """reward_scale multiplies the rewards inside GAE; the stored rewards stay raw."""
    raw, scaled = (
        RolloutBuffer(3, 4, 2, gamma=0.9, gae_lambda=0.5, reward_scale=k) for k in (1.0, 0.01)
    )
    for buffer, k in ((raw, 1.0), (scaled, 0.01)):
        for t in range(3):
            buffer.add(
                np.zeros((4, 2), np.float32),
                np.zeros(4, np.int64),
                np.zeros(4),
                GAE_VALUES[t] * k,  # the critic predicts in the scaled units
                GAE_REWARDS[t],
                GAE_TERM[t],
                GAE_TRUNC[t],
                logits=np.zeros((4, 4)),
            )
    adv_raw, target_raw = raw.compute_returns(GAE_LAST)
    adv_scaled, target_scaled = scaled.compute_returns(GAE_LAST * 0.01)
    np.testing.assert_allclose(adv_scaled, adv_raw * 0.01, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(target_scaled, target_raw * 0.01, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(scaled.rewards, raw.rewards)  # returns are reported raw
    assert PPOConfig().reward_scale == 0.01 and PPOConfig(reward_scale=1.0).reward_scale == 1.0
    with pytest.raises(ConfigError, match="'reward_scale' must be a float > 0; got 0."):
        PPOConfig(reward_scale=0.0)


def test_buffer_needs_final_values_to_bootstrap() -> None:
    buffer = RolloutBuffer(1, 2, 1, bootstrap_truncated=True)
    with pytest.raises(AssertionError, match="needs final_values"):
        buffer.add(
            np.zeros((2, 1)), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2),
            np.zeros(2, bool), np.array([True, False]), logits=np.zeros((2, 4)),
        )  # fmt: skip


# --------------------------------------------------------------------------------------------------
# Acting: sampling, argmax, importance, numpy forward
# --------------------------------------------------------------------------------------------------


def test_importance_is_the_log_prob_range() -> None:
    logits = np.array([[1.0, 3.0, -2.0, 0.0], [0.5, 0.5, 0.5, 0.5]], dtype=np.float32)
    np.testing.assert_allclose(importance(logits), [5.0, 0.0])
    lp = log_softmax(logits)
    np.testing.assert_allclose(importance(logits), lp.max(1) - lp.min(1), atol=1e-12)
    masks = np.array([[1, 0, 1, 1], [1, 1, 1, 1]], dtype=np.int8)
    np.testing.assert_allclose(importance(logits, masks), [3.0, 0.0])  # 1 − (−2) without a=1
    single = np.array([[0, 0, 1, 0]], dtype=np.int8)
    assert importance(logits[:1], single)[0] == 0.0
    np.testing.assert_allclose(PPOLearner(2, 4, seed=0).importance(logits, masks), [3.0, 0.0])


def test_sampling_is_inverse_cdf_and_respects_masks() -> None:
    probs = np.array([0.1, 0.2, 0.3, 0.4])
    logits = np.tile(np.log(probs), (2000, 1))
    actions = sample_actions(logits, None, make_rng(3, "s"))
    u = make_rng(3, "s").random(2000)  # one uniform per row, in row order
    np.testing.assert_array_equal(actions, np.searchsorted(np.cumsum(probs), u, side="right"))
    freq = np.bincount(actions, minlength=4) / 2000
    np.testing.assert_allclose(freq, probs, atol=0.03)
    masks = np.tile(np.array([1, 0, 1, 0], np.int8), (2000, 1))
    masked = sample_actions(logits, masks, make_rng(4, "s"))
    assert set(np.unique(masked)) == {0, 2}
    assert abs((masked == 2).mean() - 0.75) < 0.03  # 0.3 / (0.1 + 0.3)
    only_last = np.tile(np.array([0, 0, 0, 1], np.int8), (5, 1))
    np.testing.assert_array_equal(sample_actions(logits[:5], only_last, make_rng(5)), [3] * 5)


class _TopUniform:
    """An rng stub whose uniforms are 1: u·total == total, the edge float rounding can reach."""

    def random(self, n: int) -> np.ndarray:
        return np.ones(n)


def test_sampling_never_returns_past_the_last_available_action() -> None:
    logits = np.array([[0.3, 0.1, 0.0, 0.0], [0.0, 0.0, 0.2, 0.0]])
    masks = np.array([[1, 1, 0, 0], [1, 1, 1, 1]], dtype=np.int8)
    np.testing.assert_array_equal(sample_actions(logits, masks, _TopUniform()), [1, 3])


def test_greedy_and_act() -> None:
    logits = np.array([[0.0, 2.0, 2.0, 1.0]])
    assert greedy_actions(logits, None)[0] == 1  # ties go to the lowest index
    assert greedy_actions(logits, np.array([[1, 0, 1, 1]]))[0] == 2
    learner = _rigged(PPOLearner(3, 4, seed=0), [0.0, 0.0, 5.0, 1.0])
    obs = np.zeros((6, 3), np.float32)
    np.testing.assert_array_equal(learner.act(obs, np.ones((6, 4)), explore=False, rng=None), 2)
    masks = np.tile(np.array([1, 1, 0, 1], np.int8), (6, 1))
    np.testing.assert_array_equal(learner.act(obs, masks, explore=False, rng=None), 3)
    sampled = learner.act(obs, masks, explore=True, rng=make_rng(0))
    assert sampled.shape == (6,) and not np.any(sampled == 2)
    with pytest.raises(ValueError, match="needs an rng"):
        learner.act(obs, masks, explore=True, rng=None)


def test_numpy_forward_equals_torch_eval() -> None:
    learner = PPOLearner(13, 4, seed=7)
    obs = (make_rng(1).random((64, 13)) > 0.5).astype(np.float32)
    logits, values = learner.policy(obs)
    assert logits.shape == (64, 4) and values.shape == (64,) and logits.dtype == np.float32
    learner.model.eval()
    with torch.no_grad():
        t_logits, t_values = learner.model(torch.as_tensor(obs))
    np.testing.assert_allclose(logits, t_logits.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(values, t_values.numpy(), rtol=1e-5, atol=1e-6)
    # B = 1 (its own preallocated path) gives the same rows, in fresh arrays
    for row in (3, 7):
        one_logits, one_values = learner.policy(obs[row : row + 1])
        np.testing.assert_allclose(one_logits[0], logits[row], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(one_values[0], values[row], rtol=1e-5, atol=1e-6)
    assert not np.shares_memory(learner.policy(obs[:1])[0], learner.policy(obs[1:2])[0])
    # the numpy copy follows weight changes made through the learner
    learner.update(_random_batch(learner, 100, seed=0))
    with torch.no_grad():
        t_logits, _ = learner.model(torch.as_tensor(obs))
    np.testing.assert_allclose(learner.policy(obs)[0], t_logits.numpy(), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("batch", [1, 2, 20, 33])
def test_policy_rows_is_each_row_alone_bit_for_bit(batch: int) -> None:
    """The evaluation games' forward pass gives every row the numbers of a batch of one."""
    learner = PPOLearner(13, 4, seed=7)
    obs = make_rng(batch).random((batch, 13)).astype(np.float32)
    logits, values = learner.policy_rows(obs)
    assert logits.shape == (batch, 4) and values.shape == (batch,)
    for row in range(batch):
        one_logits, one_values = learner.policy(obs[row : row + 1])
        assert one_logits[0].tobytes() == logits[row].tobytes()
        assert one_values[0].tobytes() == values[row].tobytes()


def test_training_actions_follow_train_on() -> None:
    logits = np.log(np.array([[0.5, 0.25, 0.25], [0.1, 0.1, 0.8]]))
    sampled, executed = np.array([0, 2]), np.array([1, 0])
    for train_on, expected in (("executed", executed), ("sampled", sampled)):
        learner = PPOLearner(2, 3, PPOConfig(train_on=train_on), seed=0)
        actions, logp = learner.training_actions(logits, sampled, executed)
        np.testing.assert_array_equal(actions, expected)
        np.testing.assert_allclose(logp, np.log(np.exp(logits)[[0, 1], expected]), rtol=1e-6)


def test_executed_behaviour_gives_advised_rows_probability_one() -> None:
    logits = np.log(np.array([[0.5, 0.25, 0.25], [0.1, 0.1, 0.8]]))
    sampled, executed = np.array([0, 2]), np.array([0, 0])  # row 0: its own sample; row 1: advice
    learner = PPOLearner(2, 3, PPOConfig(train_on="executed-behaviour"), seed=0)
    actions, logp = learner.training_actions(logits, sampled, executed)
    assert actions.tolist() == [0, 0]
    np.testing.assert_allclose(logp, [np.log(0.5), 0.0], rtol=1e-6)


def test_an_advised_action_the_student_never_takes_keeps_the_loss_finite() -> None:
    # At the rollout the student gave the advised action 3 a log-prob of -200 (what Pacman EAA
    # students reached with "executed" after ~30 updates); the current policy is uniform.
    rollout = np.array([[200.0, 0.0, 0.0, 0.0]], dtype=np.float32)
    current = torch.zeros((1, 4))
    losses = {}
    for mode in ("executed", "executed-behaviour"):
        cfg = PPOConfig(train_on=mode)
        learner = PPOLearner(2, 4, cfg, seed=0)
        actions, logp = learner.training_actions(rollout, np.array([0]), np.array([3]))
        loss, parts = ppo_loss(
            current,
            torch.zeros(1),
            actions=torch.as_tensor(actions),
            old_logp=torch.as_tensor(logp),
            old_logits=torch.as_tensor(rollout),
            advantages=torch.tensor([-1.0]),
            value_targets=torch.zeros(1),
            kl_coeff=0.0,
            config=cfg,
        )
        losses[mode] = float(parts["policy_loss"])
    assert losses["executed"] == float("inf")  # exp(-1.39 + 200) overflows
    # ratio pi(3) = 0.25 under the advisor's probability 1; clipped at 0.8: -A * 0.8
    assert losses["executed-behaviour"] == pytest.approx(0.8)


# --------------------------------------------------------------------------------------------------
# Loss, dropout, update, adaptive KL
# --------------------------------------------------------------------------------------------------


def _loss(**kw: object) -> tuple[float, dict[str, float]]:
    defaults = {"kl_coeff": 0.5, "config": PPOConfig()}
    args = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in kw.items() if k != "actions"}
    total, parts = ppo_loss(**args, actions=torch.as_tensor(kw["actions"]), **defaults)
    return float(total), {k: float(v) for k, v in parts.items()}


def test_loss_by_hand() -> None:
    # Row 0: π = (.5, .5), old logp(a=0) = log .25 → ratio 2, A = +1: min(2, 1.2) = 1.2;
    #   V = 3, target 0: 9 (under the clamp 10). Row 1: same ratio, A = −1: min(−2, −1.2) = −2;
    #   V = 5: 25 clamped to 10. Entropy log 2 per row. Old logits (log .75, log .25):
    #   KL = .75·log(.75/.5) + .25·log(.25/.5) = 0.1308120 per row.
    old = np.log([[0.75, 0.25], [0.75, 0.25]])
    total, parts = _loss(
        logits=np.zeros((2, 2)),
        values=[3.0, 5.0],
        actions=[0, 0],
        old_logp=[math.log(0.25)] * 2,
        old_logits=old,
        advantages=[1.0, -1.0],
        value_targets=[0.0, 0.0],
    )
    kl = 0.75 * math.log(1.5) + 0.25 * math.log(0.5)
    assert parts["policy_loss"] == pytest.approx((-1.2 + 2.0) / 2, abs=1e-6)
    assert parts["vf_loss"] == pytest.approx((9 + 10) / 2, abs=1e-5)
    assert parts["entropy"] == pytest.approx(math.log(2), abs=1e-6)
    assert parts["kl"] == pytest.approx(kl, abs=1e-6)
    expected = 0.4 + 0.5 * 9.5 - 0.01 * math.log(2) + 0.5 * kl
    assert total == pytest.approx(expected, abs=1e-5)


def test_loss_matches_a_direct_computation() -> None:
    rng = make_rng(11)
    n, a = 7, 3
    logits, old_logits = rng.normal(size=(n, a)), rng.normal(size=(n, a))
    actions = rng.integers(a, size=n)
    old_logp = log_softmax(old_logits)[np.arange(n), actions] + rng.normal(scale=0.3, size=n)
    adv, values, targets = rng.normal(size=n), rng.normal(size=n) * 3, rng.normal(size=n) * 3
    total, parts = _loss(
        logits=logits, values=values, actions=actions, old_logp=old_logp,
        old_logits=old_logits, advantages=adv, value_targets=targets,
    )  # fmt: skip
    terms, kls = [], []
    for i in range(n):  # row by row, straight from the formula
        p = np.exp(logits[i]) / np.exp(logits[i]).sum()
        q = np.exp(old_logits[i]) / np.exp(old_logits[i]).sum()
        ratio = p[actions[i]] / math.exp(old_logp[i])
        surrogate = min(adv[i] * ratio, adv[i] * min(max(ratio, 0.8), 1.2))
        vf = min((values[i] - targets[i]) ** 2, 10.0)
        entropy = -(p * np.log(p)).sum()
        terms.append(-surrogate + 0.5 * vf - 0.01 * entropy)
        kls.append((q * np.log(q / p)).sum())
    assert total == pytest.approx(np.mean(terms) + 0.5 * np.mean(kls), rel=1e-5)
    assert parts["kl"] == pytest.approx(np.mean(kls), rel=1e-5)


def test_adaptive_kl_rule() -> None:
    assert adapt_kl_coeff(0.5, 0.03, 0.01) == 0.75
    assert adapt_kl_coeff(0.5, 0.004, 0.01) == 0.25
    assert adapt_kl_coeff(0.5, 0.01, 0.01) == 0.5
    assert adapt_kl_coeff(0.5, 0.02, 0.01) == 0.5  # not > 2·target
    assert adapt_kl_coeff(0.5, 0.005, 0.01) == 0.5  # not < target/2


def test_update_is_one_adam_step_on_the_rllib_loss() -> None:
    """One epoch of one minibatch: the update equals Adam on the hand-written loss."""
    cfg = PPOConfig(
        n_envs=4, rollout_fragment_length=16, train_batch_size=64, sgd_minibatch_size=64,
        num_sgd_iter=1, dropout=0.0, hidden=16, lr=1e-2,
    )  # fmt: skip
    learner = PPOLearner(5, 3, cfg, seed=2)
    twin = PPOLearner(5, 3, cfg, seed=2)
    batch = _random_batch(learner, 64, seed=5)
    batch.advantages = batch.advantages * 3 + 1  # standardisation must undo this
    stats = learner.update(batch)

    adv = batch.advantages.astype(np.float64)
    adv = torch.as_tensor((adv - adv.mean()) / adv.std(), dtype=torch.float32)
    model = twin.model.train()
    logits, values = model(torch.as_tensor(batch.obs))
    logp_all = torch.log_softmax(logits, -1)
    ratio = torch.exp(logp_all[torch.arange(64), batch.actions] - torch.as_tensor(batch.logp))
    surrogate = torch.min(adv * ratio, adv * ratio.clamp(0.8, 1.2))
    vf = ((values - torch.as_tensor(batch.value_targets)) ** 2).clamp(max=10.0)
    entropy = -(logp_all.exp() * logp_all).sum(-1)
    old = torch.log_softmax(torch.as_tensor(batch.logits), -1)
    kl = (old.exp() * (old - logp_all)).sum(-1).mean()
    loss = (-surrogate + 0.5 * vf - 0.01 * entropy).mean() + 0.5 * kl
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    loss.backward()
    opt.step()
    for name, value in model.state_dict().items():
        torch.testing.assert_close(learner.model.state_dict()[name], value, rtol=1e-5, atol=1e-6)
    assert stats["total_loss"] == pytest.approx(float(loss.detach()), rel=1e-5)
    assert stats["kl"] == pytest.approx(float(kl.detach()), abs=1e-6)
    assert stats["kl_coeff"] == 0.5 and stats["n_sgd_steps"] == 1.0
    assert learner.kl_coeff == adapt_kl_coeff(0.5, stats["kl"], 0.01)
    assert learner.n_updates == 1


def test_update_counts_minibatches_and_adapts_kl() -> None:
    cfg = PPOConfig(
        n_envs=10, rollout_fragment_length=10, train_batch_size=100, sgd_minibatch_size=30,
        num_sgd_iter=3, hidden=16,
    )  # fmt: skip
    learner = PPOLearner(4, 3, cfg, seed=0)
    stats = learner.update(_random_batch(learner, 100, seed=1))
    assert stats["n_sgd_steps"] == 9.0  # 3 epochs × (100 // 30) minibatches
    assert learner.kl_coeff == adapt_kl_coeff(0.5, stats["kl"], 0.01)
    used = learner.kl_coeff
    stats = learner.update(_random_batch(learner, 100, seed=2))
    assert stats["kl_coeff"] == used


def test_dropout_in_sgd_only() -> None:
    obs = (make_rng(2).random((40, 13)) > 0.5).astype(np.float32)
    learner = PPOLearner(13, 4, seed=0)  # dropout 0.5
    first = learner.policy(obs)
    np.testing.assert_array_equal(learner.policy(obs)[0], first[0])  # acting is deterministic
    kls = {}
    for p in (0.5, 0.0):
        cfg = PPOConfig(
            dropout=p, lr=1e-12, num_sgd_iter=1, n_envs=1, rollout_fragment_length=40,
            train_batch_size=40, sgd_minibatch_size=40,
        )  # fmt: skip
        learner = PPOLearner(13, 4, cfg, seed=0)
        # the stored logits are the eval-mode ones, so KL(old ‖ new) > 0 only through dropout
        kls[p] = learner.update(_random_batch(learner, 40, seed=3))["kl"]
        assert not learner.model.training  # back in eval mode for acting
    assert kls[0.5] > 1e-3
    # without dropout old and new log-probs differ only by float32 rounding (which depends on the
    # CPU's vector unit): KL = Σ p·(log p − log q) is then a few float32 epsilons at most
    assert kls[0.0] < 8 * np.finfo(np.float32).eps


# --------------------------------------------------------------------------------------------------
# Rollout: collect, evaluate_greedy
# --------------------------------------------------------------------------------------------------


def test_collect_resets_with_per_game_seeds_and_reports_episodes() -> None:
    cfg = PPOConfig(
        n_envs=3, rollout_fragment_length=6, train_batch_size=18, sgd_minibatch_size=6, hidden=8
    )
    learner = _rigged(PPOLearner(5, 2, cfg, seed=0), [0.0, 60.0])  # always right
    vec, seeds = ChainVec(3, length=5), EpisodeSeeds(9, 3)
    obs = vec.reset(seeds.initial())
    starts = [s % 4 for s in seeds.initial()]
    buffer = RolloutBuffer.for_learner(learner)
    obs, stats = collect(vec, learner, buffer, obs, make_rng(0), seeds=seeds)
    assert buffer.full
    np.testing.assert_array_equal(buffer.actions, 1)
    np.testing.assert_array_equal(buffer.rewards, -1.0)
    assert not buffer.truncated.any()
    # game g's first episode takes 4 − start steps; later ones start from child_seed(9, g, e)
    for g in range(3):
        ends = np.flatnonzero(buffer.terminated[:, g])
        assert ends[0] == 3 - starts[g]
        e1_start = child_seed(9, "ppo-game", g, 1) % 4
        if len(ends) > 1:
            assert ends[1] - ends[0] == 4 - e1_start
    assert stats.n_episodes == int(buffer.terminated.sum())
    lengths = [
        int(d) for g in range(3) for d in np.diff([-1, *np.flatnonzero(buffer.terminated[:, g])])
    ]
    assert sorted(stats.lengths) == sorted(lengths)
    assert all(r == -float(n) for r, n in zip(stats.returns, stats.lengths, strict=True))
    np.testing.assert_array_equal(seeds.episode_idx, buffer.terminated.sum(axis=0))
    # the logged log-probs and values are the eval-mode policy's
    logits, values = learner.policy(buffer.obs.reshape(18, 5))
    np.testing.assert_allclose(buffer.values.reshape(18), values, atol=1e-6)
    np.testing.assert_allclose(buffer.logits.reshape(18, 2), logits, atol=1e-6)
    logp = log_softmax(logits)[np.arange(18), buffer.actions.reshape(18)]
    np.testing.assert_allclose(buffer.logp.reshape(18), logp, atol=1e-6)


def test_collect_bootstraps_truncated_steps_from_the_final_obs() -> None:
    cfg = PPOConfig(
        n_envs=2, rollout_fragment_length=5, train_batch_size=10, sgd_minibatch_size=5,
        hidden=8, bootstrap_truncated=True,
    )  # fmt: skip
    learner = _rigged(PPOLearner(5, 2, cfg, seed=0), [60.0, 0.0])  # always left: truncates
    vec, seeds = ChainVec(2, length=5, limit=3), EpisodeSeeds(0, 2)
    obs = vec.reset(seeds.initial())
    buffer = RolloutBuffer.for_learner(learner)
    collect(vec, learner, buffer, obs, make_rng(0), seeds=seeds)
    np.testing.assert_array_equal(buffer.truncated[:, 0], [0, 0, 1, 0, 0])
    assert not buffer.terminated.any()
    # the final obs of a truncated step is cell 0 (the walk left ends there)
    _, v_final = learner.policy(np.eye(5, dtype=np.float32)[[0]])
    np.testing.assert_allclose(buffer.final_values[2], v_final[0], atol=1e-6)
    assert (buffer.final_values[~buffer.truncated] == 0).all()


def test_evaluate_greedy_is_seeded_per_episode() -> None:
    learner = _rigged(PPOLearner(5, 2, PPOConfig(hidden=8), seed=0), [0.0, 1.0])
    expected = [-(4.0 - child_seed(3, "ppo-eval", k) % 4) for k in range(7)]
    for n_games in (1, 3, 10):
        returns = evaluate_greedy(ChainVec(n_games), learner, n_episodes=7, seed=3)
        assert returns == expected


# --------------------------------------------------------------------------------------------------
# Training: determinism, resume, learning
# --------------------------------------------------------------------------------------------------


def test_same_seed_same_weights() -> None:
    cfg = PPOConfig(**SMALL)
    runs = []
    for seed in (0, 0, 1):
        learner = PPOLearner(4, 4, cfg, seed=seed)
        history = train(BanditVec(16), learner, iterations=2, seed=seed)
        runs.append((_weights(learner), history))
    for name, value in runs[0][0].items():
        assert torch.equal(value, runs[1][0][name]), name
    assert runs[0][1] == runs[1][1]
    assert not torch.equal(runs[0][0]["fc1.weight"], runs[2][0]["fc1.weight"])


def test_resume_is_bit_exact() -> None:
    cfg = PPOConfig(**SMALL)

    def iteration(learner, vec, buffer, state) -> None:
        state["obs"], _ = collect(vec, learner, buffer, state["obs"], state["rng"],
                                  seeds=state["seeds"])  # fmt: skip
        buffer.compute_returns(learner.policy(state["obs"])[1])
        learner.update(buffer.batch())

    def setup(learner):
        vec, seeds = BanditVec(16), EpisodeSeeds(5, 16)
        state = {"obs": vec.reset(seeds.initial()), "rng": make_rng(5, "a"), "seeds": seeds}
        return vec, RolloutBuffer.for_learner(learner), state

    straight = PPOLearner(4, 4, cfg, seed=1)
    vec, buffer, state = setup(straight)
    for _ in range(4):
        iteration(straight, vec, buffer, state)

    first = PPOLearner(4, 4, cfg, seed=1)
    vec, buffer, state = setup(first)
    for _ in range(2):
        iteration(first, vec, buffer, state)
    blob = io.BytesIO()
    torch.save(first.state_dict(), blob)
    blob.seek(0)
    resumed = PPOLearner(4, 4, cfg, seed=99)  # the seed comes back from the state
    resumed.load_state_dict(torch.load(blob, weights_only=True))
    for _ in range(2):
        iteration(resumed, vec, buffer, state)

    for name, value in _weights(straight).items():
        assert torch.equal(value, _weights(resumed)[name]), name
    assert resumed.kl_coeff == straight.kl_coeff and resumed.n_updates == 4
    for s, r in zip(
        straight.optimizer.state.values(), resumed.optimizer.state.values(), strict=True
    ):
        assert torch.equal(s["exp_avg_sq"], r["exp_avg_sq"])


def test_state_dict_errors_and_policy_weights() -> None:
    learner = PPOLearner(4, 4, PPOConfig(**SMALL), seed=0)
    with pytest.raises(ConfigError, match="not a PPO learner state"):
        learner.load_state_dict({"format": "eaa.coma.v1"})
    with pytest.raises(ConfigError, match=r"differs in lr"):
        PPOLearner(4, 4, PPOConfig(**{**SMALL, "lr": 1e-3}), seed=0).load_state_dict(
            learner.state_dict()
        )
    with pytest.raises(ConfigError, match="has sizes"):
        PPOLearner(5, 4, PPOConfig(**SMALL), seed=0).load_state_dict(learner.state_dict())
    other = PPOLearner(4, 4, PPOConfig(**SMALL), seed=3)
    other.load_policy_state_dict(learner.policy_state_dict())
    obs = np.eye(4, dtype=np.float32)
    np.testing.assert_array_equal(other.policy(obs)[0], learner.policy(obs)[0])


def test_train_rejects_a_mismatched_vector_env() -> None:
    learner = PPOLearner(4, 4, PPOConfig(**SMALL), seed=0)
    with pytest.raises(ConfigError, match="has 8 games but PPOConfig.n_envs is 16"):
        train(BanditVec(8), learner, iterations=1, seed=0)


def test_learns_the_contextual_bandit() -> None:
    learner = PPOLearner(4, 4, PPOConfig(**SMALL), seed=0)
    seen: list[int] = []
    history = train(
        BanditVec(16), learner, iterations=12, seed=0, callback=lambda i, s: seen.append(i)
    )
    assert seen == list(range(12))
    assert history[-1]["env_steps"] == 12 * 128
    assert history[0]["n_episodes"] == 128.0  # one-step episodes
    assert history[0]["episode_return_mean"] < 0.5  # ≈ 1/4 at random
    returns = evaluate_greedy(BanditVec(10), learner, n_episodes=40, seed=1)
    assert returns == [1.0] * 40


def test_learns_a_short_chain() -> None:
    """Credit assignment through GAE: always right from every start (return −(4 − start))."""
    cfg = PPOConfig(**{**SMALL, "gamma": 0.9})
    learner = PPOLearner(5, 2, cfg, seed=0)
    train(ChainVec(16, length=5, limit=10), learner, iterations=15, seed=0)
    returns = evaluate_greedy(ChainVec(4), learner, n_episodes=12, seed=2)
    assert returns == [-(4.0 - child_seed(2, "ppo-eval", k) % 4) for k in range(12)]


def test_an_update_reports_its_rows_per_source() -> None:
    """An advised student's batch says who decided each row; the update reports, per source,
    the standardised advantage, the behaviour and policy probabilities of the trained action
    before and after the update, and greedy agreement; a batch without sources reports none."""
    from eaa_cli.learners.policy import source_means

    learner = PPOLearner(13, 4, PPOConfig(sgd_minibatch_size=16, num_sgd_iter=2), seed=0)
    rng = np.random.default_rng(0)
    n = 48
    obs = (rng.random((n, 13)) > 0.5).astype(np.float32)
    logits, values = learner.policy(obs)
    actions = rng.integers(0, 4, n)
    logp = log_softmax(logits.astype(np.float64))[np.arange(n), actions].astype(np.float32)
    sources = np.array([0, 1, 2] * (n // 3))
    advantages = rng.normal(size=n).astype(np.float32)
    batch = PPOBatch(
        obs=obs,
        actions=actions,
        logp=logp,
        logits=logits.astype(np.float32),
        values=values.astype(np.float32),
        advantages=advantages,
        value_targets=values.astype(np.float32),
        sources=sources,
    )
    stats = learner.update(batch)
    means = source_means({k: v for k, v in stats.items() if k.startswith("src/")})
    assert set(means) == {"own", "advice", "reuse"}
    assert all(m["rows"] == n // 3 and m["share"] == pytest.approx(1 / 3) for m in means.values())
    adv = (advantages - advantages.mean()) / advantages.std()
    probs = np.exp(log_softmax(logits.astype(np.float64)))[np.arange(n), actions]
    for code, name in enumerate(("own", "advice", "reuse")):
        rows = sources == code
        eps = float(8 * np.finfo(np.float32).eps)
        assert means[name]["advantage"] == pytest.approx(adv[rows].mean(), abs=eps)
        assert means[name]["negative"] == pytest.approx(np.mean(adv[rows] <= 0))
        assert means[name]["pi_taken"] == pytest.approx(probs[rows].mean(), rel=1e-5)
        assert means[name]["behaviour"] == pytest.approx(probs[rows].mean(), rel=1e-5)
        assert 0.0 < means[name]["pi_after"] < 1.0
    plain = dataclasses.replace(batch, sources=None)
    assert not [k for k in learner.update(plain) if k.startswith("src/")]
