"""COMA's networks: their inputs, the torch modules, and the numpy passes the update runs.

The actor and critic of ``spec/usar_original.md`` §2 as torch modules whose names equal the
original's (so the authors' state dicts load), the builders of their inputs, and the update's math
in numpy: forward passes with hand-derived backward passes over one flat parameter buffer, the
actor loss's gradient on the logits, torch's gradient clipping and RMSprop step. The algorithm
that uses them is :mod:`eaa_cli.learners.coma`, which re-exports the public names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import NDArray
from scipy.special import expit
from torch import nn

__all__ = [
    "actor_inputs",
    "critic_inputs",
    "ComaActor",
    "ComaCritic",
    "Params",
    "Activations",
    "FlatParams",
    "critic_forward",
    "critic_backward",
    "actor_forward",
    "actor_backward",
    "GradientRows",
    "policy_gradient",
    "RolloutWeights",
    "rollout_weights",
    "gru_step",
    "ActorGames",
    "clip_grad_norm_",
    "RMSprop",
]


def actor_inputs(
    obs: NDArray[np.number[Any]], actions: NDArray[np.integer[Any]], n_actions: int
) -> NDArray[np.float32]:
    """Actor inputs of an episode: ``obs_t^i ++ onehot(u_{t−1}^i) (0 at t = 0) ++ onehot(i)``.

    Parameters
    ----------
    obs : (T or T+1, n_agents, obs_dim); the first T rows are used
    actions : (T, n_agents) executed actions

    Returns
    -------
    (T, n_agents, obs_dim + n_actions + n_agents) float32.
    """
    n_steps, n_agents = actions.shape
    obs_dim = obs.shape[-1]
    x = np.zeros((n_steps, n_agents, obs_dim + n_actions + n_agents), dtype=np.float32)
    x[:, :, :obs_dim] = obs[:n_steps]
    agents = np.arange(n_agents)
    x[np.arange(1, n_steps)[:, None], agents, obs_dim + actions[:-1]] = 1.0
    x[:, agents, obs_dim + n_actions + agents] = 1.0
    return x


def critic_inputs(
    states: NDArray[np.number[Any]],
    obs: NDArray[np.number[Any]],
    actions: NDArray[np.integer[Any]],
    n_actions: int,
) -> NDArray[np.float32]:
    """Critic inputs of every step and agent, in the order of ``coma.py:_get_critic_inputs``.

    Row t (0 ≤ t ≤ T), agent i: ``s_t ++ o_t^i ++ joint onehot u_{t−1} (zeros at t = 0) ++ joint
    onehot u_t with agent i's block zeroed (zeros at t = T) ++ onehot(i)``. Rows ``[:T]`` are the
    critic's inputs; rows ``[1:]`` are exactly the original's "next" inputs (``s_{t+1}, o_{t+1},
    u_t, u_{t+1}`` with a zero joint action after the last step).

    Parameters
    ----------
    states : (T+1, state_dim)
    obs : (T+1, n_agents, obs_dim)
    actions : (T, n_agents) executed actions

    Returns
    -------
    (T+1, n_agents, state_dim + obs_dim + 2·n_agents·n_actions + n_agents) float32.
    """
    n_steps, n_agents = actions.shape
    state_dim, obs_dim = states.shape[-1], obs.shape[-1]
    joint = n_agents * n_actions
    off_last = state_dim + obs_dim
    off_now = off_last + joint
    off_id = off_now + joint
    x = np.zeros((n_steps + 1, n_agents, off_id + n_agents), dtype=np.float32)
    x[:, :, :state_dim] = states[:, None, :]
    x[:, :, state_dim:off_last] = obs
    cols = np.arange(n_agents) * n_actions + actions  # (T, n): column of u_t^i in a joint one-hot
    steps = np.arange(n_steps)[:, None]
    x[steps + 1, :, off_last + cols] = 1.0  # u_{t-1} as seen at t, for every receiving agent
    # u_t with the receiving agent's own block zeroed: agent j sees every other agent i's action
    recv, other = (a.ravel() for a in np.nonzero(~np.eye(n_agents, dtype=bool)))
    x[steps, recv[None, :], off_now + cols[:, other]] = 1.0
    agents = np.arange(n_agents)
    x[:, agents, off_id + agents] = 1.0
    return x


# --------------------------------------------------------------------------------------------------
# Networks (module names as in the original's ``network/base_net.py``, ``network/coma_critic.py``)
# --------------------------------------------------------------------------------------------------


class ComaActor(nn.Module):
    """Recurrent actor shared by the agents: fc1 → ReLU → GRUCell → fc2 (logits)."""

    def __init__(self, input_dim: int, n_actions: int, hidden_dim: int = 64) -> None:
        super().__init__()
        self.hidden_dim = hidden_dim
        self.fc1 = nn.Linear(input_dim, hidden_dim)
        self.rnn = nn.GRUCell(hidden_dim, hidden_dim)
        self.fc2 = nn.Linear(hidden_dim, n_actions)

    def forward(
        self, inputs: torch.Tensor, hidden: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step: ``(B, in), (B, H) -> (logits (B, n_actions), new hidden (B, H))``."""
        x = F.relu(self.fc1(inputs))
        h = self.rnn(x, hidden.reshape(-1, self.hidden_dim))
        return self.fc2(h), h

    def unroll(self, inputs: torch.Tensor) -> torch.Tensor:
        """A whole episode from a zero hidden state: ``(T, B, in) -> logits (T, B, n_actions)``.

        Same math as T calls of :meth:`forward`, with the GRU recurrence in one fused ``torch.gru``
        call on the GRUCell's parameters (the gate layout of ``nn.GRU`` and ``nn.GRUCell`` is the
        same).
        """
        x = F.relu(self.fc1(inputs))
        h0 = x.new_zeros(1, x.shape[1], self.hidden_dim)
        params = (self.rnn.weight_ih, self.rnn.weight_hh, self.rnn.bias_ih, self.rnn.bias_hh)
        hs, _ = torch.gru(x, h0, params, True, 1, 0.0, self.training, False, False)
        q: torch.Tensor = self.fc2(hs)
        return q


class ComaCritic(nn.Module):
    """Centralised critic: fc1 → ReLU → fc2 → ReLU → fc3, Q over the receiving agent's actions."""

    def __init__(self, input_dim: int, n_actions: int, hidden_dim: int = 128) -> None:
        super().__init__()
        self.fc1 = nn.Linear(input_dim, hidden_dim)
        self.fc2 = nn.Linear(hidden_dim, hidden_dim)
        self.fc3 = nn.Linear(hidden_dim, n_actions)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """``(..., input_dim) -> Q (..., n_actions)``."""
        q: torch.Tensor = self.fc3(F.relu(self.fc2(F.relu(self.fc1(inputs)))))
        return q


# --------------------------------------------------------------------------------------------------
# The update's math in numpy: forward passes with their hand-written backward passes
# --------------------------------------------------------------------------------------------------
# The networks are tiny (batches of 2·T ≤ 100 rows), so torch's per-op and autograd overhead (~1,500
# ops per update, ~7 ms) would dominate. These functions compute the same losses and gradients on
# numpy views of the torch parameters (tests check them against torch autograd), and the optimiser
# updates the parameters in place, so the torch modules always hold the current weights.

Params = list[NDArray[np.float32]]
Activations = tuple[NDArray[np.float32], ...]
"""What a forward pass keeps for its backward pass (float32 arrays, in a fixed order)."""
"""numpy arrays in ``module.parameters()`` order (views of a module's parameters or gradients)"""


class FlatParams:
    """A module's parameters moved into one contiguous float32 buffer, plus a gradient buffer.

    The torch parameters become views of ``flat``: ``module.load_state_dict`` and the optimiser both
    write in place, so ``params`` (numpy views) always see the current weights, and the optimiser
    and the gradient clipping each run as a handful of numpy calls on one array.
    """

    def __init__(self, module: nn.Module) -> None:
        tensors = list(module.parameters())
        buffer = torch.cat([p.detach().reshape(-1) for p in tensors])
        offset = 0
        for p in tensors:
            p.data = buffer[offset : offset + p.numel()].view_as(p)
            offset += p.numel()
        self.flat = buffer.numpy()
        self.params: Params = [p.detach().numpy() for p in tensors]
        self.grad_flat = np.zeros_like(self.flat)
        self.grads: Params = self.views(self.grad_flat)

    def views(self, flat: NDArray[np.float32]) -> Params:
        """Views of a buffer laid out as ``flat``, one per parameter and shaped like it (e.g. a
        second gradient buffer)."""
        out: Params = []
        offset = 0
        for a in self.params:
            out.append(flat[offset : offset + a.size].reshape(a.shape))
            offset += a.size
        return out


def critic_forward(p: Params, x: NDArray[np.float32]) -> tuple[NDArray[np.float32], Activations]:
    """Critic ``(B, D) -> Q (B, A)`` and the activations its backward pass needs."""
    w1, b1, w2, b2, w3, b3 = p
    h1 = np.maximum(x @ w1.T + b1, 0.0)
    h2 = np.maximum(h1 @ w2.T + b2, 0.0)
    return h2 @ w3.T + b3, (x, h1, h2)


def critic_backward(p: Params, cache: Activations, d_q: NDArray[np.float32], out: Params) -> None:
    """Write the critic's parameter gradients for dLoss/dQ ``d_q`` into ``out``."""
    x, h1, h2 = cache
    g_w1, g_b1, g_w2, g_b2, g_w3, g_b3 = out
    np.matmul(d_q.T, h2, out=g_w3)
    np.sum(d_q, axis=0, out=g_b3)
    d_h2 = d_q @ p[4]
    d_h2 *= h2 > 0
    np.matmul(d_h2.T, h1, out=g_w2)
    np.sum(d_h2, axis=0, out=g_b2)
    d_h1 = d_h2 @ p[2]
    d_h1 *= h1 > 0
    np.matmul(d_h1.T, x, out=g_w1)
    np.sum(d_h1, axis=0, out=g_b1)


def actor_forward(
    p: Params, inputs: NDArray[np.float32]
) -> tuple[NDArray[np.float32], Activations]:
    """Actor over a whole episode from a zero hidden state: ``(T, n, in) -> logits (T, n, A)``.

    GRUCell math (gates r, z, n): ``r, z = σ(W_i x + b_i + W_h h + b_h)``,
    ``n = tanh(W_in x + b_in + r·(W_hn h + b_hn))``, ``h' = (1 − z)·n + z·h``.
    """
    w1, b1, w_ih, w_hh, b_ih, b_hh, w2, b2 = p
    n_steps, n_agents, _ = inputs.shape
    h_dim = w_hh.shape[1]
    h2 = 2 * h_dim
    flat = n_steps * n_agents  # matmuls on 2-D arrays: numpy loops over stacked 3-D ones
    x = np.maximum(inputs.reshape(flat, -1) @ w1.T + b1, 0.0)
    gi = (x @ w_ih.T + b_ih).reshape(n_steps, n_agents, 3 * h_dim)  # all steps at once
    gi[:, :, :h2] += b_hh[:h2]  # r and z add both biases; b_hn sits inside r·(W_hn h + b_hn)
    b_hn = b_hh[h2:]
    hs = np.zeros((n_steps + 1, n_agents, h_dim), dtype=np.float32)  # hs[t + 1] = h_t
    rz = np.empty((n_steps, n_agents, h2), dtype=np.float32)
    new = np.empty((n_steps, n_agents, h_dim), dtype=np.float32)
    gh_new = np.empty((n_steps, n_agents, h_dim), dtype=np.float32)  # W_hn h + b_hn
    w_hh_t = w_hh.T
    per_step = zip(  # views of step t of each array
        gi[:, :, :h2], gi[:, :, h2:], rz, rz[:, :, :h_dim], rz[:, :, h_dim:], new, gh_new,
        hs[:-1], hs[1:], strict=True,
    )  # fmt: skip
    for gi_rz, gi_n, rz_t, r_t, z_t, new_t, gh_new_t, h_prev, h_next in per_step:
        gh = h_prev @ w_hh_t
        expit(gi_rz + gh[:, :h2], out=rz_t)
        np.add(gh[:, h2:], b_hn, out=gh_new_t)
        np.tanh(gi_n + r_t * gh_new_t, out=new_t)
        np.subtract(h_prev, new_t, out=h_next)
        h_next *= z_t
        h_next += new_t
    logits = hs[1:].reshape(flat, -1) @ w2.T + b2
    return logits.reshape(n_steps, n_agents, -1), (inputs, x, hs, rz, new, gh_new)


def actor_backward(
    p: Params, cache: Activations, d_logits: NDArray[np.float32], out: Params
) -> None:
    """Write the actor's parameter gradients for dLoss/dlogits into ``out`` (BPTT)."""
    w1, b1, w_ih, w_hh, b_ih, b_hh, w2, b2 = p
    g_w1, g_b1, g_w_ih, g_w_hh, g_b_ih, g_b_hh, g_w2, g_b2 = out
    inputs, x, hs, rz, new, gh_new = cache
    n_steps, n_agents, h_dim = new.shape
    flat = n_steps * n_agents
    r, z = rz[:, :, :h_dim], rz[:, :, h_dim:]
    # Local derivatives of every step, vectorised; the loop only carries dLoss/dh back in time.
    d_new_pre = (1.0 - z) * (1.0 - new * new)  # d(pre-tanh of n)/dh_t
    local = np.empty((n_steps, n_agents, 3, h_dim), dtype=np.float32)  # d(r, z, W_hn h)/dh_t
    local[:, :, 0] = d_new_pre * gh_new * r * (1.0 - r)
    local[:, :, 1] = (hs[:-1] - new) * z * (1.0 - z)
    local[:, :, 2] = d_new_pre * r
    d_logits2 = d_logits.reshape(flat, -1)
    d_hs = (d_logits2 @ w2).reshape(n_steps, n_agents, h_dim)  # dLoss/dh_t through the logits
    d_h_all = np.empty_like(d_hs)
    d_gh = np.empty((n_steps, n_agents, 3, h_dim), dtype=np.float32)  # dLoss/d(W_h h + b_h)
    d_h = np.zeros((n_agents, h_dim), dtype=np.float32)
    for t in range(n_steps - 1, -1, -1):
        d_h = np.add(d_h, d_hs[t], out=d_h_all[t])
        np.multiply(local[t], d_h[:, None, :], out=d_gh[t])
        d_h = d_h * z[t] + d_gh[t].reshape(n_agents, 3 * h_dim) @ w_hh
    d_gi = d_gh.copy()
    d_gi[:, :, 2] = d_h_all * d_new_pre  # the n gate's input part is not multiplied by r
    d_gi2, d_gh2 = d_gi.reshape(flat, -1), d_gh.reshape(flat, -1)
    d_x = d_gi2 @ w_ih
    d_x *= x > 0
    np.matmul(d_x.T, inputs.reshape(flat, -1), out=g_w1)
    np.sum(d_x, axis=0, out=g_b1)
    np.matmul(d_gi2.T, x, out=g_w_ih)
    np.matmul(d_gh2.T, hs[:-1].reshape(flat, -1), out=g_w_hh)
    np.sum(d_gi2, axis=0, out=g_b_ih)
    np.sum(d_gh2, axis=0, out=g_b_hh)
    np.matmul(d_logits2.T, hs[1:].reshape(flat, -1), out=g_w2)
    np.sum(d_logits2, axis=0, out=g_b2)


# --- the actor's loss on the logits


class GradientRows(TypedDict):
    """Per-row statistics of :func:`policy_gradient` (rows = agent-steps)."""

    advantage: NDArray[np.floating[Any]]
    weight: NDArray[np.floating[Any]]
    pi_taken: NDArray[np.floating[Any]]
    agree: NDArray[np.bool_]


def policy_gradient(
    logits: NDArray[np.float32],
    avail: NDArray[np.bool_],
    actions: NDArray[np.int64],
    q: NDArray[np.float32],
    epsilon: float,
    guided: NDArray[np.bool_] | None = None,
    *,
    imitation: float = 0.0,
    imitate: NDArray[np.bool_] | None = None,
    imitate_until_greedy: bool = False,
    nonnegative: bool = False,
) -> tuple[float, NDArray[np.float32], GradientRows]:
    """COMA actor loss ``−mean w·log π(u)`` and its gradient w.r.t. the logits (rows = agent-steps).

    π is :func:`policy_probs`; ``A = Q(u) − Σ_a π(a)·Q(a)`` is a constant. The weight ``w`` is
    ``A`` on the learner's own rows; on ``guided`` rows (advised or reused actions) it is ``A``
    (or ``max(A, 0)`` with ``nonnegative``) plus ``imitation``, so the loss gains the imitation
    term ``−imitation·mean_rows guided·log π(u)``. The imitation applies to the ``imitate`` rows
    (default: all guided rows) and, with ``imitate_until_greedy``, only to those whose action is
    not the greedy one of ``logits`` (over the available actions). Rows whose executed action is
    unavailable contribute 0 to the loss and to the gradient. Also returns the rows' ``advantage``,
    ``weight``, ``pi_taken`` and ``agree`` (the executed action is the greedy one), for the
    learner's statistics.
    """
    n_rows = logits.shape[0]
    rows = np.arange(n_rows)
    e = np.exp(logits - logits.max(axis=1, keepdims=True))
    soft = e / e.sum(axis=1, keepdims=True)
    n_avail = np.maximum(avail.sum(axis=1, keepdims=True), 1).astype(np.float32)
    masked = ((1.0 - epsilon) * soft + epsilon / n_avail) * avail
    total = np.maximum(masked.sum(axis=1, keepdims=True), np.finfo(np.float32).tiny)
    pi = masked / total
    valid = avail[rows, actions]
    pi_taken = np.where(valid, pi[rows, actions], 1.0)
    advantage = q[rows, actions] - (q * pi).sum(axis=1)
    agree = np.where(avail, logits, -np.inf).argmax(axis=1) == actions
    weight = advantage
    if guided is not None and (imitation or nonnegative):
        guided_weight = np.maximum(advantage, 0.0) if nonnegative else advantage
        imitate = guided if imitate is None else imitate
        if imitate_until_greedy:
            imitate = imitate & ~agree
        weight = np.where(guided, guided_weight, advantage) + np.where(
            imitate, np.float32(imitation), np.float32(0.0)
        )
    loss = float(-(weight * np.log(pi_taken)).mean())
    # dLoss/dlog π(u), then back through π = masked / Σ masked, the ε-mix and the softmax
    c = np.where(valid, -weight / n_rows, 0.0).astype(np.float32)
    d_masked = -(c[:, None] / total) * avail
    masked_taken = np.where(valid, masked[rows, actions], 1.0)
    d_masked[rows, actions] += c / masked_taken
    d_soft = (1.0 - epsilon) * d_masked
    d_logits = soft * (d_soft - (d_soft * soft).sum(axis=1, keepdims=True))
    parts: GradientRows = {
        "advantage": advantage,
        "weight": weight,
        "pi_taken": np.where(valid, pi_taken, 0.0),
        "agree": agree,
    }
    return loss, d_logits.astype(np.float32, copy=False), parts


# --- the rollout's forward pass: one step of the actor, numpy -----------------------------------


@dataclass
class RolloutWeights:
    """Actor weights laid out for the per-step forward pass (a snapshot; see
    :func:`rollout_weights`)."""

    w1_obs: NDArray[np.float32]  # (obs_dim, H)
    b1: NDArray[np.float32]  # (n_agents, n_actions + 1, H): fc1 bias + onehot(i) + onehot(u_{t-1})
    w_gates: NDArray[np.float32]  # (2H, 4H): [x, h] -> [r, z pre-activations | W_in x | W_hn h]
    b_gates: NDArray[np.float32]  # (4H,)
    w2: NDArray[np.float32]  # (H, n_actions)
    b2: NDArray[np.float32]


def rollout_weights(p: Params, *, obs_dim: int, n_actions: int, hidden: int) -> RolloutWeights:
    """Copy the actor's parameters ``p`` (``FlatParams.params`` order) into the step layout.

    fc1 of the one-hot inputs becomes a lookup: ``b1[i, u] = b1 + W[:, id i] + W[:, act u]``
    (``u = n_actions`` stands for "no last action", at t = 0); the GRU's two matrices become one
    ``[x, h] @ w_gates``.
    """
    w1, b1, w_ih, w_hh, b_ih, b_hh, w2, b2 = p
    o, a, h = obs_dim, n_actions, hidden
    w1_act = np.concatenate([w1[:, o : o + a].T, np.zeros((1, h), np.float32)])
    bias = b1 + w1[:, o + a :].T[:, None, :] + w1_act[None, :, :]
    w_gates = np.zeros((2 * h, 4 * h), dtype=np.float32)
    w_gates[:h, : 3 * h] = w_ih.T
    w_gates[h:, : 2 * h] = w_hh[: 2 * h].T
    w_gates[h:, 3 * h :] = w_hh[2 * h :].T
    b_gates = np.concatenate([b_ih[: 2 * h] + b_hh[: 2 * h], b_ih[2 * h :], b_hh[2 * h :]])
    return RolloutWeights(
        w1_obs=np.ascontiguousarray(w1[:, :o].T),
        b1=np.ascontiguousarray(bias, dtype=np.float32),
        w_gates=w_gates,
        b_gates=b_gates,
        w2=np.ascontiguousarray(w2.T),
        b2=b2.copy(),
    )


def gru_step(
    w: RolloutWeights,
    xh: NDArray[np.float32],
    agent_idx: NDArray[np.int64],
    last_idx: NDArray[np.int64],
    obs: NDArray[np.float32],
) -> tuple[NDArray[np.float32], ...]:
    """One actor step of one episode ``obs`` ``(n_agents, obs_dim)``, or of a stack of episodes
    ``(n_games, n_agents, obs_dim)``; advances ``xh`` in place.

    ``xh`` ``(..., n_agents, 2H)`` holds ``[relu(fc1 input) | hidden state]`` per agent,
    ``agent_idx`` ``(n_agents,)`` the agents' indices and ``last_idx`` ``(..., n_agents)`` their
    last executed actions (``n_actions`` = none). Returns ``(x, g, rz, n, h_new, logits)``: the
    activations an update reuses, and the logits ``(..., n_agents, n_actions)``. A stack is
    multiplied episode by episode (numpy's stacked matmul: one BLAS call per episode, of the
    shape a single episode makes), so each episode's numbers are bit for bit those of its own
    call; one matrix of all the rows would not be (BLAS sums differently for other row counts).
    """
    h = xh.shape[-1] // 2
    x = obs @ w.w1_obs
    x += w.b1[agent_idx, last_idx]
    np.maximum(x, 0.0, out=x)
    xh[..., :h] = x
    g = xh @ w.w_gates
    g += w.b_gates
    rz = expit(g[..., : 2 * h])
    n = np.tanh(g[..., 2 * h : 3 * h] + rz[..., :h] * g[..., 3 * h :])
    h_new = n + rz[..., h:] * (xh[..., h:] - n)  # = (1 - z)·n + z·h
    xh[..., h:] = h_new
    logits: NDArray[np.float32] = h_new @ w.w2 + w.b2
    return x, g, rz, n, h_new, logits


class ActorGames:
    """The actor stepped over ``n_games`` episodes at once (greedy evaluation): each step takes
    every game's observations ``(n_games, n_agents, obs_dim)`` in one call. Game k's logits are,
    bit for bit, those of :meth:`ComaLearner.step_logits` in an episode of its own."""

    def __init__(self, weights: RolloutWeights, *, n_games: int, n_agents: int, n_actions: int):
        h = weights.w2.shape[0]
        self.weights = weights
        self.n_games, self.n_agents, self.n_actions = n_games, n_agents, n_actions
        self._xh = np.zeros((n_games, n_agents, 2 * h), dtype=np.float32)
        self._agent_idx = np.arange(n_agents)
        self._last_idx = np.full((n_games, n_agents), n_actions, dtype=np.int64)

    def step_logits(
        self, obs: NDArray[np.float32], games: NDArray[np.int64] | None = None
    ) -> NDArray[np.float32]:
        """Logits ``(n_games, n_agents, n_actions)``; advances every game's hidden state.

        With ``games`` (indices), only those games step: ``obs`` is still every game's, the
        result is ``(len(games), n_agents, n_actions)`` and the other games' states stay put.
        """
        stack = np.ascontiguousarray(obs, dtype=np.float32)
        if games is None:
            logits: NDArray[np.float32] = gru_step(
                self.weights, self._xh, self._agent_idx, self._last_idx, stack
            )[-1]
            return logits
        xh = self._xh[games]
        logits = gru_step(self.weights, xh, self._agent_idx, self._last_idx[games], stack[games])[
            -1
        ]
        self._xh[games] = xh
        return logits

    def share_state(self, dst: NDArray[np.int64], src: NDArray[np.int64]) -> None:
        """Games ``dst`` take the recurrent state of games ``src`` (which had the same history)."""
        self._xh[dst] = self._xh[src]

    def record_actions(self, actions: NDArray[np.int64]) -> None:
        """Record the executed actions ``(n_games, n_agents)``, the next step's last actions."""
        self._last_idx = np.array(actions, dtype=np.int64).reshape(self.n_games, self.n_agents)


def clip_grad_norm_(grads: NDArray[np.float32], max_norm: float) -> float:
    """Scale a flat gradient in place to 2-norm ≤ ``max_norm`` as torch's ``clip_grad_norm_``.

    Returns the norm before clipping.
    """
    total = float(np.sqrt(np.dot(grads, grads)))
    coef = max_norm / (total + 1e-6)
    if coef < 1.0:
        grads *= np.float32(coef)
    return total


class RMSprop:
    """torch's RMSprop step (no momentum, not centred, no weight decay) on a :class:`FlatParams`.

    ``square_avg ← α·square_avg + (1 − α)·g²``; ``p ← p − lr·g / (√square_avg + eps)``. The state is
    a torch tensor so that it round-trips through ``torch.save``/``torch.load(weights_only=True)``.

    Notes
    -----
    Every 64 steps, square averages below float32's smallest normal number (1.2e-38) are set to 0.
    They belong to parameters whose gradient has been 0 for thousands of steps (a factor 0.99 per
    step), their updates are 0 either way, and denormal arithmetic is ~5x slower on x86: after
    ~10,000 updates a third of the critic's entries were denormal and its step took 5x longer.
    """

    FLUSH_EVERY = 64

    def __init__(self, params: FlatParams, *, lr: float, alpha: float, eps: float) -> None:
        self.target, self.lr, self.alpha, self.eps = params, lr, alpha, eps
        self.square_avg = torch.zeros(params.flat.shape, dtype=torch.float32)
        self._square_avg = self.square_avg.numpy()
        self._scratch = np.empty_like(params.flat)
        self.n_steps = 0

    def step(self) -> None:
        """One step with the gradient currently in ``target.grad_flat``."""
        g, sq, tmp = self.target.grad_flat, self._square_avg, self._scratch
        sq *= self.alpha
        np.multiply(g, g, out=tmp)
        tmp *= 1.0 - self.alpha
        sq += tmp
        np.sqrt(sq, out=tmp)
        tmp += self.eps
        np.divide(g, tmp, out=tmp)
        tmp *= self.lr
        self.target.flat -= tmp
        self.n_steps += 1
        if self.n_steps % self.FLUSH_EVERY == 0:
            sq[sq < np.finfo(np.float32).tiny] = 0.0

    def state_dict(self) -> dict[str, Any]:
        return {"step": self.n_steps, "square_avg": self.square_avg.clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.square_avg.copy_(state["square_avg"])
        self.n_steps = int(state["step"])
