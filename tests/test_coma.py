"""COMA learner: pure helpers on hand-computed cases, gradients against a torch port of the original
update, determinism, resume, masking, and a short real training run on USAR."""

from __future__ import annotations

import dataclasses
import io
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import torch

from eaa_cli.envs import make
from eaa_cli.errors import ConfigError, UnknownNameError
from eaa_cli.learners import LEARNERS, Learner
from eaa_cli.learners import coma as coma_module
from eaa_cli.learners.coma import (
    ComaActor,
    ComaConfig,
    ComaCritic,
    ComaLearner,
    EpisodeBatch,
    actor_inputs,
    critic_inputs,
    epsilon_at,
    evaluate,
    greedy_actions,
    id_document,
    importance,
    policy_probs,
    run_episode,
    sample_actions,
    td_lambda_targets,
)
from eaa_cli.learners.coma_nets import clip_grad_norm_
from eaa_cli.learners.policy import source_means
from eaa_cli.seeding import child_seed, make_rng

# --------------------------------------------------------------------------------------------------
# A tiny env with the USAR fast-path API (reset_arrays / step_arrays / state / config.episode_limit)
# --------------------------------------------------------------------------------------------------


class FakeEnv:
    """Two agents on a 3-cell line; +10 and termination when both stand on cell 2.

    Actions: 0 left, 1 right, 2 stay; "left" is unavailable on cell 0 and "right" on cell 2.
    Observation: one-hot of the own cell ++ [teammate on the same cell]. State: both one-hots.
    """

    possible_agents = ("medic", "engineer")
    obs_dim, state_dim, n_actions = 4, 6, 3

    def __init__(self, episode_limit: int = 6) -> None:
        self.config = SimpleNamespace(episode_limit=episode_limit)

    def _observe(self):
        obs = np.zeros((2, 4), np.float32)
        obs[[0, 1], self.pos] = 1.0
        obs[:, 3] = float(self.pos[0] == self.pos[1])
        masks = np.ones((2, 3), np.int8)
        for i, p in enumerate(self.pos):
            masks[i, 0] = p > 0
            masks[i, 1] = p < 2
        return obs, masks

    def reset_arrays(self, seed=None):
        rng = np.random.default_rng(seed)
        self.pos = [int(rng.integers(2)), int(rng.integers(2))]
        self.t = 0
        return self._observe()

    def step_arrays(self, actions):
        for i, a in enumerate(actions):
            self.pos[i] = min(2, max(0, self.pos[i] + {0: -1, 1: 1, 2: 0}[int(a)]))
        self.t += 1
        done = self.pos == [2, 2]
        obs, masks = self._observe()
        truncated = not done and self.t >= self.config.episode_limit
        return obs, masks, 10.0 if done else 0.0, done, truncated, int(done)

    def state(self):
        s = np.zeros(6, np.float32)
        s[self.pos[0]] = 1.0
        s[3 + self.pos[1]] = 1.0
        return s


def fake_learner(seed: int = 0, **config) -> ComaLearner:
    return ComaLearner(ComaConfig(**config), obs_dim=4, state_dim=6, n_actions=3, seed=seed)


def train(env, learner: ComaLearner, n_episodes: int, rng: np.random.Generator, start: int = 0):
    returns = []
    for k in range(start, start + n_episodes):
        learner.begin_training_episode()
        batch, ret = run_episode(env, learner, seed=child_seed(7, "env", k), rng=rng, explore=True)
        learner.update(batch)
        returns.append(ret)
    return returns


def random_batch(rng, n_steps, *, obs_dim=4, state_dim=6, n_actions=3, terminated=False, eps=0.3):
    masks = (rng.random((n_steps + 1, 2, n_actions)) < 0.7).astype(np.int8)
    masks[..., 0] = 1
    actions = np.zeros((n_steps, 2), np.int64)
    for t in range(n_steps):
        for i in range(2):
            actions[t, i] = rng.choice(np.flatnonzero(masks[t, i]))
    return EpisodeBatch(
        obs=(rng.random((n_steps + 1, 2, obs_dim)) < 0.4).astype(np.float32),
        states=(rng.random((n_steps + 1, state_dim)) < 0.4).astype(np.float32),
        actions=actions,
        masks=masks,
        rewards=np.where(rng.random(n_steps) < 0.3, 10.0, 0.0).astype(np.float32),
        terminated=terminated,
        epsilon=eps,
    )


# --------------------------------------------------------------------------------------------------
# TD(λ) targets
# --------------------------------------------------------------------------------------------------


def td_lambda_original(rewards, q_next, terminated, mask, gamma, lam):
    """Direct O(T²) port of the original ``common/utils.py:td_lambda_target`` (spec §2.4)."""
    n_steps, n_agents = q_next.shape
    g = np.zeros((n_steps, n_agents, n_steps))
    for t in range(n_steps - 1, -1, -1):
        g[t, :, 0] = (rewards[t] + gamma * q_next[t] * (1 - terminated[t])) * mask[t]
        for n in range(1, n_steps - t):
            g[t, :, n] = (rewards[t] + gamma * g[t + 1, :, n - 1]) * mask[t]
    y = np.zeros((n_steps, n_agents))
    for t in range(n_steps):
        returns = np.zeros(n_agents)
        for n in range(1, n_steps - t):
            returns += lam ** (n - 1) * g[t, :, n - 1]
        y[t] = (1 - lam) * returns + lam ** (n_steps - t - 1) * g[t, :, n_steps - t - 1]
    return y


@pytest.mark.parametrize("n_steps", [1, 2, 3, 7, 15, 50])
@pytest.mark.parametrize("case", ["terminated", "truncated", "padded"])
def test_td_lambda_equals_original_quadratic_formula(n_steps, case):
    rng = np.random.default_rng(n_steps)
    for _ in range(5):
        rewards = np.where(rng.random(n_steps) < 0.3, 10.0, 0.0)
        q_next = rng.normal(0, 5, (n_steps, 2))
        terminated = np.zeros(n_steps)
        mask = np.ones(n_steps)
        if case == "terminated":
            terminated[-1] = 1
        elif case == "padded":  # as the original's padded batch: terminated + masked after the end
            end = int(rng.integers(1, n_steps + 1))
            terminated[end - 1 :] = 1
            mask[end:] = 0
        gamma, lam = rng.uniform(0.5, 1.0), rng.uniform(0.0, 1.0)
        got = td_lambda_targets(rewards, q_next, terminated, mask, gamma, lam)
        want = td_lambda_original(rewards, q_next, terminated, mask, gamma, lam)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)


def test_td_lambda_hand_computed_three_steps():
    # γ = λ = 0.5, r = (0, 0, 10), q_next = (1, 2, 3) for agent 0 and (0, 0, 0) for agent 1.
    rewards = [0.0, 0.0, 10.0]
    q_next = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    ones = np.ones(3)
    # terminated: y2 = 10; y1 = .5·(.5·2 + .5·10) = 3; y0 = .5·(.5·1 + .5·3) = 1
    y = td_lambda_targets(rewards, q_next, [0, 0, 1], ones, 0.5, 0.5)
    np.testing.assert_allclose(y[:, 0], [1.0, 3.0, 10.0])
    np.testing.assert_allclose(y[:, 1], [0.625, 2.5, 10.0])
    # truncated: the last step bootstraps from q_next[2] = 3 -> y2 = 11.5, y1 = 3.375, y0 = 1.09375
    y = td_lambda_targets(rewards, q_next, [0, 0, 0], ones, 0.5, 0.5)
    np.testing.assert_allclose(y[:, 0], [1.09375, 3.375, 11.5])


# --------------------------------------------------------------------------------------------------
# ε schedule, policy, importance, greedy
# --------------------------------------------------------------------------------------------------


def test_epsilon_schedule_matches_original():
    cfg = ComaConfig()
    assert epsilon_at(cfg, 0) == 0.5
    for k in (1, 10, 100, 500, 750):
        assert epsilon_at(cfg, k) == pytest.approx(0.5 - 0.00064 * k, abs=1e-12)
    assert epsilon_at(cfg, 750) > 0.02  # float rounding: one more decrement happens
    assert epsilon_at(cfg, 751) == pytest.approx(0.01936, abs=1e-12)
    assert epsilon_at(cfg, 5000) == epsilon_at(cfg, 751)
    learner = fake_learner()
    seen = [learner.epsilon] + [learner.begin_training_episode() for _ in range(800)]
    assert seen == [epsilon_at(cfg, k) for k in range(801)]
    assert learner.n_train_episodes == 800


LOGITS = np.log(np.array([[1.0, 2.0, 3.0, 4.0]]))  # softmax = (.1, .2, .3, .4)
MASK = np.array([[1, 0, 1, 1]], np.int8)


def test_policy_probs_hand_computed():
    # ε = .2: .8·softmax + .2/3 on available = (.14667, 0, .30667, .38667), sum .84
    want = np.array([[0.44 / 3, 0.0, 0.92 / 3, 1.16 / 3]]) / 0.84
    got = policy_probs(LOGITS, MASK, 0.2)
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert got.sum() == pytest.approx(1.0) and got[0, 1] == 0.0
    np.testing.assert_allclose(policy_probs(LOGITS, MASK, 0.0), [[0.125, 0.0, 0.375, 0.5]])
    torch_probs = policy_probs(torch.tensor(LOGITS, dtype=torch.float32), torch.tensor(MASK), 0.2)
    np.testing.assert_allclose(torch_probs.numpy(), want, rtol=1e-6)


def test_policy_probs_rows_sum_to_one_and_mask():
    rng = np.random.default_rng(0)
    logits = rng.normal(0, 5, (200, 6))
    masks = (rng.random((200, 6)) < 0.5).astype(np.int8)
    masks[np.arange(200), rng.integers(0, 6, 200)] = 1
    for eps in (0.0, 0.02, 0.5, 1.0):
        p = policy_probs(logits, masks, eps)
        np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=1e-12)
        assert (p[masks == 0] == 0).all() and (p[masks == 1] > 0).all()


def test_sample_actions_follows_policy_and_never_picks_masked():
    rng = make_rng(0, "sample")
    logits = np.array([[0.0, 1.0, 2.0, -1.0], [3.0, 0.0, 0.0, 0.0]], np.float32)
    masks = np.array([[1, 0, 1, 1], [0, 1, 1, 0]], np.int8)
    draws = np.array([sample_actions(logits, masks, 0.3, rng) for _ in range(20000)])
    assert set(np.unique(draws[:, 0])) <= {0, 2, 3} and set(np.unique(draws[:, 1])) <= {1, 2}
    want = policy_probs(logits, masks, 0.3)
    for i in range(2):
        freq = np.bincount(draws[:, i], minlength=4) / len(draws)
        np.testing.assert_allclose(freq, want[i], atol=0.012)
    a = sample_actions(logits, masks, 0.3, make_rng(1, "x"))
    b = sample_actions(logits, masks, 0.3, make_rng(1, "x"))
    assert (a == b).all() and a.dtype == np.int64


def test_importance_is_logit_spread_over_available_actions():
    logits = np.array([[1.0, 5.0, -2.0, 3.0], [7.0, 0.5, 0.0, 0.0]])
    masks = np.array([[1, 0, 1, 1], [0, 1, 0, 0]])
    np.testing.assert_allclose(importance(logits, masks), [5.0, 0.0])


def test_greedy_actions_respect_mask_and_break_ties_low():
    logits = np.array([[2.0, 5.0, 5.0, 1.0], [2.0, 5.0, 5.0, 1.0], [9.0, 1.0, 1.0, 0.0]])
    masks = np.array([[1, 1, 1, 1], [1, 0, 1, 1], [0, 1, 1, 1]])
    assert greedy_actions(logits, masks).tolist() == [1, 2, 1]


# --------------------------------------------------------------------------------------------------
# Inputs and networks
# --------------------------------------------------------------------------------------------------


def test_critic_input_layout_hand_made_two_step_episode():
    states = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]], np.float32)
    obs = np.arange(12, dtype=np.float32).reshape(3, 2, 2) + 1.0
    actions = np.array([[0, 2], [1, 1]])
    x = critic_inputs(states, obs, actions, n_actions=3)
    # blocks: state [0:2], obs [2:4], joint u_{t-1} [4:10], joint u_t own-zeroed [10:16], id [16:18]
    assert x.shape == (3, 2, 18)
    np.testing.assert_array_equal(x[:, 0, 0:2], states)
    np.testing.assert_array_equal(x[:, 1, 2:4], obs[:, 1])
    zeros6 = [0.0] * 6
    # t = 0: no previous action; agent 0 sees only the engineer's u_0 = 2 -> column 3 + 2
    assert x[0, 0, 4:10].tolist() == zeros6
    assert x[0, 0, 10:16].tolist() == [0, 0, 0, 0, 0, 1]
    # the engineer sees only the medic's u_0 = 0
    assert x[0, 1, 10:16].tolist() == [1, 0, 0, 0, 0, 0]
    # t = 1: u_0 = (0, 2) as the previous joint action for both agents; u_1 = (1, 1)
    assert x[1, 0, 4:10].tolist() == [1, 0, 0, 0, 0, 1] == x[1, 1, 4:10].tolist()
    assert x[1, 0, 10:16].tolist() == [0, 0, 0, 0, 1, 0]
    assert x[1, 1, 10:16].tolist() == [0, 1, 0, 0, 0, 0]
    # t = 2 (the "next" input of t = 1): previous = u_1, no current joint action
    assert x[2, 0, 4:10].tolist() == [0, 1, 0, 0, 1, 0] and x[2, 0, 10:16].tolist() == zeros6
    assert x[:, 0, 16:].tolist() == [[1, 0]] * 3 and x[:, 1, 16:].tolist() == [[0, 1]] * 3


def original_critic_inputs(states, obs, actions, n_actions):
    """Port of ``coma.py:_get_critic_inputs`` (per transition, inputs and inputs_next)."""
    n_steps, n_agents = actions.shape
    onehot = np.eye(n_actions)[actions].reshape(n_steps, -1)  # joint one-hot u_t
    own_zero = np.repeat(1 - np.eye(n_agents), n_actions, axis=1)
    eye = np.eye(n_agents)
    inputs, inputs_next = [], []
    for t in range(n_steps):
        u_now = np.tile(onehot[t], (n_agents, 1))
        u_next = np.tile(onehot[t + 1] if t < n_steps - 1 else 0 * onehot[t], (n_agents, 1))
        u_last = np.tile(onehot[t - 1] if t > 0 else 0 * onehot[t], (n_agents, 1))
        s, s_next = np.tile(states[t], (n_agents, 1)), np.tile(states[t + 1], (n_agents, 1))
        inputs.append(np.hstack([s, obs[t], u_last, u_now * own_zero, eye]))
        inputs_next.append(np.hstack([s_next, obs[t + 1], u_now, u_next * own_zero, eye]))
    return np.stack(inputs), np.stack(inputs_next)


def test_critic_inputs_equal_original_per_transition_construction():
    rng = np.random.default_rng(3)
    for n_steps in (1, 4, 15):
        b = random_batch(rng, n_steps, obs_dim=16, state_dim=56, n_actions=6)
        x = critic_inputs(b.states, b.obs, b.actions, 6)
        want_now, want_next = original_critic_inputs(b.states, b.obs, b.actions, 6)
        assert x.shape[-1] == 98
        np.testing.assert_array_equal(x[:-1], want_now)
        np.testing.assert_array_equal(x[1:], want_next)


def test_actor_input_layout():
    obs = np.array([[[0.5, 0.25]] * 2] * 3, np.float32)
    x = actor_inputs(obs, np.array([[2, 0], [1, 1]]), n_actions=3)
    assert x.shape == (2, 2, 7)
    assert x[0, 0].tolist() == [0.5, 0.25, 0, 0, 0, 1, 0]
    assert x[1, 0].tolist() == [0.5, 0.25, 0, 0, 1, 1, 0]  # medic's previous action 2
    assert x[1, 1].tolist() == [0.5, 0.25, 1, 0, 0, 0, 1]  # engineer's previous action 0


def test_networks_have_the_original_module_names_and_shapes():
    learner = ComaLearner(ComaConfig(), obs_dim=16, state_dim=56, n_actions=6, seed=0)
    actor = {k: tuple(v.shape) for k, v in learner.actor.state_dict().items()}
    assert actor == {
        "fc1.weight": (64, 24),
        "fc1.bias": (64,),
        "rnn.weight_ih": (192, 64),
        "rnn.weight_hh": (192, 64),
        "rnn.bias_ih": (192,),
        "rnn.bias_hh": (192,),
        "fc2.weight": (6, 64),
        "fc2.bias": (6,),
    }
    critic = {k: tuple(v.shape) for k, v in learner.critic.state_dict().items()}
    assert critic == {
        "fc1.weight": (128, 98),
        "fc1.bias": (128,),
        "fc2.weight": (128, 128),
        "fc2.bias": (128,),
        "fc3.weight": (6, 128),
        "fc3.bias": (6,),
    }
    big = ComaLearner(ComaConfig(), obs_dim=56, state_dim=176, n_actions=10, seed=0)
    assert (big.actor_input_dim, big.critic_input_dim) == (68, 274)
    assert isinstance(big.actor, ComaActor) and isinstance(big.critic, ComaCritic)


def test_initialisation_is_seeded_without_touching_global_rng():
    before = torch.random.get_rng_state()
    a, b, c = fake_learner(seed=1), fake_learner(seed=1), fake_learner(seed=2)
    assert torch.equal(torch.random.get_rng_state(), before)
    assert torch.equal(a.actor.fc1.weight, b.actor.fc1.weight)
    assert not torch.equal(a.actor.fc1.weight, c.actor.fc1.weight)
    for key, value in a.critic.state_dict().items():  # the target starts as a copy of the critic
        assert torch.equal(value, a.target_critic.state_dict()[key])


def test_step_logits_equal_the_torch_grucell_forward_with_executed_last_actions():
    learner = ComaLearner(ComaConfig(), obs_dim=16, state_dim=56, n_actions=6, seed=4)
    rng = np.random.default_rng(0)
    obs = (rng.random((6, 2, 16)) < 0.3).astype(np.float32)
    executed = rng.integers(0, 6, (6, 2))
    learner.start_episode()
    hidden = torch.zeros(2, 64)
    for t in range(6):
        last = np.zeros((2, 6), np.float32)
        if t > 0:
            last[[0, 1], executed[t - 1]] = 1.0
        inp = torch.from_numpy(np.hstack([obs[t], last, np.eye(2, dtype=np.float32)]))
        want, hidden = learner.actor(inp, hidden)
        np.testing.assert_allclose(learner.step_logits(obs[t]), want.numpy(), atol=2e-6)
        learner.record_actions(executed[t])
    unrolled = learner.actor.unroll(torch.from_numpy(actor_inputs(obs, executed, 6)))
    np.testing.assert_allclose(unrolled[-1].numpy(), want.numpy(), atol=2e-6)


# --------------------------------------------------------------------------------------------------
# The update against a torch port of the original ``COMA.learn``
# --------------------------------------------------------------------------------------------------


def original_update_losses(learner: ComaLearner, batch: EpisodeBatch):
    """The original's critic and actor losses with torch autograd (per-step loops, O(T²) TD(λ)).

    With ``learner.config.guided_*`` set and ``batch.sources``, the actor loss is the guided one
    written out directly: weight ``max(A, 0)`` (nonnegative) ``+ λ`` on rows with a source > 0.
    """
    cfg, n_actions = learner.config, learner.n_actions
    n_steps = batch.n_steps
    u = torch.from_numpy(batch.actions)
    now, nxt = original_critic_inputs(batch.states, batch.obs, batch.actions, n_actions)
    q_evals, q_targets = [], []
    for t in range(n_steps):
        q_evals.append(learner.critic(torch.tensor(now[t], dtype=torch.float32)))
        q_targets.append(learner.target_critic(torch.tensor(nxt[t], dtype=torch.float32)))
    q_values = torch.stack(q_evals)
    q_next = torch.stack(q_targets).detach()
    u_next = torch.cat([u[1:], torch.zeros(1, 2, dtype=torch.long)])
    q_taken = q_values.gather(2, u[..., None]).squeeze(2)
    q_next_taken = q_next.gather(2, u_next[..., None]).squeeze(2).numpy()
    terminated = np.zeros(n_steps)
    terminated[-1] = batch.terminated
    y = td_lambda_original(
        batch.rewards, q_next_taken, terminated, np.ones(n_steps), cfg.gamma, cfg.td_lambda
    )
    critic_loss = ((torch.tensor(y, dtype=torch.float32) - q_taken) ** 2).sum() / (2 * n_steps)

    hidden = torch.zeros(2, learner.config.rnn_hidden_dim)
    probs = []
    for t in range(n_steps):
        last = np.zeros((2, n_actions), np.float32)
        if t > 0:
            last[[0, 1], batch.actions[t - 1]] = 1.0
        inp = np.hstack([batch.obs[t], last, np.eye(2, dtype=np.float32)])
        logits, hidden = learner.actor(torch.from_numpy(inp), hidden)
        probs.append(torch.softmax(logits, dim=-1))
    action_prob = torch.stack(probs)
    avail = torch.from_numpy(batch.masks[:n_steps].astype(np.float32))
    eps = batch.epsilon
    n_avail = avail.sum(dim=-1, keepdim=True)
    action_prob = (1 - eps) * action_prob + torch.ones_like(action_prob) * eps / n_avail
    action_prob[avail == 0] = 0.0
    action_prob = action_prob / action_prob.sum(dim=-1, keepdim=True)
    action_prob[avail == 0] = 0.0
    pi_taken = action_prob.gather(2, u[..., None]).squeeze(2)
    baseline = (q_values * action_prob).sum(dim=2).detach()
    advantage = (q_taken - baseline).detach()
    if batch.sources is not None:
        guided = torch.from_numpy(batch.sources > 0)
        guided_adv = advantage
        if cfg.guided_advantage == "nonnegative":
            guided_adv = torch.clamp(advantage, min=0.0)
        imitate = guided
        if cfg.guided_imitation_of == "advice":  # fresh advice only, not internal-model reuse
            imitate = torch.from_numpy(batch.sources == 1)
        if cfg.guided_imitation_until == "greedy":  # only where u is not the greedy action yet
            greedy = torch.where(avail > 0, action_prob, -1.0).argmax(dim=2)
            imitate = guided & (greedy != u)
        advantage = torch.where(guided, guided_adv, advantage) + torch.where(
            imitate, cfg.guided_imitation, 0.0
        )
    actor_loss = -(advantage * torch.log(pi_taken)).sum() / (2 * n_steps)
    return critic_loss, actor_loss


def autograd_gradients(learner: ComaLearner, batch: EpisodeBatch):
    for module in (learner.actor, learner.critic):
        module.requires_grad_(True)
        module.zero_grad()
    try:
        critic_loss, actor_loss = original_update_losses(learner, batch)
        critic_loss.backward()
        actor_loss.backward()
        return (
            [p.grad.numpy().copy() for p in learner.critic.parameters()],
            [p.grad.numpy().copy() for p in learner.actor.parameters()],
            critic_loss.item(),
            actor_loss.item(),
        )
    finally:
        for module in (learner.actor, learner.critic):
            module.requires_grad_(False)


@pytest.mark.parametrize("terminated", [True, False])
@pytest.mark.parametrize("n_steps", [1, 5, 15])
def test_gradients_equal_autograd_of_the_original_losses(terminated, n_steps):
    learner = ComaLearner(ComaConfig(), obs_dim=16, state_dim=56, n_actions=6, seed=n_steps)
    rng = np.random.default_rng(n_steps)
    for _ in range(3):  # move the target critic and actor away from their initial values
        learner.update(random_batch(rng, 8, obs_dim=16, state_dim=56, n_actions=6))
    np.copyto(learner._target.flat, learner._critic.flat - 0.01)  # a target != critic
    batch = random_batch(rng, n_steps, obs_dim=16, state_dim=56, n_actions=6, terminated=terminated)
    want_critic, want_actor, critic_loss, actor_loss = autograd_gradients(learner, batch)
    stats = learner._compute_gradients(batch)
    assert stats["critic_loss"] == pytest.approx(critic_loss, rel=1e-5)
    assert stats["actor_loss"] == pytest.approx(actor_loss, rel=1e-4, abs=1e-7)
    for got, want in zip(learner._critic.grads, want_critic, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
    for got, want in zip(learner._actor.grads, want_actor, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize(
    "guided_config",
    [
        {"guided_imitation": 1.0},
        {"guided_advantage": "nonnegative"},
        {"guided_imitation": 0.3, "guided_advantage": "nonnegative"},
        {"guided_imitation": 1.0, "guided_imitation_until": "greedy"},
        {
            "guided_imitation": 1.0,
            "guided_imitation_of": "advice",
            "guided_advantage": "nonnegative",
        },
    ],
)
def test_guided_rows_gradients_equal_autograd_of_the_guided_loss(guided_config):
    cfg = ComaConfig(**guided_config)
    learner = ComaLearner(cfg, obs_dim=16, state_dim=56, n_actions=6, seed=3)
    rng = np.random.default_rng(11)
    for _ in range(3):
        learner.update(random_batch(rng, 8, obs_dim=16, state_dim=56, n_actions=6))
    batch = random_batch(rng, 9, obs_dim=16, state_dim=56, n_actions=6, terminated=True)
    batch.sources = rng.integers(0, 3, size=batch.actions.shape).astype(np.int8)
    batch.sources[0] = (1, 2)  # both sources present whatever the draw
    want_critic, want_actor, _, actor_loss = autograd_gradients(learner, batch)
    stats = learner._compute_gradients(batch)
    assert stats["actor_loss"] == pytest.approx(actor_loss, rel=1e-4, abs=1e-7)
    for got, want in zip(learner._critic.grads, want_critic, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
    for got, want in zip(learner._actor.grads, want_actor, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-7)
    # the same batch without sources is the original's loss, and the guided one differs from it
    plain = EpisodeBatch(**{**batch.__dict__, "sources": None})
    assert learner._compute_gradients(plain)["actor_loss"] != pytest.approx(actor_loss)


def test_guided_step_statistics_count_rows_and_signs_per_source():
    learner = ComaLearner(ComaConfig(), obs_dim=16, state_dim=56, n_actions=6, seed=4)
    rng = np.random.default_rng(2)
    batch = random_batch(rng, 7, obs_dim=16, state_dim=56, n_actions=6)
    batch.sources = np.zeros(batch.actions.shape, np.int8)
    batch.sources[[1, 4], 0] = 1  # two advised rows
    batch.sources[5, 1] = 2  # one reused row
    stats = learner._compute_gradients(batch)
    assert stats["src/rows/own"] == 11 and stats["src/rows/advice"] == 2
    assert stats["src/rows/reuse"] == 1
    means = source_means({k: v for k, v in stats.items() if k.startswith("src/")})
    assert set(means) == {"own", "advice", "reuse"}
    assert means["advice"]["share"] == pytest.approx(2 / 14)
    assert sum(m["grad_share"] for m in means.values()) == pytest.approx(1.0)
    for m in means.values():
        assert 0.0 <= m["negative"] <= 1.0 and 0.0 <= m["agree"] <= 1.0
        assert 0.0 < m["pi_taken"] <= 1.0
    # with the original loss a guided row's weight is its advantage
    assert means["advice"]["weight"] == pytest.approx(means["advice"]["advantage"])


def test_nonnegative_advantage_never_pushes_a_guided_action_down():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(6, 4)).astype(np.float32)
    avail = np.ones((6, 4), bool)
    actions = np.array([0, 1, 2, 3, 0, 1])
    q = rng.normal(size=(6, 4)).astype(np.float32)
    guided = np.array([True, True, True, False, False, False])
    _, d_logits, parts = coma_module.policy_gradient(
        logits, avail, actions, q, 0.1, guided, nonnegative=True
    )
    rows = np.arange(6)
    negative = parts["advantage"] < 0
    # a guided row with a negative advantage has weight 0 and no gradient at all
    for r in rows[guided & negative]:
        assert parts["weight"][r] == 0 and not d_logits[r].any()
    # gradient descent raises the logit of a guided action (d loss / d logit(u) <= 0)
    assert (d_logits[rows[guided], actions[guided]] <= 0).all()
    # the learner's own rows keep their signed advantage
    np.testing.assert_array_equal(parts["weight"][~guided], parts["advantage"][~guided])


def test_imitation_until_greedy_stops_where_the_network_already_agrees():
    rng = np.random.default_rng(1)
    logits = rng.normal(size=(8, 4)).astype(np.float32)
    avail = np.ones((8, 4), bool)
    avail[0, 2] = False
    greedy = np.where(avail, logits, -np.inf).argmax(axis=1)
    actions = greedy.copy()
    actions[[1, 3, 5]] = (greedy[[1, 3, 5]] + 1) % 4  # three rows where u is not greedy
    actions[0] = 3 if greedy[0] != 3 else 1
    q = rng.normal(size=(8, 4)).astype(np.float32)
    guided = np.ones(8, bool)
    _, _, always = coma_module.policy_gradient(
        logits, avail, actions, q, 0.1, guided, imitation=1.0
    )
    _, _, until = coma_module.policy_gradient(
        logits, avail, actions, q, 0.1, guided, imitation=1.0, imitate_until_greedy=True
    )
    np.testing.assert_allclose(always["weight"], always["advantage"] + 1.0, rtol=1e-6)
    not_greedy = actions != greedy
    np.testing.assert_allclose(until["weight"][not_greedy], until["advantage"][not_greedy] + 1.0)
    np.testing.assert_array_equal(until["weight"][~not_greedy], until["advantage"][~not_greedy])


def test_guided_fields_validate_and_leave_teacher_ids_alone():
    with pytest.raises(ConfigError, match="'guided_imitation' must be a float >= 0"):
        ComaConfig(guided_imitation=-1.0)
    with pytest.raises(ConfigError, match="'guided_advantage' must be one of"):
        ComaConfig(guided_advantage="clipped")
    with pytest.raises(ConfigError, match="'guided_imitation_of' must be one of"):
        ComaConfig(guided_imitation_of="reuse")
    with pytest.raises(ConfigError, match="'guided_imitation_until' must be one of"):
        ComaConfig(guided_imitation_until="never")
    doc = id_document({"coma": dataclasses.asdict(ComaConfig())})
    assert "guided_imitation" not in doc["coma"] and "guided_advantage" not in doc["coma"]
    doc = id_document({"coma": dataclasses.asdict(ComaConfig(guided_imitation=0.5))})
    assert doc["coma"]["guided_imitation"] == 0.5 and "guided_advantage" not in doc["coma"]


def test_recorder_keeps_sources_and_drops_them_when_all_own():
    learner = ComaLearner(ComaConfig(), obs_dim=16, state_dim=56, n_actions=6, seed=0)
    env = make("usar-4room-norubble")
    for sources, want in (((0, 0), None), ((1, 2), np.array([[1, 2]], np.int8))):
        rec = learner.online_recorder(15)
        obs, masks = env.reset_arrays(0)
        rec.start(obs, masks, env.state())
        obs, masks, reward, *_ = env.step_arrays(np.array([0, 0]))
        rec.step(np.array([0, 0]), reward, obs, masks, env.state(), sources=np.array(sources))
        batch, _ = rec.finish(terminated=False)
        if want is None:
            assert batch.sources is None
        else:
            np.testing.assert_array_equal(batch.sources, want)


def test_unavailable_executed_action_gives_finite_loss_and_no_gradient_from_its_step():
    learner = ComaLearner(ComaConfig(), obs_dim=16, state_dim=56, n_actions=6, seed=1)
    rng = np.random.default_rng(5)
    batch = random_batch(rng, 6, obs_dim=16, state_dim=56, n_actions=6)
    batch.masks[2, 0, batch.actions[2, 0]] = 0  # e.g. random advice executed an illegal action
    _, want_actor, _, original_actor_loss = autograd_gradients(learner, batch)
    assert original_actor_loss == float("inf")  # the original's loss; its gradient stays finite
    stats = learner.update(batch)
    assert all(np.isfinite(v) for v in stats.values())
    assert np.isfinite(learner._actor.flat).all()
    learner2 = ComaLearner(ComaConfig(), obs_dim=16, state_dim=56, n_actions=6, seed=1)
    learner2._compute_gradients(batch)
    for got, want in zip(learner2._actor.grads, want_actor, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-7)


def test_update_reuses_rollout_activations_only_when_they_match(monkeypatch):
    calls = []
    forward = coma_module.actor_forward
    monkeypatch.setattr(coma_module, "actor_forward", lambda *a: calls.append(1) or forward(*a))
    env = FakeEnv()
    a, b = fake_learner(seed=3), fake_learner(seed=3)
    batch, _ = run_episode(env, a, seed=11, rng=make_rng(0, "a"), explore=True)
    run_episode(env, b, seed=11, rng=make_rng(0, "a"), explore=True)
    b._trace = []  # force the recomputed forward pass
    a._compute_gradients(batch)
    assert calls == []  # the rollout's own activations were used
    b._compute_gradients(batch)
    assert calls == [1]
    np.testing.assert_allclose(a._actor.grad_flat, b._actor.grad_flat, rtol=1e-5, atol=1e-9)
    # an advising loop that rewrites the executed actions afterwards: the trace must not be used
    c = fake_learner(seed=3)
    run_episode(env, c, seed=11, rng=make_rng(0, "a"), explore=True)
    changed = EpisodeBatch(**{**batch.__dict__, "actions": batch.actions.copy()})
    old = changed.actions[0, 0]
    changed.actions[0, 0] = 2 if old != 2 else int(np.flatnonzero(batch.masks[0, 0])[0])
    c._compute_gradients(changed)
    assert calls == [1, 1]
    _, want_actor, _, _ = autograd_gradients(c, changed)
    for got, want in zip(c._actor.grads, want_actor, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-7)
    # a second update on the same batch (new weights, trace used up) recomputes the forward pass
    batch, _ = run_episode(env, a, seed=12, rng=make_rng(0, "a"), explore=True)
    a.update(batch)
    assert calls == [1, 1]
    a.update(batch)
    assert calls == [1, 1, 1]
    # weights loaded between the rollout and the update: the rollout's activations are stale
    batch, _ = run_episode(env, a, seed=13, rng=make_rng(0, "a"), explore=True)
    a.load_policy_state_dict(fake_learner(seed=8).policy_state_dict())
    a.update(batch)
    assert calls == [1, 1, 1, 1]


def test_rmsprop_and_clipping_match_torch():
    learner = fake_learner(seed=0)
    reference = fake_learner(seed=0)
    params = list(reference.actor.parameters())
    torch_opt = torch.optim.RMSprop(params, lr=1e-4, alpha=0.99, eps=1e-8)
    rng = np.random.default_rng(0)
    for _ in range(5):
        grads = [rng.normal(0, 3, p.shape).astype(np.float32) for p in params]
        for p, g in zip(params, grads, strict=True):
            p.grad = torch.from_numpy(g.copy())
        want_norm = torch.nn.utils.clip_grad_norm_(params, 10.0)
        torch_opt.step()
        for view, g in zip(learner._actor.grads, grads, strict=True):
            view[...] = g
        assert clip_grad_norm_(learner._actor.grad_flat, 10.0) == pytest.approx(
            float(want_norm), rel=1e-5
        )
        learner.actor_optimizer.step()
    for got, want in zip(learner.actor.parameters(), params, strict=True):
        np.testing.assert_allclose(got.numpy(), want.detach().numpy(), rtol=1e-5, atol=1e-7)


def test_rmsprop_flushes_denormal_square_averages():
    learner = fake_learner(seed=0)
    opt = learner.critic_optimizer
    opt._square_avg[:] = 1e-3
    opt._square_avg[:5] = 1e-39  # denormal in float32
    learner._critic.grad_flat[:] = 0.0
    before = learner._critic.flat.copy()
    for _ in range(opt.FLUSH_EVERY):
        opt.step()
    assert (opt._square_avg[:5] == 0).all()
    np.testing.assert_allclose(opt._square_avg[5:], 1e-3 * 0.99**opt.FLUSH_EVERY, rtol=1e-4)
    np.testing.assert_array_equal(learner._critic.flat, before)  # zero gradient, zero update


def test_target_critic_is_copied_every_200_updates():
    learner = fake_learner(seed=0)
    env, rng = FakeEnv(), make_rng(0, "act")
    flags = []
    for k in range(401):
        learner.begin_training_episode()
        batch, _ = run_episode(env, learner, seed=k, rng=rng, explore=True)
        flags.append(learner.update(batch)["target_updated"])
        if k == 199:
            assert not np.array_equal(learner._target.flat, learner._critic.flat)
    assert [k for k, f in enumerate(flags) if f] == [200, 400]  # train_step 200 and 400
    learner2 = fake_learner(seed=0)
    train_on = [run_episode(env, learner2, seed=0, rng=make_rng(1, "x"), explore=True)[0]]
    initial_target = learner2._target.flat.copy()
    learner2.update(train_on[0])
    np.testing.assert_array_equal(learner2._target.flat, initial_target)  # not at train_step 0


# --------------------------------------------------------------------------------------------------
# Rollout, determinism, resume
# --------------------------------------------------------------------------------------------------


def test_run_episode_batch_is_consistent_with_the_env():
    env = FakeEnv(episode_limit=4)
    learner = fake_learner(seed=0)
    for seed in range(20):
        batch, ret = run_episode(env, learner, seed=seed, rng=make_rng(seed, "a"), explore=True)
        obs0, masks0 = FakeEnv(4).reset_arrays(seed)
        np.testing.assert_array_equal(batch.obs[0], obs0)
        np.testing.assert_array_equal(batch.masks[0], masks0)
        n_steps = batch.n_steps
        assert batch.obs.shape == (n_steps + 1, 2, 4) and batch.states.shape == (n_steps + 1, 6)
        assert batch.masks.shape == (n_steps + 1, 2, 3) and batch.rewards.shape == (n_steps,)
        assert ret == batch.rewards.sum()
        assert batch.terminated == (ret == 10.0)
        assert batch.terminated or n_steps == 4
        assert (batch.masks[np.arange(n_steps)[:, None], [0, 1], batch.actions] == 1).all()
        assert batch.epsilon == learner.epsilon


def test_training_is_deterministic_per_seed():
    env = FakeEnv()
    states = []
    for seed in (0, 0, 1):
        learner = fake_learner(seed=seed)
        train(env, learner, 20, make_rng(seed, "act"))
        states.append(learner.state_dict())
    for key in ("actor", "critic", "target_critic"):
        for name, value in states[0][key].items():
            assert torch.equal(value, states[1][key][name]), (key, name)
    assert not torch.equal(states[0]["actor"]["fc1.weight"], states[2]["actor"]["fc1.weight"])


def test_resume_from_state_dict_is_bit_exact():
    env = FakeEnv()
    learner, rng = fake_learner(seed=5), make_rng(5, "act")
    train(env, learner, 20, rng)
    buffer = io.BytesIO()
    torch.save(learner.state_dict(), buffer)
    rng_state = rng.bit_generator.state
    train(env, learner, 10, rng, start=20)

    cfg = ComaConfig()
    buffer.seek(0)
    resumed, rng2 = fake_learner(seed=99), make_rng(0, "other")
    resumed.load_state_dict(torch.load(buffer, weights_only=True))
    rng2.bit_generator.state = rng_state
    train(env, resumed, 10, rng2, start=20)
    a, b = learner.state_dict(), resumed.state_dict()
    for key in ("actor", "critic", "target_critic"):
        for name, value in a[key].items():
            assert torch.equal(value, b[key][name]), (key, name)
    for key in ("actor_optimizer", "critic_optimizer"):
        assert torch.equal(a[key]["square_avg"], b[key]["square_avg"])
    counters = ("train_step", "n_train_episodes", "epsilon")
    assert [a[k] for k in counters] == [b[k] for k in counters] == [30, 30, epsilon_at(cfg, 30)]


def test_state_dict_is_a_copy_and_policy_state_dict_round_trips():
    learner = fake_learner(seed=0)
    saved = learner.state_dict()
    policy = learner.policy_state_dict()
    train(FakeEnv(), learner, 3, make_rng(0, "a"))
    assert not torch.equal(saved["actor"]["fc1.weight"], learner.actor.fc1.weight)
    other = fake_learner(seed=1)
    other.load_policy_state_dict(policy)
    assert torch.equal(other.actor.fc1.weight, saved["actor"]["fc1.weight"])
    assert torch.equal(other.target_critic.fc3.weight, saved["critic"]["fc3.weight"])


def test_load_state_dict_rejects_other_sizes_and_configs():
    state = fake_learner().state_dict()
    with pytest.raises(ConfigError, match="sizes"):
        ComaLearner(ComaConfig(), obs_dim=5, state_dim=6, n_actions=3, seed=0).load_state_dict(
            state
        )
    with pytest.raises(ConfigError, match="differs in lr_actor"):
        fake_learner(lr_actor=1e-3).load_state_dict(state)


def test_evaluate_is_greedy_clean_and_reproducible():
    env = FakeEnv()
    learner = fake_learner(seed=2)
    first = evaluate(env, learner, n_episodes=10, seed=3)
    assert (first == evaluate(env, learner, n_episodes=10, seed=3)).all()
    assert learner.train_step == 0 and learner.n_train_episodes == 0
    sampled = evaluate(env, learner, n_episodes=10, seed=3, greedy=False)
    assert sampled.shape == (10,) and set(np.unique(sampled)) <= {0.0, 10.0}
    with pytest.raises(ConfigError, match="'n_episodes' must be an int >= 1; got 0."):
        evaluate(env, learner, n_episodes=0, seed=0)


def test_config_validation_messages():
    with pytest.raises(ConfigError, match=r"^'rnn_hidden_dim' must be an int >= 1; got 0\.$"):
        ComaConfig(rnn_hidden_dim=0)
    with pytest.raises(ConfigError, match=r"^'gamma' must be a float in \[0, 1\]; got 1\.5\.$"):
        ComaConfig(gamma=1.5)
    with pytest.raises(ConfigError, match=r"^'lr_actor' must be a float > 0; got -1\.$"):
        ComaConfig(lr_actor=-1)
    with pytest.raises(ConfigError, match=r"^'n_actions' must be an int >= 1; got 0\.$"):
        ComaLearner(ComaConfig(), obs_dim=4, state_dim=6, n_actions=0, seed=0)


def test_registry_and_protocol():
    assert LEARNERS.get("coma") is ComaLearner
    assert isinstance(fake_learner(), Learner)
    with pytest.raises(UnknownNameError, match="Did you mean 'coma'"):
        LEARNERS.get("comma")


# --------------------------------------------------------------------------------------------------
# A short real training run
# --------------------------------------------------------------------------------------------------


def test_training_on_usar_4room_norubble_improves_greedy_return():
    from eaa_cli.envs import make

    torch.set_num_threads(1)
    env = make("usar-4room-norubble")
    learner = ComaLearner(
        ComaConfig(), obs_dim=env.obs_dim, state_dim=env.state_dim, n_actions=env.n_actions, seed=0
    )
    before = evaluate(env, learner, n_episodes=200, seed=123).mean()
    rng = make_rng(0, "act")
    for k in range(3000):
        learner.begin_training_episode()
        batch, _ = run_episode(env, learner, seed=child_seed(0, "env", k), rng=rng, explore=True)
        learner.update(batch)
    after = evaluate(env, learner, n_episodes=200, seed=123).mean()
    assert after >= before + 3.0, (before, after)
    assert after >= 5.5, after


def test_deepcopy_and_pickle_give_an_independent_learner_that_trains_identically():
    import copy
    import pickle

    env = FakeEnv()
    learner = fake_learner(seed=4)
    train(env, learner, 5, make_rng(0, "a"))
    for twin in (copy.deepcopy(learner), pickle.loads(pickle.dumps(learner))):
        assert twin.train_step == 5 and twin.epsilon == learner.epsilon
        original = learner.state_dict()
        train(env, twin, 3, make_rng(1, "b"), start=5)
        # the copy's torch modules and its numpy buffers move together; the original is untouched
        assert torch.equal(twin.actor.fc1.weight, torch.from_numpy(twin._actor.params[0]))
        assert torch.equal(learner.actor.fc1.weight, original["actor"]["fc1.weight"])
        reference = fake_learner(seed=0)
        reference.load_state_dict(original)
        train(env, reference, 3, make_rng(1, "b"), start=5)
        assert torch.equal(reference.actor.fc1.weight, twin.actor.fc1.weight)
        assert torch.equal(reference.target_critic.fc3.bias, twin.target_critic.fc3.bias)


def _usar_learner(seed: int) -> tuple[Any, ComaLearner]:
    """A ``usar-4room`` env and an untrained COMA team for it."""
    env = make("usar-4room")
    learner = ComaLearner(
        ComaConfig(),
        obs_dim=env.obs_dim,
        state_dim=env.state_dim,
        n_actions=env.n_actions,
        n_agents=2,
        seed=seed,
    )
    return env, learner


@pytest.mark.parametrize("n_games", [1, 3, 20, 41])
def test_games_stepped_together_have_the_logits_of_their_own_episodes_bit_for_bit(
    n_games: int,
) -> None:
    """The batched actor of the evaluation games computes each game as a call of its own would
    (one matrix of all rows would not: BLAS sums in another order for another row count)."""
    env, learner = _usar_learner(seed=3)
    rng = np.random.default_rng(n_games)
    obs = rng.random((6, n_games, 2, env.obs_dim)).astype(np.float32)
    actions = rng.integers(0, env.n_actions, (6, n_games, 2))
    games = learner.start_games(n_games)
    together = []
    for t in range(6):
        together.append(games.step_logits(obs[t]).copy())
        games.record_actions(actions[t])
    for g in range(n_games):
        learner.start_episode()
        for t in range(6):
            alone = learner.step_logits(obs[t, g])
            assert alone.tobytes() == together[t][g].tobytes(), (g, t)
            learner.record_actions(actions[t, g])


def test_games_can_step_a_subset_and_a_follower_takes_its_leaders_state() -> None:
    env, learner = _usar_learner(seed=4)
    rng = np.random.default_rng(0)
    obs = rng.random((5, 4, 2, env.obs_dim)).astype(np.float32)
    obs[:, 3] = obs[:, 1]  # game 3 sees what game 1 sees
    actions = rng.integers(0, env.n_actions, (5, 4, 2))
    actions[:, 3] = actions[:, 1]
    full, part = learner.start_games(4), learner.start_games(4)
    for t in range(5):
        every = full.step_logits(obs[t])
        if t < 3:  # game 3 follows game 1: only games 0-2 step
            some = part.step_logits(obs[t], np.array([0, 1, 2]))
            assert some.tobytes() == every[:3].tobytes()
        else:
            if t == 3:
                part.share_state(np.array([3]), np.array([1]))
            assert part.step_logits(obs[t]).tobytes() == every.tobytes()
        full.record_actions(actions[t])
        part.record_actions(actions[t])


# --------------------------------------------------------------------------------------------------
# Advice replay (ComaConfig.advice_replay)
# --------------------------------------------------------------------------------------------------


def advised_batch(rng, n_steps, advised_rows, **kw):
    batch = random_batch(rng, n_steps, obs_dim=16, state_dim=56, n_actions=6, **kw)
    batch.sources = np.zeros(batch.actions.shape, np.int8)
    for t, i in advised_rows:
        batch.sources[t, i] = 1
    return batch


def replay_learner(capacity, seed=3, **config):
    cfg = ComaConfig(advice_replay=capacity, **config)
    return ComaLearner(cfg, obs_dim=16, state_dim=56, n_actions=6, seed=seed)


def test_advice_replay_adds_the_autograd_imitation_gradient_of_the_stored_advised_steps():
    rng = np.random.default_rng(4)
    demo = advised_batch(rng, 6, [(0, 0), (2, 1), (3, 0), (5, 1)])
    demo.sources[4, 0] = 2  # a reused step is not advice: not imitated by the replay
    own = advised_batch(rng, 5, [])
    learner = replay_learner(4, advice_replay_weight=0.7)
    learner.update(demo)  # stored, nothing to replay yet
    assert len(learner._replay) == 1 and learner._replay.episodes[0].advised.sum() == 4
    plain = learner._compute_gradients(own)  # the episode's own gradient alone
    own_grads = learner._actor.grad_flat.copy()
    assert plain["actor_loss"] == pytest.approx(learner._compute_gradients(own)["actor_loss"])
    stats = learner._replay_advice(own)
    replay_grad = learner._actor.grad_flat - own_grads
    # autograd of -0.7 * mean over the demo's rows of [advised] * log softmax(logits)[u]
    learner.actor.requires_grad_(True)
    learner.actor.zero_grad()
    try:
        inputs = torch.from_numpy(coma_module.actor_inputs(demo.obs, demo.actions, 6))
        h = torch.zeros(2, 64)
        loss = torch.zeros(())
        avail = torch.from_numpy(demo.masks[:6] > 0)
        advised = torch.from_numpy(demo.sources == 1)
        for t in range(6):
            x = torch.relu(learner.actor.fc1(inputs[t]))
            h = learner.actor.rnn(x, h)
            z = learner.actor.fc2(h)
            soft = torch.softmax(z, dim=1) * avail[t]
            pi = soft / soft.sum(dim=1, keepdim=True)
            taken = pi[torch.arange(2), torch.from_numpy(demo.actions[t])]
            loss = loss - (0.7 * advised[t] * torch.log(taken)).sum()
        (loss / 12).backward()
        want = np.concatenate([p.grad.numpy().ravel() for p in learner.actor.parameters()])
    finally:
        learner.actor.requires_grad_(False)
    np.testing.assert_allclose(replay_grad, want, rtol=1e-4, atol=1e-7)
    assert stats["replay/rows"] == 4 and 0 <= stats["replay/agree"] <= 4
    assert len(learner._replay) == 1  # an episode without advice is not stored


def test_advice_replay_is_round_robin_over_a_fifo_of_its_capacity():
    rng = np.random.default_rng(5)
    learner = replay_learner(2)
    rows = []
    for k in range(4):  # episodes with 1, 2, 3 and 4 advised rows
        stats = learner.update(advised_batch(rng, 5, [(t, 0) for t in range(k + 1)]))
        rows.append(stats["replay/rows"])
    # each update replays before it stores: nothing, then the 1-row episode twice (the buffer is
    # [1] then [1, 2]), then the 2-row one; storing the 3- and 4-row episodes dropped the oldest
    assert rows == [0, 1, 1, 2]
    assert len(learner._replay) == 2
    assert sorted(int(d.advised.sum()) for d in learner._replay.episodes) == [3, 4]
    seen = [learner.update(advised_batch(rng, 5, []))["replay/rows"] for _ in range(4)]
    assert sorted(seen) == [3, 3, 4, 4] and seen[0] != seen[1]


def test_advice_replay_raises_the_advised_actions_after_the_advice_stops():
    rng = np.random.default_rng(6)
    demo = advised_batch(rng, 8, [(t, i) for t in range(8) for i in range(2)])
    probs = {}
    for capacity in (0, 8):
        learner = replay_learner(capacity, seed=1, lr_actor=1e-3)
        learner.update(demo)
        for _ in range(60):  # own episodes only, with no reward
            own = advised_batch(rng, 5, [])
            own.rewards[:] = 0.0
            learner.update(own)
        logits, _ = coma_module.actor_forward(
            learner._actor.params, coma_module.actor_inputs(demo.obs, demo.actions, 6)
        )
        p = coma_module.policy_probs(logits, demo.masks[:8], 0.0)
        probs[capacity] = float(np.take_along_axis(p, demo.actions[..., None], -1).mean())
    assert probs[8] > probs[0] + 0.2


def test_advice_replay_resumes_bit_exactly_and_validates():
    rng = np.random.default_rng(7)
    batches = [advised_batch(rng, 4, [(0, 0), (1, 1)]) for _ in range(6)]
    learner = replay_learner(3)
    for b in batches[:3]:
        learner.update(b)
    buffer = io.BytesIO()
    torch.save(learner.state_dict(), buffer)
    buffer.seek(0)
    resumed = replay_learner(3, seed=9)
    resumed.load_state_dict(torch.load(buffer, weights_only=True))
    for b in batches[3:]:
        learner.update(b)
        resumed.update(b)
    assert np.array_equal(learner._actor.flat, resumed._actor.flat)
    assert "advice_replay" not in fake_learner().state_dict()  # the teachers' state is unchanged
    with pytest.raises(ConfigError, match="'advice_replay' must be an int >= 0"):
        ComaConfig(advice_replay=-1)
    with pytest.raises(ConfigError, match="'advice_replay_weight' must be a float >= 0"):
        ComaConfig(advice_replay_weight=-0.5)
    doc = id_document({"coma": dataclasses.asdict(ComaConfig())})
    assert "advice_replay" not in doc["coma"] and "advice_replay_weight" not in doc["coma"]
