"""PPO, proximal policy optimisation with RLlib's loss, as the EAA authors trained Pacman with it.

Paper: J. Schulman, F. Wolski, P. Dhariwal, A. Radford, O. Klimov, "Proximal Policy Optimization
Algorithms", arXiv 1707.06347, 2017; GAE from J. Schulman et al., "High-Dimensional Continuous
Control Using Generalized Advantage Estimation", ICLR 2016. Reference implementation: the EAA
release (``sophieyueguo/explainable_action_advising@a933b8c``: ``pacman/config.py``,
``pacman/model.py``) on RLlib 2.x's old-API-stack PPO (``rllib/algorithms/ppo/ppo_torch_policy.py``,
``ppo.py``, ``evaluation/postprocessing.py``, ``execution/train_ops.py``), described in
``spec/pacman_hfo_original.md`` §1.5, §1.6 and §1.8. The module reads top to bottom: config → pure
helpers (sampling, importance, the loss, the KL rule) → learner → rollout (``collect``,
``evaluate_greedy``, ``train``), CleanRL-style. The network is
:class:`~eaa_cli.learners.actor_critic.MlpActorCritic`; GAE, the rollout buffer and the train
batch are in :mod:`eaa_cli.learners.ppo_buffer`; this module re-exports them.

Model (``MlpActorCritic``, spec §1.5)
-------------------------------------
- Shared trunk ``fc1`` Linear(obs→256) → ReLU → ``fc2`` Linear(256→256) → ReLU → Dropout(0.5);
  actor head ``actor`` Linear(256→n_actions) gives logits, value head ``value`` Linear(256→1).
- PyTorch's default Linear init: the original passes RLlib's ``normc_initializer`` factory itself
  as the initializer, which initialises nothing (spec §1.5, reproduced on purpose).
- Dropout is on in SGD (train mode) and off for acting, for the value estimates of the rollout and
  for a loaded teacher (eval mode), as RLlib's TorchPolicy switches the model.

Loss (RLlib 2.x ``PPOTorchPolicy.loss``), per minibatch, means over its rows
---------------------------------------------------------------------------
``r = exp(log π(a|s) − logp_old)``; ``L = mean(−min(A·r, A·clip(r, 1 ± clip_param))
+ vf_loss_coeff·min((V(s) − V_target)², vf_clip_param) − entropy_coeff·H[π(·|s)])
+ kl_coeff·mean KL(π_old ‖ π)``. ``π_old`` is the rollout's distribution (its logits are stored),
``V_target = A_GAE + V_old`` (``Postprocessing.VALUE_TARGETS``), and the advantages are
standardised once over the whole train batch (``standardize_fields(["advantages"])``:
``(A − mean) / max(1e-4, std)``). Adam (lr 5e-4, torch's other defaults), no gradient clipping.
After each update (one train batch, ``num_sgd_iter`` epochs of ``sgd_minibatch_size`` rows) the
KL coefficient adapts to the mean KL of all its minibatch steps (``update_kl``): ×1.5 if
KL > 2·kl_target, ×0.5 if KL < 0.5·kl_target.

Original details kept on purpose
--------------------------------
1. The squared value error is clamped at ``vf_clip_param`` = 10 (RLlib 2.x).
2. Hitting the horizon is ``done`` without a bootstrap (RLlib's old API): ``bootstrap_truncated``
   defaults to False; True bootstraps a truncated step from V(final obs).
3. The KL term compares the stored eval-mode logits with the train-mode (dropout) logits, so it
   is > 0 from the first minibatch on, as in the original.
4. The rollout's value estimates and log-probs come from the eval-mode network, like RLlib's.

Deviations
----------
1. Rollouts step ``n_envs`` games in parallel for ``rollout_fragment_length`` steps (50 × 100 =
   the train batch of 5000). The original ran 1 worker with 1 env and gathered 50 fragments of
   100 steps in sequence; the fragment-end bootstraps and the batch size are the same, but a batch
   spans 50 games instead of ~5000 consecutive steps of one.
2. Each epoch shuffles the whole batch into minibatches (CleanRL, baselines ``ppo2``). RLlib's
   multi-GPU path cuts the loaded batch into fixed slices and permutes only their order, with the
   global ``np.random``.
3. Everything is seeded: network init through ``seeding.torch_init_seed(seed, "ppo")``, each
   update's minibatch order and dropout masks from generators derived from (seed, update index),
   action sampling from the ``rng`` the caller passes. The original seeds nothing.
4. ``train_on`` says what an advised student's buffer records. "executed" trains it on the action
   it executed (the paper's Alg. 1, DESIGN §5.1) with the log-prob its own policy gave that
   action; "sampled" keeps what the original's buffer held, the student's own sampled action and
   its log-prob while the env executed the advice (spec §1.8). "executed-behaviour" (what
   ``advise`` uses) trains on the executed action with the log-prob of the policy that chose it:
   the student's own where it executed its sample, 0 (probability 1) where the teacher, the
   internal model or a memory chose it. So the ratio of an advised row is π(a|s) ≤ 1. With
   "executed", a student that the internal model steers most of the time (Pacman EAA) records
   advised actions its policy gives log-probs down to −200; exp(logp − old_logp) then overflows
   and the network became NaN after ≈ 30 updates (≈ 1,500 episodes) in every Pacman EAA run.
5. Rewards are scaled by ``reward_scale`` = 0.01 for the advantages and value targets. The
   original fed the raw ±500 scores (``clip_rewards=False``), so nearly every squared value error
   exceeded the clamp of 10 and the critic got almost no gradient: with 1.0 our teachers ended
   150 iterations at −26 to 182 (3 seeds), far from the paper's ≈ 450; with 0.01 the value errors
   fit inside the clamp and seed 0 ends at 680 (best 920). ``reward_scale=1.0`` restores the
   original.
6. Acting runs a numpy forward pass on a copy of the weights refreshed after every weight change
   (≈10 µs per step instead of ≈60 µs through torch); a test checks it against the torch module.
7. Masks: the paper's Pacman has none (all ones). A 0 in ``masks`` excludes that action from
   sampling, the argmax and the importance; the loss itself is over all actions.

Callers pin torch (and BLAS) to one thread, as the stages do with ``seeding.single_threaded``:
the minibatches are small, and on a busy 2-core machine two torch threads made the toy-size
updates ~7x slower. One default update (200 SGD steps of 500 rows) takes ≈1.4-2.6 s on one core
(``benchmarks/bench_ppo.py``).
"""

from __future__ import annotations

import copy
import logging
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from eaa_cli.errors import ConfigError, check_int, is_real
from eaa_cli.learners.actor_critic import (
    MlpActorCritic,
)
from eaa_cli.learners.policy import check_state, greedy_actions, importance, source_sums
from eaa_cli.learners.ppo_buffer import (
    EpisodeSeeds,
    EpisodeStats,
    PPOBatch,
    RolloutBuffer,
    VecEnv,
    gae,
)
from eaa_cli.seeding import child_seed, make_rng, torch_generator, torch_init_seed

__all__ = [
    "PPOConfig",
    "gae",
    "log_softmax",
    "sample_actions",
    "greedy_actions",
    "importance",
    "ppo_loss",
    "adapt_kl_coeff",
    "MlpActorCritic",
    "PPOBatch",
    "RolloutBuffer",
    "PPOLearner",
    "VecEnv",
    "EpisodeSeeds",
    "EpisodeStats",
    "collect",
    "evaluate_greedy",
    "greedy_episodes",
    "OnlineRollout",
    "train",
]

logger = logging.getLogger(__name__)

STATE_FORMAT = "eaa.ppo.v1"
ADV_STD_MIN = 1e-4  # RLlib ``standardized``: (x − mean) / max(1e-4, std)


# --------------------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class PPOConfig:
    """PPO hyperparameters; defaults = the original's RLlib config (``config.py``, spec §1.5).

    Each field names its RLlib key. ``n_envs × rollout_fragment_length`` must equal
    ``train_batch_size``.
    """

    lr: float = 5e-4
    """Adam learning rate (RLlib ``lr``; original 5e-4)"""
    gamma: float = 0.99
    """discount factor γ (RLlib ``gamma``, its default 0.99)"""
    gae_lambda: float = 0.8
    """GAE λ (RLlib ``lambda``; original 0.8)"""
    clip_param: float = 0.2
    """surrogate clip ε: the ratio is clipped to [1 − ε, 1 + ε] (RLlib ``clip_param``; 0.2)"""
    vf_clip_param: float = 10.0
    """the SQUARED value error is clamped to ≤ this (RLlib 2.x ``vf_clip_param``; 10)"""
    vf_loss_coeff: float = 0.5
    """weight of the value loss (RLlib ``vf_loss_coeff``; original 0.5)"""
    entropy_coeff: float = 0.01
    """weight of the entropy bonus (RLlib ``entropy_coeff``; original 0.01)"""
    kl_coeff: float = 0.5
    """initial weight of the KL(old ‖ new) penalty, adapted per update (RLlib ``kl_coeff``)"""
    kl_target: float = 0.01
    """KL target of the adaptive rule: ×1.5 above 2·target, ×0.5 below target/2 (RLlib default)"""
    train_batch_size: int = 5000
    """env steps per update (RLlib ``train_batch_size``; original 5000)"""
    sgd_minibatch_size: int = 500
    """rows per SGD step (RLlib ``sgd_minibatch_size``; original 500)"""
    num_sgd_iter: int = 20
    """epochs over the train batch per update (RLlib ``num_sgd_iter``; original 20)"""
    hidden: int = 256
    """width of both shared hidden layers (the original's custom model: 256)"""
    dropout: float = 0.5
    """dropout probability after the shared layers, in SGD only (the original's model: 0.5)"""
    grad_clip: float | None = None
    """max global gradient norm, None = no clipping (RLlib ``grad_clip``, PPO default None)"""
    n_envs: int = 50
    """games stepped in parallel per rollout (RLlib ``num_envs_per_worker``; original: 1 env)"""
    rollout_fragment_length: int = 100
    """steps per game per rollout (RLlib ``rollout_fragment_length``; original 100)"""
    bootstrap_truncated: bool = False
    """bootstrap a truncated step from V(final obs); False = RLlib old API (done, no bootstrap)"""
    reward_scale: float = 0.01
    """rewards are multiplied by this for the advantages and value targets only (returns are
    reported unscaled). 0.01 keeps the value errors inside the clamp of ``vf_clip_param`` so the
    critic learns; 1.0 = the original's raw ±500 (``clip_rewards=False``), with which the critic
    gets almost no gradient and the teacher stalls far below the paper's return"""
    train_on: Literal["sampled", "executed", "executed-behaviour"] = "executed"
    """what an advised student's buffer records (module notes, 4): "executed" (Alg. 1, the
    student's log-prob), "executed-behaviour" (Alg. 1, the log-prob of whoever chose the action:
    1 for advice; ``advise``'s default) or "sampled" (the original's buffer). A teacher executes
    its own samples, so all three train it the same way"""

    def __post_init__(self) -> None:
        for name in ("lr", "clip_param", "vf_clip_param", "kl_target"):
            value = getattr(self, name)
            if not is_real(value) or not value > 0:
                raise ConfigError(f"'{name}' must be a float > 0; got {value!r}.")
        for name in ("vf_loss_coeff", "entropy_coeff", "kl_coeff"):
            value = getattr(self, name)
            if not is_real(value) or not value >= 0:
                raise ConfigError(f"'{name}' must be a float >= 0; got {value!r}.")
        for name in ("gamma", "gae_lambda"):
            value = getattr(self, name)
            if not is_real(value) or not 0.0 <= value <= 1.0:
                raise ConfigError(f"'{name}' must be a float in [0, 1]; got {value!r}.")
        if not is_real(self.dropout) or not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"'dropout' must be a float in [0, 1); got {self.dropout!r}.")
        if self.grad_clip is not None and (not is_real(self.grad_clip) or not self.grad_clip > 0):
            raise ConfigError(f"'grad_clip' must be a float > 0 or None; got {self.grad_clip!r}.")
        for name in (
            "train_batch_size",
            "sgd_minibatch_size",
            "num_sgd_iter",
            "hidden",
            "n_envs",
            "rollout_fragment_length",
        ):
            check_int(name, getattr(self, name))
        if not is_real(self.reward_scale) or not self.reward_scale > 0:
            raise ConfigError(f"'reward_scale' must be a float > 0; got {self.reward_scale!r}.")
        if not isinstance(self.bootstrap_truncated, bool):
            raise ConfigError(
                f"'bootstrap_truncated' must be a bool; got {self.bootstrap_truncated!r}."
            )
        if self.train_on not in ("sampled", "executed", "executed-behaviour"):
            raise ConfigError(
                f"'train_on' must be one of 'executed', 'executed-behaviour', 'sampled'; got "
                f"{self.train_on!r}."
            )
        if self.n_envs * self.rollout_fragment_length != self.train_batch_size:
            raise ConfigError(
                f"'train_batch_size' must equal n_envs × rollout_fragment_length "
                f"({self.n_envs} × {self.rollout_fragment_length} = "
                f"{self.n_envs * self.rollout_fragment_length}); got {self.train_batch_size!r}."
            )
        if self.sgd_minibatch_size > self.train_batch_size:
            raise ConfigError(
                f"'sgd_minibatch_size' must be an int <= train_batch_size "
                f"({self.train_batch_size}); got {self.sgd_minibatch_size!r}."
            )


# --------------------------------------------------------------------------------------------------
# Pure helpers
# --------------------------------------------------------------------------------------------------


def log_softmax(logits: NDArray[np.floating[Any]]) -> NDArray[np.float64]:
    """Row-wise log-softmax in float64, ``(B, A) -> (B, A)``."""
    z = np.asarray(logits, dtype=np.float64)
    z = z - z.max(axis=-1, keepdims=True)
    logp: NDArray[np.float64] = z - np.log(np.exp(z).sum(axis=-1, keepdims=True))
    return logp


def sample_actions(
    logits: NDArray[np.floating[Any]],
    masks: NDArray[np.integer[Any]] | None,
    rng: np.random.Generator,
) -> NDArray[np.int64]:
    """One action per row from softmax(logits) over the available actions, by inverse CDF.

    Draws exactly one ``rng.random()`` per row. Unavailable actions (mask 0) have probability 0:
    their logits are dropped before the softmax, so no log of a masked probability is taken.

    Parameters
    ----------
    logits : (B, A) actor logits
    masks : (B, A) availability, 1 = available (None = all available)
    """
    z = np.array(logits, dtype=np.float64)
    if masks is not None:
        z[np.asarray(masks) <= 0] = -np.inf
    z -= z.max(axis=1, keepdims=True)
    cdf = np.cumsum(np.exp(z), axis=1)
    u = rng.random(z.shape[0])
    u *= cdf[:, -1]
    # the first action whose cumulative mass exceeds u; masked actions add no mass, so are skipped
    actions: NDArray[np.intp] = np.count_nonzero(cdf <= u[:, None], axis=1)
    over = actions >= z.shape[1]  # u·total rounded up to total (probability ~2^-53)
    if over.any():
        actions[over] = z.shape[1] - 1 - np.isfinite(z[over, ::-1]).argmax(axis=1)
    return actions.astype(np.int64)


def ppo_loss(
    logits: torch.Tensor,
    values: torch.Tensor,
    *,
    actions: torch.Tensor,
    old_logp: torch.Tensor,
    old_logits: torch.Tensor,
    advantages: torch.Tensor,
    value_targets: torch.Tensor,
    kl_coeff: float,
    config: PPOConfig,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """RLlib 2.x's PPO loss of one minibatch (``PPOTorchPolicy.loss``; see the module docstring).

    Parameters
    ----------
    logits, values : (B, A), (B,) the current (train-mode) network outputs
    actions, old_logp : (B,) the buffer's actions and their log-probs under the rollout policy
    old_logits : (B, A) the rollout policy's logits (for KL(old ‖ new))
    advantages : (B,) advantages, already standardised over the train batch
    value_targets : (B,) GAE value targets

    Returns
    -------
    total loss (scalar tensor) and its detached parts ``policy_loss`` (mean −surrogate),
    ``vf_loss`` (mean clamped squared error), ``entropy`` and ``kl`` (means over the rows).
    """
    logp_all = torch.log_softmax(logits, dim=-1)
    logp = logp_all.gather(1, actions[:, None]).squeeze(1)
    ratio = torch.exp(logp - old_logp)
    surrogate = torch.min(
        advantages * ratio,
        advantages * torch.clamp(ratio, 1.0 - config.clip_param, 1.0 + config.clip_param),
    )
    old_logp_all = torch.log_softmax(old_logits, dim=-1)
    mean_kl = (old_logp_all.exp() * (old_logp_all - logp_all)).sum(dim=-1).mean()
    entropy = -(logp_all.exp() * logp_all).sum(dim=-1)
    vf_loss = torch.clamp((values - value_targets) ** 2, 0.0, config.vf_clip_param)
    total = torch.mean(-surrogate + config.vf_loss_coeff * vf_loss - config.entropy_coeff * entropy)
    if kl_coeff > 0.0:  # RLlib adds the term only while the coefficient is positive
        total = total + kl_coeff * mean_kl
    parts = {
        "policy_loss": -surrogate.mean().detach(),
        "vf_loss": vf_loss.mean().detach(),
        "entropy": entropy.mean().detach(),
        "kl": mean_kl.detach(),
    }
    return total, parts


def adapt_kl_coeff(kl_coeff: float, kl: float, kl_target: float) -> float:
    """RLlib's adaptive KL rule (``KLCoeffMixin.update_kl``), applied after each update.

    ×1.5 if ``kl > 2·kl_target``, ×0.5 if ``kl < 0.5·kl_target``, else unchanged.
    """
    if kl > 2.0 * kl_target:
        return kl_coeff * 1.5
    if kl < 0.5 * kl_target:
        return kl_coeff * 0.5
    return kl_coeff


# --------------------------------------------------------------------------------------------------
# Learner
# --------------------------------------------------------------------------------------------------


class PPOLearner:
    """A PPO agent: :class:`MlpActorCritic`, Adam, the adaptive KL coefficient, the counters.

    Acting (:meth:`policy`, :meth:`act`) runs a numpy forward pass in eval mode; :meth:`update`
    runs RLlib's SGD on one train batch. The torch module ``model`` always holds the current
    weights; change them only through this class (``update``, ``load_state_dict``,
    ``load_policy_state_dict``) so the numpy copy is refreshed.

    Parameters
    ----------
    obs_dim, n_actions : env sizes (Pacman: 13, 4)
    config : hyperparameters (default :class:`PPOConfig`)
    seed : seeds the init (``torch_init_seed(seed, "ppo")``) and every update's shuffles and
        dropout masks (with the update index)
    """

    n_agents = 1
    recurrent = False
    """acting reads the observation only (a teacher need not see every step)"""

    def __init__(
        self, obs_dim: int, n_actions: int, config: PPOConfig | None = None, *, seed: int
    ) -> None:
        check_int("obs_dim", obs_dim)
        check_int("n_actions", n_actions)
        check_int("seed", seed, minimum=0)
        self.config = PPOConfig() if config is None else config
        self.obs_dim, self.n_actions, self.seed = int(obs_dim), int(n_actions), int(seed)
        cfg = self.config
        with torch_init_seed(self.seed, "ppo"):
            self.model = MlpActorCritic(self.obs_dim, self.n_actions, cfg.hidden, cfg.dropout)
        self.model.eval()
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        self.kl_coeff = float(cfg.kl_coeff)
        """current KL coefficient (adapted after every update)"""
        self.n_updates = 0
        """number of completed :meth:`update` calls"""
        self._refresh_weights()
        self._step: tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]] | None = (
            None  # last step_logits call
        )
        self._online: OnlineRollout | None = None

    # --- acting (numpy forward pass on a copy of the weights) ------------------------------------

    def _refresh_weights(self) -> None:
        """Copy the weights for the numpy forward pass, each layer as ``[W^T; b]`` (in, out)."""
        m = self.model

        def layer(weight: torch.Tensor, bias: torch.Tensor) -> NDArray[np.float32]:
            return np.vstack([weight.detach().numpy().T, bias.detach().numpy()[None]])

        self._l1 = layer(m.fc1.weight, m.fc1.bias)
        self._l2 = layer(m.fc2.weight, m.fc2.bias)
        # both heads in one matmul: columns [logits | value]
        heads_weight = torch.cat([m.actor.weight, m.value.weight])
        heads_bias = torch.cat([m.actor.bias, m.value.bias])
        self._lh = layer(heads_weight, heads_bias)
        # B = 1 scratch rows [x | 1]: the bias is the last weight row, so a layer is one matmul
        hidden = self.config.hidden
        self._x1 = np.ones((1, self.obs_dim + 1), dtype=np.float32)
        self._h1 = np.ones((1, hidden + 1), dtype=np.float32)
        self._h2 = np.ones((1, hidden + 1), dtype=np.float32)

    def policy(self, obs: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Eval-mode logits and values, ``(B, obs_dim) -> ((B, n_actions), (B,))`` float32.

        Same math as ``model.eval()(obs)`` in numpy (float32; equal up to summation order). B = 1,
        the advised student's per-step call, runs on preallocated rows (≈25% faster).
        """
        l1, l2, lh = self._l1, self._l2, self._lh
        if len(obs) == 1:
            x, h1, h2 = self._x1, self._h1, self._h2
            x[:, :-1] = obs
            np.dot(x, l1, out=h1[:, :-1])
            np.maximum(h1, 0.0, out=h1)  # the trailing 1 stays 1
            np.dot(h1, l2, out=h2[:, :-1])
            np.maximum(h2, 0.0, out=h2)
            out = h2 @ lh
        else:
            h = np.asarray(obs, dtype=np.float32) @ l1[:-1]
            h += l1[-1]
            np.maximum(h, 0.0, out=h)
            h = h @ l2[:-1]
            h += l2[-1]
            np.maximum(h, 0.0, out=h)
            out = h @ lh[:-1]
            out += lh[-1]
        return out[:, :-1], out[:, -1]

    def policy_rows(
        self, obs: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """:meth:`policy` of every row on its own, bit for bit ``policy(obs[k : k + 1])``, in one
        call: ``(B, obs_dim) -> ((B, n_actions), (B,))`` (the batched evaluation games).

        numpy's stacked matmul makes one BLAS call of the batch-1 shape per row; :meth:`policy` of
        the whole batch sums in another order.
        """
        b = len(obs)
        x = np.ones((b, 1, self.obs_dim + 1), dtype=np.float32)
        x[:, 0, :-1] = obs
        h = x
        for layer in (self._l1, self._l2):
            nxt = np.ones((b, 1, layer.shape[1] + 1), dtype=np.float32)
            nxt[:, :, :-1] = h @ layer
            np.maximum(nxt, 0.0, out=nxt)  # the trailing 1 stays 1
            h = nxt
        out = (h @ self._lh)[:, 0, :]
        return out[:, :-1], out[:, -1]

    def act(
        self,
        obs: NDArray[np.float32],
        masks: NDArray[np.int8] | None = None,
        *,
        explore: bool,
        rng: np.random.Generator | None = None,
    ) -> NDArray[np.int64]:
        """Actions ``(B,)``: sampled from softmax(logits) (``explore``) or the argmax.

        ``masks`` (B, n_actions), 1 = available; a 0 excludes that action (Pacman: all ones).
        """
        logits, _ = self.policy(obs)
        if explore:
            if rng is None:
                raise ValueError("act(explore=True) needs an rng")
            return sample_actions(logits, masks, rng)
        return greedy_actions(logits, masks)

    def importance(
        self, logits: NDArray[np.float32], masks: NDArray[np.int8] | None = None
    ) -> NDArray[np.float64]:
        """I(s) per row from :meth:`policy` logits, max − min log-softmax (:func:`importance`)."""
        return importance(logits, masks)

    def training_actions(
        self,
        logits: NDArray[np.floating[Any]],
        sampled: NDArray[np.integer[Any]],
        executed: NDArray[np.integer[Any]],
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """The actions a buffer records under ``config.train_on``, with their rollout log-probs.

        "executed": the actions the env executed (advice included; paper Alg. 1) with the
        student's log-probs; "executed-behaviour": the same actions, with log-prob 0 where the
        executed action is not the student's sample (a deterministic advisor chose it);
        "sampled": the student's own samples, as the original's RLlib buffer kept them (spec
        §1.8).

        Parameters
        ----------
        logits : (B, n_actions) the rollout logits of this step
        sampled, executed : (B,) the student's sampled and the executed actions
        """
        mode = self.config.train_on
        chosen = np.asarray(sampled if mode == "sampled" else executed, dtype=np.int64)
        logp = log_softmax(logits)[np.arange(chosen.shape[0]), chosen]
        if mode == "executed-behaviour":
            logp = np.where(chosen == np.asarray(sampled), logp, 0.0)
        return chosen, logp.astype(np.float32)

    # --- step-policy protocol (learners.policy.StepPolicy): one step of one game at a time ----

    def start_episode(self) -> None:
        """Nothing to reset: the policy is feed-forward."""

    def step_logits(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """Eval-mode logits for this step, ``(1, obs_dim) -> (1, n_actions)``.

        The step's observation, logits and value are kept for :meth:`online_recorder`.
        """
        obs = np.asarray(obs, dtype=np.float32)
        logits, values = self.policy(obs)
        self._step = (obs, logits, values)
        return logits

    def record_actions(self, actions: NDArray[np.int64]) -> None:
        """Nothing to record: the policy does not read its past actions."""

    def online_recorder(self, limit: int) -> OnlineRollout:
        """The rollout an advised student's steps go into (one per learner, kept across episodes:
        PPO updates every ``train_batch_size`` steps, in the middle of episodes)."""
        if self._online is None:
            self._online = OnlineRollout(self)
        self._online.start_episode()
        return self._online

    # --- learning ----------------------------------------------------------------------------

    def update(self, batch: PPOBatch) -> dict[str, float]:
        """One PPO update on a train batch: ``num_sgd_iter`` epochs of shuffled minibatches.

        Advantages are standardised over the whole batch first. A batch smaller than
        ``sgd_minibatch_size`` is one minibatch; otherwise each epoch takes
        ``len(batch) // sgd_minibatch_size`` minibatches of a fresh permutation (the rest of the
        permutation is skipped in that epoch). Then the KL coefficient adapts to the mean KL.

        Returns
        -------
        means over all SGD steps of ``total_loss``, ``policy_loss``, ``vf_loss``, ``entropy``,
        ``kl``; ``kl_coeff`` = the coefficient used in this update (the adapted one is
        :attr:`kl_coeff`), ``n_sgd_steps``.
        """
        cfg = self.config
        n = len(batch)
        assert n >= 1, "an update needs at least one row"
        adv = np.asarray(batch.advantages, dtype=np.float64)
        adv = (adv - adv.mean()) / max(ADV_STD_MIN, float(adv.std()))
        b_obs = torch.as_tensor(np.asarray(batch.obs, dtype=np.float32))
        b_actions = torch.as_tensor(np.asarray(batch.actions, dtype=np.int64))
        b_logp = torch.as_tensor(np.asarray(batch.logp, dtype=np.float32))
        b_logits = torch.as_tensor(np.asarray(batch.logits, dtype=np.float32))
        b_advantages = torch.as_tensor(adv.astype(np.float32))
        b_targets = torch.as_tensor(np.asarray(batch.value_targets, dtype=np.float32))

        rng = make_rng(self.seed, "ppo-sgd", self.n_updates)
        generator = torch_generator(self.seed, "ppo-dropout", self.n_updates)
        mb_size = min(cfg.sgd_minibatch_size, n)
        n_minibatches = n // mb_size
        kl_coeff = self.kl_coeff
        sums = torch.zeros(5, dtype=torch.float64)
        self.model.train()
        try:
            for _epoch in range(cfg.num_sgd_iter):
                b_inds = torch.as_tensor(rng.permutation(n))
                for k in range(n_minibatches):
                    mb_inds = b_inds[k * mb_size : (k + 1) * mb_size]
                    logits, values = self.model(b_obs[mb_inds], generator)
                    loss, parts = ppo_loss(
                        logits,
                        values,
                        actions=b_actions[mb_inds],
                        old_logp=b_logp[mb_inds],
                        old_logits=b_logits[mb_inds],
                        advantages=b_advantages[mb_inds],
                        value_targets=b_targets[mb_inds],
                        kl_coeff=kl_coeff,
                        config=cfg,
                    )
                    self.optimizer.zero_grad()
                    loss.backward()
                    if cfg.grad_clip is not None:
                        nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
                    self.optimizer.step()
                    sums += torch.stack(
                        [loss.detach(), parts["policy_loss"], parts["vf_loss"],
                         parts["entropy"], parts["kl"]]
                    ).double()  # fmt: skip
        finally:
            self.model.eval()
            self._refresh_weights()
        n_steps = cfg.num_sgd_iter * n_minibatches
        total, policy_loss, vf_loss, entropy, kl = (sums / n_steps).tolist()
        # --- adaptive KL (RLlib update_kl, on the mean KL of all SGD steps of this update)
        self.kl_coeff = adapt_kl_coeff(kl_coeff, kl, cfg.kl_target)
        self.n_updates += 1
        stats = {
            "total_loss": total,
            "policy_loss": policy_loss,
            "vf_loss": vf_loss,
            "entropy": entropy,
            "kl": kl,
            "kl_coeff": kl_coeff,
            "n_sgd_steps": float(n_steps),
        }
        if batch.sources is not None:
            stats.update(self._source_stats(batch, adv))
        return stats

    def _source_stats(self, batch: PPOBatch, adv: NDArray[np.float64]) -> dict[str, float]:
        """Per-source sums (``policy.source_sums``) of one update's rows: the standardised
        advantage the loss used, the rollout probability of the trained action (behaviour,
        ``exp(logp)``), the rollout policy's own probability of it (``pi_taken``) and after the
        update (``pi_after``), and whether it was the rollout policy's greedy action."""
        actions = np.asarray(batch.actions, dtype=np.int64)
        rows = np.arange(len(actions))
        before = np.exp(log_softmax(np.asarray(batch.logits, dtype=np.float64)))
        logits_after, _ = self.policy(np.asarray(batch.obs, dtype=np.float32))
        after = np.exp(log_softmax(np.asarray(logits_after, dtype=np.float64)))
        return source_sums(
            np.asarray(batch.sources, dtype=np.int64),
            advantage=adv,
            behaviour=np.exp(np.asarray(batch.logp, dtype=np.float64)),
            pi_taken=before[rows, actions],
            pi_after=after[rows, actions],
            agree=(before.argmax(axis=1) == actions).astype(np.float64),
        )

    # --- persistence -------------------------------------------------------------------------

    def _dims(self) -> dict[str, int]:
        return {"obs_dim": self.obs_dim, "n_actions": self.n_actions}

    def state_dict(self) -> dict[str, Any]:
        """A copy of everything needed to resume bit-exactly.

        Weights, Adam state, the KL coefficient, the update counter and the seed (the update
        streams derive from it). Only tensors and plain values: ``torch.save`` it and read it back
        with ``torch.load(..., weights_only=True)``. The caller's ``rng`` is not part of it.
        """
        return {
            "format": STATE_FORMAT,
            "config": asdict(self.config),
            "dims": self._dims(),
            "seed": self.seed,
            "model": {k: v.clone() for k, v in self.model.state_dict().items()},
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
            "kl_coeff": self.kl_coeff,
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` of a learner with the same config and sizes.

        Raises
        ------
        ConfigError : the state is not a PPO state, or was saved with other sizes or config.
        """
        check_state(state, self, learner="PPO", state_format=STATE_FORMAT)
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.seed = int(state["seed"])
        self.kl_coeff = float(state["kl_coeff"])
        self.n_updates = int(state["n_updates"])
        self._refresh_weights()

    def policy_state_dict(self) -> dict[str, torch.Tensor]:
        """The network weights only (a copy), for teacher artefacts."""
        return {k: v.clone() for k, v in self.model.state_dict().items()}

    def load_policy_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Load network weights (strict); the optimiser and counters are left as they are."""
        self.model.load_state_dict(state)
        self._refresh_weights()


# --------------------------------------------------------------------------------------------------
# Rollout
# --------------------------------------------------------------------------------------------------


class OnlineRollout:
    """The steps of one game played outside :func:`collect` (an advised student), trained on.

    The stage's episode loop calls, per step, :meth:`PPOLearner.step_logits`, then
    :meth:`propose` (the student's own sampled action), then :meth:`step` with the EXECUTED
    action (its own, reused or advised) and the outcome. The buffer records the executed or the
    sampled action (``config.train_on``) with its rollout log-prob; when it holds
    ``train_batch_size`` steps, GAE bootstraps from V(next obs) and the learner updates at once,
    mid-episode if need be (RLlib ``truncate_episodes``). Needs ``config.n_envs == 1``.
    """

    epsilon = None
    """PPO has no ε (the episode loop's teacher sees None)"""

    def __init__(self, learner: PPOLearner) -> None:
        cfg = learner.config
        if cfg.n_envs != 1:
            raise ConfigError(
                f"an advised PPO student plays one game; 'n_envs' must be 1 (with "
                f"rollout_fragment_length = train_batch_size); got {cfg.n_envs}."
            )
        self.learner = learner
        self.buffer = RolloutBuffer.for_learner(learner)
        self.episode_return = 0.0
        self._stats: list[dict[str, float]] = []

    def start_episode(self) -> None:
        """A new episode of the game (the buffer carries on)."""
        self.episode_return = 0.0
        self._stats = []

    def start(
        self,
        obs: NDArray[np.number[Any]],
        masks: NDArray[np.integer[Any]],
        state: NDArray[np.number[Any]],
    ) -> None:
        """The reset observation (nothing to store: :meth:`step` records each step's input)."""

    def propose(
        self,
        logits: NDArray[np.floating[Any]],
        masks: NDArray[np.integer[Any]],
        rng: np.random.Generator,
    ) -> NDArray[np.int64]:
        """The student's own action, sampled from softmax(logits) with ``rng``."""
        return sample_actions(logits, masks, rng)

    def step(
        self,
        actions: NDArray[np.integer[Any]],
        reward: float,
        obs: NDArray[np.number[Any]],
        masks: NDArray[np.integer[Any]],
        state: NDArray[np.number[Any]],
        *,
        proposal: NDArray[np.integer[Any]],
        terminated: bool,
        truncated: bool,
        sources: NDArray[np.integer[Any]] | None = None,
    ) -> None:
        """Record the step that :meth:`PPOLearner.step_logits` saw; update when the buffer fills.

        ``actions`` were executed, ``proposal`` was sampled; ``obs`` is the next observation.
        ``sources`` (who decided each action) enters only the updates' per-source statistics:
        what an advised step trains is ``config.train_on``.
        """
        learner = self.learner
        assert learner._step is not None, "record() before the step's logits were computed"
        step_obs, logits, values = learner._step
        chosen, logp = learner.training_actions(logits, proposal, actions)
        done = bool(terminated) or bool(truncated)
        self.buffer.add(
            step_obs,
            chosen,
            logp,
            values,
            np.array([reward], dtype=np.float32),
            np.array([bool(terminated)]),
            np.array([bool(truncated)]),
            logits=logits,
            final_values=(
                learner.policy(np.asarray(obs, dtype=np.float32))[1]
                if truncated and learner.config.bootstrap_truncated
                else None
            ),
            sources=None if sources is None else np.asarray(sources, dtype=np.int64),
        )
        self.episode_return += float(reward)
        if self.buffer.full:
            last_values = (
                np.zeros(1, dtype=np.float32)
                if done
                else learner.policy(np.asarray(obs, dtype=np.float32))[1]
            )
            self.buffer.compute_returns(last_values)
            self._stats.append(learner.update(self.buffer.batch()))
            self.buffer.clear()

    def finish(self, *, terminated: bool) -> tuple[None, dict[str, float]]:
        """End of the episode: no batch (updates happen in :meth:`step`) and the statistics of
        the last update done during the episode, with ``n_updates`` = how many; the per-source
        sums (``src/...``) are those of every update of the episode."""
        stats = (
            {k: v for k, v in self._stats[-1].items() if not k.startswith("src/")}
            if self._stats
            else {}
        )
        for update in self._stats:
            for key, value in update.items():
                if key.startswith("src/"):
                    stats[key] = stats.get(key, 0.0) + value
        if self._stats:
            stats["n_updates_in_episode"] = float(len(self._stats))
        return None, stats


def collect(
    vec: VecEnv,
    learner: PPOLearner,
    buffer: RolloutBuffer,
    obs: NDArray[np.float32],
    rng: np.random.Generator,
    *,
    seeds: EpisodeSeeds,
) -> tuple[NDArray[np.float32], EpisodeStats]:
    """Fill ``buffer`` with ``buffer.n_steps`` steps of every game (the learner's own policy).

    Actions are sampled from the eval-mode policy with ``rng``; finished games are reset with
    ``seeds.next_seeds``. The buffer is cleared first. ``obs`` is the current observation of
    every game (from ``vec.reset(seeds.initial())`` or the previous call).

    Returns
    -------
    the observation after the last step (N, obs_dim) — pass it to the next call, and its values
    to :meth:`RolloutBuffer.compute_returns` — and the episodes that finished.
    """
    n = vec.n_games
    assert buffer.n_envs == n, f"buffer has {buffer.n_envs} envs, the vector env {n} games"
    buffer.clear()
    rows = np.arange(n)
    returns: list[float] = []
    lengths: list[int] = []
    ended: list[bool] = []
    for _step in range(buffer.n_steps):
        # --- ALGO LOGIC: action logic (eval mode, no dropout)
        logits, values = learner.policy(obs)
        actions = sample_actions(logits, None, rng)
        logp = log_softmax(logits)[rows, actions]
        # --- execute the games
        next_obs, reward, terminated, truncated = vec.step(actions)
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        final_values = None
        if buffer.bootstrap_truncated:
            final_values = np.zeros(n, dtype=np.float32)
            cut = truncated & ~terminated
            if cut.any():
                final_values[cut] = learner.policy(next_obs[cut])[1]
        buffer.add(
            obs, actions, logp, values, reward, terminated, truncated,
            logits=logits, final_values=final_values,
        )  # fmt: skip
        # --- episode bookkeeping and resets
        seeds.returns += reward
        seeds.lengths += 1
        done = terminated | truncated
        if done.any():
            for g in np.flatnonzero(done):
                returns.append(float(seeds.returns[g]))
                lengths.append(int(seeds.lengths[g]))
                ended.append(bool(terminated[g]))
            reset_obs = vec.reset_games(done, seeds.next_seeds(done))
            next_obs = np.where(done[:, None], reset_obs, next_obs)
        obs = np.asarray(next_obs, dtype=np.float32)
    return obs, EpisodeStats(returns=returns, lengths=lengths, terminated=ended)


def evaluate_greedy(vec: VecEnv, learner: PPOLearner, *, n_episodes: int, seed: int) -> list[float]:
    """Returns of ``n_episodes`` greedy episodes (argmax, eval mode), in episode order.

    :func:`greedy_episodes` also gives their lengths.
    """
    return greedy_episodes(vec, learner, n_episodes=n_episodes, seed=seed).returns


def greedy_episodes(
    vec: VecEnv, learner: PPOLearner, *, n_episodes: int, seed: int
) -> EpisodeStats:
    """Returns and lengths of ``n_episodes`` greedy episodes (argmax, eval mode), in episode order.

    Episode ``k`` is reset with ``child_seed(seed, "ppo-eval", k)``; the vector env's games play
    episodes 0, 1, ... in parallel until all are done (games with nothing left to play run spare
    episodes whose returns are dropped). With a deterministic policy the returns therefore do not
    depend on the number of games. The env must end every episode (e.g. by truncation).
    """
    check_int("n_episodes", n_episodes)
    n = vec.n_games
    results = np.full(n_episodes, np.nan)
    episode = np.full(n, -1, dtype=np.int64)  # episode index each game plays, -1 = spare
    next_k = 0
    spare = 0

    def assign(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
        nonlocal next_k, spare
        seeds = np.zeros(n, dtype=np.int64)
        for g in np.flatnonzero(mask):
            if next_k < n_episodes:
                episode[g], next_k = next_k, next_k + 1
                seeds[g] = child_seed(seed, "ppo-eval", int(episode[g]))
            else:
                episode[g], spare = -1, spare + 1
                seeds[g] = child_seed(seed, "ppo-eval-spare", spare)
        return seeds

    obs = vec.reset([int(s) for s in assign(np.ones(n, dtype=bool))])
    running = np.zeros(n, dtype=np.float64)
    steps = np.zeros(n, dtype=np.int64)
    lengths = np.zeros(n_episodes, dtype=np.int64)
    n_done = 0
    while n_done < n_episodes:
        logits, _ = learner.policy(obs)
        obs, reward, terminated, truncated = vec.step(greedy_actions(logits, None))
        running += reward
        steps += 1
        done = np.asarray(terminated, bool) | np.asarray(truncated, bool)
        if done.any():
            for g in np.flatnonzero(done):
                if episode[g] >= 0:
                    results[episode[g]] = running[g]
                    lengths[episode[g]] = steps[g]
                    n_done += 1
            running[done] = 0.0
            steps[done] = 0
            reset_obs = vec.reset_games(done, assign(done))
            obs = np.where(done[:, None], reset_obs, obs)
        obs = np.asarray(obs, dtype=np.float32)
    return EpisodeStats(returns=[float(r) for r in results], lengths=[int(x) for x in lengths])


def train(
    vec: VecEnv,
    learner: PPOLearner,
    *,
    iterations: int,
    seed: int,
    callback: Callable[[int, dict[str, float]], None] | None = None,
) -> list[dict[str, float]]:
    """Train ``learner`` on ``vec`` for ``iterations`` PPO iterations, top to bottom.

    Each iteration collects ``rollout_fragment_length`` steps of each of the ``n_envs`` games,
    computes GAE and runs one :meth:`PPOLearner.update`. Games keep running across iterations
    (RLlib's ``truncate_episodes``). Action sampling draws from ``make_rng(seed, "ppo-actions")``
    and resets from :class:`EpisodeSeeds` ``(seed, n_games)``.

    Returns
    -------
    one stats dict per iteration (also passed to ``callback(iteration, stats)``): the update's
    statistics plus ``iteration``, ``env_steps`` (total so far), ``n_episodes`` (finished in this
    iteration), ``episode_return_mean`` and ``episode_len_mean`` (NaN if none finished).
    """
    check_int("iterations", iterations, minimum=0)
    cfg = learner.config
    if vec.n_games != cfg.n_envs:
        raise ConfigError(
            f"the vector env has {vec.n_games} games but PPOConfig.n_envs is {cfg.n_envs}; "
            f"build it with n_games={cfg.n_envs} or change n_envs and train_batch_size"
        )
    # --- setup: storage, generators, first reset
    buffer = RolloutBuffer.for_learner(learner)
    rng = make_rng(seed, "ppo-actions")
    seeds = EpisodeSeeds(seed, vec.n_games)
    obs = np.asarray(vec.reset(seeds.initial()), dtype=np.float32)
    history: list[dict[str, float]] = []
    env_steps = 0
    for iteration in range(iterations):
        # --- rollout
        obs, episodes = collect(vec, learner, buffer, obs, rng, seeds=seeds)
        env_steps += buffer.n_steps * buffer.n_envs
        # --- bootstrap value at the fragment end, GAE
        _, last_values = learner.policy(obs)
        buffer.compute_returns(last_values)
        # --- optimise
        stats = learner.update(buffer.batch())
        stats.update(
            iteration=float(iteration),
            env_steps=float(env_steps),
            n_episodes=float(episodes.n_episodes),
            episode_return_mean=float(np.mean(episodes.returns)) if episodes.returns else math.nan,
            episode_len_mean=float(np.mean(episodes.lengths)) if episodes.lengths else math.nan,
        )
        logger.debug("ppo iteration %d: %s", iteration, stats)
        history.append(stats)
        if callback is not None:
            callback(iteration, stats)
    return history
