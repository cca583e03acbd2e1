"""COMA, counterfactual multi-agent policy gradients, as the EAA authors ran it on USAR.

Paper: J. Foerster, G. Farquhar, T. Afouras, N. Nardelli, S. Whiteson, "Counterfactual Multi-Agent
Policy Gradients", AAAI 2018. Reference implementation: the EAA release
(``sophieyueguo/explainable_action_advising@a933b8c``: ``USAR/policy/coma.py``, ``common/utils.py``,
``common/rollout.py``, ``agent/agent.py``, derived from ``starry-sky6688/MARL-Algorithms``),
described in ``spec/usar_original.md`` §2. The module reads top to bottom: config → pure helpers →
learner → rollout. The networks, their inputs and the numpy forward/backward passes and optimiser
the update runs are in :mod:`eaa_cli.learners.coma_nets` (re-exported here).

Model (one parameter set shared by the agents, centralised critic)
------------------------------------------------------------------
- Actor: ``obs_i ++ onehot(u_{t-1}^i) ++ onehot(i)`` → ``fc1`` (64) → ReLU → ``rnn`` GRUCell(64) →
  ``fc2`` → logits z (the original calls them "q_value"). Policy
  ``π = (1 − ε)·softmax(z over ALL actions) + ε/|avail|``, unavailable entries zeroed, renormalised.
- Critic: ``Q_i(s_t, o_t^i, u_{t−1}, u_t^{−i}, i)`` over agent i's own actions: ``fc1`` (128) → ReLU
  → ``fc2`` (128) → ReLU → ``fc3``. Input order ``s_t ++ o_t^i ++ joint onehot u_{t−1} ++ joint
  onehot u_t with agent i's block zeroed ++ onehot(i)`` (98 inputs for 4 rooms, 274 for 14). Module
  names equal the original's, so the authors' state dicts load unchanged.
- One update per episode (on-policy, no replay, no entropy bonus, no reward scaling):
  critic first: ``y`` = TD(λ) targets from the target critic at ``u_{t+1}``, loss
  ``mean (y − Q(u_t))²``; then the actor with the critic's *pre-update* Q:
  ``A = Q(u) − Σ_a π(a)·Q(a)`` (the counterfactual baseline), loss ``−mean A·log π(u)``. One RMSprop
  step each (torch's defaults α 0.99, eps 1e-8; actor lr 1e-4, critic lr 1e-3), gradient norm
  clipped at 10; hard target update when ``train_step > 0 and train_step % 200 == 0`` (train_step =
  updates done before this one).
- ε starts at 0.5 and drops by 0.00064 at the *start* of each training episode while it is > 0.02;
  float rounding makes it settle at 0.01936 after 751 episodes (:func:`epsilon_at`).

Original details kept on purpose
--------------------------------
1. TD(λ) λ-return of n-step returns exactly as ``common/utils.py:td_lambda_target``, including a
   truncated episode's bootstrap from the target critic at action index 0 with a zero "next joint
   action" (spec §9.13). :func:`td_lambda_targets` computes it in O(T) by a backward recursion; a
   test checks it against the original O(T²) formula.
2. The ε of the current training episode (``EpisodeBatch.epsilon``) enters π in the actor loss.
3. Last-action inputs are the *executed* actions (advice can make them differ from the sampled
   ones).

Deviations (each keeps the original's results up to float rounding unless stated)
--------------------------------------------------------------------------------
1. Evaluation is greedy over the available actions (DESIGN §5.5). The original always *sampled*
   at ε = 0 (the ``evaluate``/``maven_z`` positional bug, spec §9.3); ``evaluate(...,
   greedy=False)`` restores it.
2. An executed action that is unavailable (random advice, spec §9.11) gives that step zero actor
   gradient and a finite loss: log π(u) is replaced by 0 there instead of being −∞. The original's
   loss is ±inf/NaN on such steps, though its in-place masking also zeroes their gradient; the mean
   still counts them (same denominator as the original).
3. Everything is seeded: network init through ``seeding.torch_init_seed(seed, "coma")``, sampling
   from the ``rng`` the caller passes. The original seeds nothing (spec §9.14).
4. Speed (same math, different arithmetic order): the networks are tiny, so the update is written in
   numpy with hand-derived gradients instead of torch autograd (≈1,500 torch ops, ≈7 ms per update
   on a 2-core VM; a test checks the gradients against autograd of a port of the original losses).
   The torch modules stay the owners of the weights: each module's parameters are views of one flat
   buffer that the numpy RMSprop (torch's formula) updates in place. The rollout's forward pass runs
   in numpy on a per-episode snapshot of the actor (:meth:`ComaLearner.start_episode`), and
   :meth:`ComaLearner.update` reuses its activations when the batch is the episode just played with
   unchanged weights. Critic inputs are built for all steps at once; TD(λ) is O(T). Callers pin
   ``torch.set_num_threads(1)`` and the BLAS threads to 1 for throughput (the stages and
   ``benchmarks/bench_usar.py`` do); at these matrix sizes the arithmetic is single-threaded anyway.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from eaa_cli.errors import ConfigError, is_int, is_real
from eaa_cli.learners.advice_replay import AdviceReplay
from eaa_cli.learners.coma_nets import (
    Activations,
    ActorGames,
    ComaActor,
    ComaCritic,
    FlatParams,
    RMSprop,
    RolloutWeights,
    actor_backward,
    actor_forward,
    actor_inputs,
    clip_grad_norm_,
    critic_backward,
    critic_forward,
    critic_inputs,
    gru_step,
    policy_gradient,
    rollout_weights,
)
from eaa_cli.learners.policy import (
    SOURCES,
    check_state,
    evaluate,
    greedy_actions,
    importance,
    policy_probs,
    sample_actions,
    source_sums,
)
from eaa_cli.seeding import torch_init_seed

__all__ = [
    "ComaConfig",
    "GUIDED_DEFAULTS",
    "id_document",
    "td_lambda_targets",
    "epsilon_at",
    "policy_probs",
    "importance",
    "greedy_actions",
    "sample_actions",
    "actor_inputs",
    "critic_inputs",
    "ComaActor",
    "ComaCritic",
    "EpisodeBatch",
    "EpisodeRecorder",
    "ComaLearner",
    "run_episode",
    "evaluate",
]

logger = logging.getLogger(__name__)

STATE_FORMAT = "eaa.coma.v1"


# --------------------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ComaConfig:
    """COMA hyperparameters; defaults = the original code's (``common/arguments.py``, spec §2.5)."""

    rnn_hidden_dim: int = 64
    """width of the actor's fc1 and GRU hidden state (original: 64)"""
    critic_dim: int = 128
    """width of the critic's two hidden layers (original: 128)"""
    lr_actor: float = 1e-4
    """RMSprop learning rate of the actor (original: 1e-4)"""
    lr_critic: float = 1e-3
    """RMSprop learning rate of the critic (original: 1e-3)"""
    rmsprop_alpha: float = 0.99
    """RMSprop smoothing constant (torch default, used by the original)"""
    rmsprop_eps: float = 1e-8
    """RMSprop denominator epsilon (torch default, used by the original)"""
    gamma: float = 0.99
    """discount factor γ (original: 0.99)"""
    td_lambda: float = 0.8
    """λ of the critic's TD(λ) targets (original: 0.8)"""
    epsilon_start: float = 0.5
    """exploration ε before the first training episode (original: 0.5)"""
    epsilon_anneal: float = 0.00064
    """ε decrement at the start of each training episode (original: 0.00064)"""
    epsilon_min: float = 0.02
    """ε is decremented only while it is > this (original: 0.02; it settles at 0.01936)"""
    target_update_cycle: int = 200
    """updates between hard target-critic copies (original: 200)"""
    grad_norm_clip: float = 10.0
    """max global gradient norm, per network (original: 10)"""
    guided_imitation: float = 0.0
    """weight λ of an imitation term ``−λ·log π(u)`` on GUIDED steps, those whose executed action
    came from the teacher's advice or the student's internal model (0 = the original: such steps
    enter only the policy gradient). Students of ``eaa advise`` / ``eaa transfer`` use
    ``stages.advise.ADVISED_COMA`` / ``TRANSFER_COMA``."""
    guided_imitation_of: Literal["advice+reuse", "advice"] = "advice+reuse"
    """which guided steps the imitation term covers: advice and internal-model reuse, or fresh
    teacher advice only (reused steps then get only the policy gradient)"""
    guided_imitation_until: Literal["always", "greedy"] = "always"
    """where the imitation term applies: on every guided step, or only on those whose action is
    not yet the network's greedy choice (a large-margin rule as in DQfD: once the network agrees
    with the guidance, the policy gradient alone trains that step)"""
    guided_advantage: Literal["counterfactual", "nonnegative"] = "counterfactual"
    """the policy-gradient weight of guided steps: the counterfactual advantage as for any step
    (the original), or ``max(A, 0)``, so that a critic that over-rates the overridden action
    never pushes the guided action down"""
    advice_replay: int = 0
    """capacity, in episodes, of a buffer of the training episodes that held fresh teacher advice;
    after each update's own gradients the actor also takes an imitation gradient
    ``−advice_replay_weight·mean log π(u)`` on the advised steps of one stored episode (round
    robin, oldest first; the buffer drops its oldest episode when full), so the demonstrations
    keep training the network after the budget is spent (after DQfD's permanent demonstration
    data, Hester et al., AAAI 2018). 0 = no buffer (the original)"""
    advice_replay_weight: float = 1.0
    """weight of the imitation term on replayed advised steps (``advice_replay``)"""

    def __post_init__(self) -> None:
        for name in ("rnn_hidden_dim", "critic_dim", "target_update_cycle"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"'{name}' must be an int >= 1; got {value!r}.")
        for name in ("lr_actor", "lr_critic", "rmsprop_eps", "grad_norm_clip"):
            value = getattr(self, name)
            if not is_real(value) or not value > 0:
                raise ConfigError(f"'{name}' must be a float > 0; got {value!r}.")
        for name in ("rmsprop_alpha", "gamma", "td_lambda", "epsilon_start", "epsilon_min"):
            value = getattr(self, name)
            if not is_real(value) or not 0.0 <= value <= 1.0:
                raise ConfigError(f"'{name}' must be a float in [0, 1]; got {value!r}.")
        if not is_real(self.epsilon_anneal) or not self.epsilon_anneal >= 0:
            raise ConfigError(
                f"'epsilon_anneal' must be a float >= 0; got {self.epsilon_anneal!r}."
            )
        if not is_real(self.guided_imitation) or not self.guided_imitation >= 0:
            raise ConfigError(
                f"'guided_imitation' must be a float >= 0; got {self.guided_imitation!r}."
            )
        if self.guided_imitation_of not in ("advice+reuse", "advice"):
            raise ConfigError(
                f"'guided_imitation_of' must be one of advice+reuse, advice; got "
                f"{self.guided_imitation_of!r}."
            )
        if self.guided_imitation_until not in ("always", "greedy"):
            raise ConfigError(
                f"'guided_imitation_until' must be one of always, greedy; got "
                f"{self.guided_imitation_until!r}."
            )
        if self.guided_advantage not in ("counterfactual", "nonnegative"):
            raise ConfigError(
                f"'guided_advantage' must be one of counterfactual, nonnegative; got "
                f"{self.guided_advantage!r}."
            )
        if not is_int(self.advice_replay) or self.advice_replay < 0:
            raise ConfigError(
                f"'advice_replay' must be an int >= 0 (episodes; 0 = off); got "
                f"{self.advice_replay!r}."
            )
        if not is_real(self.advice_replay_weight) or not self.advice_replay_weight >= 0:
            raise ConfigError(
                f"'advice_replay_weight' must be a float >= 0; got {self.advice_replay_weight!r}."
            )


GUIDED_DEFAULTS: dict[str, Any] = {
    "guided_imitation": 0.0,
    "guided_imitation_of": "advice+reuse",
    "guided_imitation_until": "always",
    "guided_advantage": "counterfactual",
    "advice_replay": 0,
    "advice_replay_weight": 1.0,
}
"""The fields of learning from advice (guided steps, advice replay) at the original's values (the
:class:`ComaConfig` defaults)."""


def id_document(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` (a stage config's ``asdict``) with its ``coma`` section's guided-step fields
    dropped where they have the original's values, so the ids of artefacts trained with the
    original update (teachers) are those of the code before the fields existed."""
    coma = doc.get("coma")
    if isinstance(coma, dict):
        for name, value in GUIDED_DEFAULTS.items():
            if name in coma and coma[name] == value:
                coma.pop(name)
    return doc


# --------------------------------------------------------------------------------------------------
# Pure helpers
# --------------------------------------------------------------------------------------------------


def td_lambda_targets(
    rewards: NDArray[np.floating[Any]],
    q_next: NDArray[np.floating[Any]],
    terminated: NDArray[np.floating[Any]],
    mask: NDArray[np.floating[Any]],
    gamma: float,
    lam: float,
) -> NDArray[np.float64]:
    """TD(λ) critic targets of one episode, equal to the original's λ-return of n-step returns.

    The original (spec §2.4) builds ``G⁰_t = (r_t + γ·q_t·(1 − d_t))·m_t`` and
    ``Gⁿ_t = (r_t + γ·Gⁿ⁻¹_{t+1})·m_t``, then ``y_t = (1 − λ)·Σ_{n=1}^{T−t−1} λⁿ⁻¹·Gⁿ⁻¹_t +
    λ^{T−t−1}·G^{T−t−1}_t``, in O(T²). Expanding gives the recursion used here, in O(T):
    ``y_{T−1} = G⁰_{T−1}`` and ``y_t = m_t·(r_t + γ·((1 − λ)·(1 − d_t)·q_t + λ·y_{t+1}))``.

    Parameters
    ----------
    rewards : (T,) team reward r_t
    q_next : (T, n_agents) target-critic Q at (s_{t+1}, u_{t+1}); row T−1 = truncation bootstrap
    terminated : (T,) 1 where the episode terminated at step t (d_t)
    mask : (T,) 1 for real steps, 0 for padding (m_t)

    Returns
    -------
    (T, n_agents) float64 targets y_t.
    """
    q = np.asarray(q_next, dtype=np.float64)
    assert q.ndim == 2, f"q_next must be (T, n_agents); got shape {q.shape}"
    r = np.asarray(rewards, dtype=np.float64).reshape(-1, 1)
    alive = 1.0 - np.asarray(terminated, dtype=np.float64).reshape(-1, 1)
    m = np.asarray(mask, dtype=np.float64).reshape(-1, 1)
    # y_t = c_t + a_t·y_{t+1}; the last step has no y_T, so its bootstrap weight is 1, not 1 − λ
    c = m * (r + gamma * (1.0 - lam) * alive * q)
    c[-1] = m[-1] * (r[-1] + gamma * alive[-1] * q[-1])
    a = (gamma * lam) * m
    y = np.empty_like(c)
    acc = c[-1]
    y[-1] = acc
    for t in range(q.shape[0] - 2, -1, -1):
        acc = c[t] + a[t] * acc
        y[t] = acc
    return y


def epsilon_at(config: ComaConfig, n_train_episodes: int) -> float:
    """Exploration ε after ``n_train_episodes`` training-episode starts, as the original has it.

    The original decrements ε at the start of each training episode if it is still above
    ``epsilon_min`` (``rollout.py:generate_episode``), in float arithmetic, so the defaults give 0.5
    at 0, ``0.5 − 0.00064·k`` for k ≤ 750 and 0.01936 from 751 on.
    """
    eps = float(config.epsilon_start)
    for _ in range(int(n_train_episodes)):
        if not eps > config.epsilon_min:
            break
        eps = eps - config.epsilon_anneal
    return eps


# --------------------------------------------------------------------------------------------------
# Learner
# --------------------------------------------------------------------------------------------------


@dataclass
class EpisodeBatch:
    """One episode, cut at its last step (T steps; the original's batch after ``max_episode_len``).

    Attributes
    ----------
    obs : (T+1, n_agents, obs_dim) float32 observations before each step and after the last
    states : (T+1, state_dim) float32 global states, aligned with ``obs``
    actions : (T, n_agents) int64 EXECUTED actions (may differ from the sampled ones under advice)
    masks : (T+1, n_agents, n_actions) int8 availability, aligned with ``obs``
    rewards : (T,) float32 team rewards
    terminated : True if the last step terminated the episode (False: truncated at the limit)
    epsilon : ε the episode was collected with; it enters π in the actor loss
    sources : (T, n_agents) int8 who decided each executed action: 0 the learner's own policy,
        1 teacher advice, 2 the student's stored advice (internal model); None = all its own.
        Steps with a source > 0 are GUIDED (``ComaConfig.guided_imitation``, ``guided_advantage``)
    """

    obs: NDArray[np.float32]
    states: NDArray[np.float32]
    actions: NDArray[np.int64]
    masks: NDArray[np.int8]
    rewards: NDArray[np.float32]
    terminated: bool
    epsilon: float
    sources: NDArray[np.int8] | None = None

    @property
    def n_steps(self) -> int:
        """Number of steps T."""
        return int(self.actions.shape[0])


class ComaLearner:
    """A COMA team: shared recurrent actor, centralised critic and its target, two RMSprop steps.

    Acting is per step and recurrent, so that an advising loop can substitute executed actions:
    ``start_episode()``, then each step ``step_logits(obs)`` → choose (``sample_actions``,
    ``greedy_actions`` or a teacher) → ``record_actions(executed)``; :meth:`act` does the three for
    the learner's own choice. After the episode, :meth:`update` takes its :class:`EpisodeBatch`.

    The torch modules ``actor``, ``critic`` and ``target_critic`` always hold the current weights
    (the update writes into them in place). Change weights only through this class (``update``,
    ``load_state_dict``, ``load_policy_state_dict``): :meth:`update` reuses the activations of the
    episode's own forward pass when the weights, observations and actions are unchanged.

    Parameters
    ----------
    config : hyperparameters
    obs_dim, state_dim, n_actions, n_agents : env sizes (USAR 4-room: 16, 56, 6, 2)
    seed : seeds the network initialisation (``torch_init_seed(seed, "coma")``)
    """

    recurrent = True
    """the actor's GRU state follows every step (a teacher must observe each one)"""

    def __init__(
        self,
        config: ComaConfig,
        *,
        obs_dim: int,
        state_dim: int,
        n_actions: int,
        n_agents: int = 2,
        seed: int,
    ) -> None:
        for name, value in (
            ("obs_dim", obs_dim),
            ("state_dim", state_dim),
            ("n_actions", n_actions),
            ("n_agents", n_agents),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(f"'{name}' must be an int >= 1; got {value!r}.")
        self.config = config
        self.obs_dim, self.state_dim = int(obs_dim), int(state_dim)
        self.n_actions, self.n_agents = int(n_actions), int(n_agents)
        self.actor_input_dim = self.obs_dim + self.n_actions + self.n_agents
        self.critic_input_dim = (
            self.state_dim + self.obs_dim + 2 * self.n_agents * self.n_actions + self.n_agents
        )
        with torch_init_seed(seed, "coma"):
            self.actor = ComaActor(self.actor_input_dim, self.n_actions, config.rnn_hidden_dim)
            self.critic = ComaCritic(self.critic_input_dim, self.n_actions, config.critic_dim)
        self.target_critic = copy.deepcopy(self.critic)
        for module in (self.actor, self.critic, self.target_critic):
            module.requires_grad_(False)  # gradients are computed by hand (see the numpy section)
        self._actor = FlatParams(self.actor)
        self._critic = FlatParams(self.critic)
        self._target = FlatParams(self.target_critic)
        rms = {"alpha": config.rmsprop_alpha, "eps": config.rmsprop_eps}
        self.actor_optimizer = RMSprop(self._actor, lr=config.lr_actor, **rms)
        self.critic_optimizer = RMSprop(self._critic, lr=config.lr_critic, **rms)
        self.train_step = 0
        """number of completed :meth:`update` calls"""
        self.n_train_episodes = 0
        """number of :meth:`begin_training_episode` calls (drives ε)"""
        self._epsilon = float(config.epsilon_start)
        self._version = 0  # bumped on every actor weight change; invalidates the rollout trace
        self._weights: RolloutWeights | None = None  # set by start_episode()
        self._trace: list[Activations] = []
        self._trace_actions: list[NDArray[np.int64]] = []
        self._trace_version = -1
        self._replay = AdviceReplay(config.advice_replay)
        self._replay_grad_flat = np.zeros_like(self._actor.grad_flat)
        self._replay_grads = self._actor.views(self._replay_grad_flat)

    # --- exploration schedule -------------------------------------------------------------------

    @property
    def epsilon(self) -> float:
        """Current exploration ε (the one a training episode started now would use)."""
        return self._epsilon

    def begin_training_episode(self) -> float:
        """Anneal ε as the original does at each training episode's start; returns the new ε."""
        if self._epsilon > self.config.epsilon_min:
            self._epsilon = self._epsilon - self.config.epsilon_anneal
        self.n_train_episodes += 1
        return self._epsilon

    def resume_schedule(self, n_train_episodes: int) -> None:
        """Put the ε schedule where it is after ``n_train_episodes`` training episodes (a student
        that continues training elsewhere)."""
        self.n_train_episodes = int(n_train_episodes)
        self._epsilon = epsilon_at(self.config, n_train_episodes)

    # --- acting (numpy forward pass, one step at a time) -----------------------------------------

    def online_recorder(self, limit: int) -> EpisodeRecorder:
        """What an advised student's episode is recorded with (one per episode, at its ε)."""
        return EpisodeRecorder(self, limit)

    def start_episode(self) -> None:
        """Reset the recurrent state (zero hidden, no last action); snapshot the actor weights."""
        n, h = self.n_agents, self.config.rnn_hidden_dim
        self._weights = self._rollout_weights()
        self._xh = np.zeros((n, 2 * h), dtype=np.float32)  # [relu(fc1 input) | hidden state]
        self._agent_idx = np.arange(n)
        self._last_idx = np.full(n, self.n_actions, dtype=np.int64)
        self._trace, self._trace_actions, self._trace_version = [], [], self._version

    def start_games(self, n_games: int) -> ActorGames:
        """The actor over ``n_games`` episodes stepped together (greedy evaluation), on a snapshot
        of the current weights; the learner's own episode state is left as it is."""
        return ActorGames(
            self._rollout_weights(),
            n_games=int(n_games),
            n_agents=self.n_agents,
            n_actions=self.n_actions,
        )

    def _rollout_weights(self) -> RolloutWeights:
        return rollout_weights(
            self._actor.params,
            obs_dim=self.obs_dim,
            n_actions=self.n_actions,
            hidden=self.config.rnn_hidden_dim,
        )

    def step_logits(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """Actor logits for this step, ``(n_agents, obs_dim) -> (n_agents, n_actions)``.

        Advances the hidden state. The last-action input is what the previous :meth:`record_actions`
        got (zeros at the first step).
        """
        w = self._weights
        assert w is not None, "call start_episode() before step_logits()"
        obs32 = np.array(obs, dtype=np.float32)
        x, g, rz, n, h_new, logits = gru_step(w, self._xh, self._agent_idx, self._last_idx, obs32)
        self._trace.append((obs32, x, g, rz, n, h_new))
        return logits

    def record_actions(self, actions: NDArray[np.int64]) -> None:
        """Record this step's EXECUTED actions; the next :meth:`step_logits` takes them as input."""
        a = np.array(actions, dtype=np.int64)
        assert a.shape == (self.n_agents,), f"need one action per agent; got {a!r}"
        assert 0 <= a.min() and a.max() < self.n_actions, f"actions out of range: {a}"
        self._last_idx = a
        self._trace_actions.append(a)

    sample_actions = staticmethod(sample_actions)
    greedy_actions = staticmethod(greedy_actions)

    def act(
        self,
        obs: NDArray[np.float32],
        masks: NDArray[np.int8],
        *,
        explore: bool,
        rng: np.random.Generator | None = None,
    ) -> NDArray[np.int64]:
        """The learner's own actions, sampled at the current ε (``explore``) or greedy; recorded."""
        logits = self.step_logits(obs)
        if explore:
            if rng is None:
                raise ValueError("act(explore=True) needs an rng")
            actions = sample_actions(logits, masks, self._epsilon, rng)
        else:
            actions = greedy_actions(logits, masks)
        self.record_actions(actions)
        return actions

    def importance(
        self, obs_logits: NDArray[np.float32], masks: NDArray[np.int8]
    ) -> NDArray[np.float64]:
        """I(s) per agent from this step's :meth:`step_logits`; see :func:`importance`."""
        return importance(obs_logits, masks)

    # --- learning ----------------------------------------------------------------------------

    def _actor_activations(
        self, batch: EpisodeBatch, inputs: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], Activations]:
        """The actor's forward pass over ``batch``, reusing the rollout's own when it matches.

        The per-step forward of the episode (:meth:`step_logits`) already computed every activation
        the backward pass needs. It is reused only if the weights have not changed since
        :meth:`start_episode` and it saw exactly the batch's observations and executed actions, one
        :meth:`step_logits` and one :meth:`record_actions` per step. Otherwise (a batch built
        elsewhere, a second update...) the forward pass is recomputed.
        """
        n_steps, n_agents, h = batch.n_steps, self.n_agents, self.config.rnn_hidden_dim
        trace, acts = self._trace, self._trace_actions
        self._trace, self._trace_actions = [], []
        if (
            self._trace_version != self._version
            or len(trace) != n_steps
            or len(acts) != n_steps
            or not np.array_equal(np.stack(acts), batch.actions)
            or not np.array_equal(np.stack([s[0] for s in trace]), batch.obs[:n_steps])
        ):
            return actor_forward(self._actor.params, inputs)
        hs = np.zeros((n_steps + 1, n_agents, h), dtype=np.float32)
        hs[1:] = np.stack([s[5] for s in trace])
        x = np.stack([s[1] for s in trace]).reshape(n_steps * n_agents, h)
        rz = np.stack([s[3] for s in trace])
        new = np.stack([s[4] for s in trace])
        gh_new = np.stack([s[2][:, 3 * h :] for s in trace])
        w2, b2 = self._actor.params[6:]
        logits = (hs[1:].reshape(n_steps * n_agents, h) @ w2.T + b2).reshape(n_steps, n_agents, -1)
        return logits, (inputs, x, hs, rz, new, gh_new)

    def _compute_gradients(self, batch: EpisodeBatch) -> dict[str, float]:
        """Both losses at the current weights; their gradients go into the gradient buffers."""
        cfg = self.config
        n_steps, n_agents, n_actions = batch.n_steps, self.n_agents, self.n_actions
        assert n_steps >= 1, "an episode batch needs at least one step"
        n_rows = n_steps * n_agents
        rows = np.arange(n_rows)
        actions = np.asarray(batch.actions, dtype=np.int64)
        u = actions.reshape(n_rows)
        # One episode cut at its end: every step is real (the original's padding mask is all ones).
        step_mask = np.ones(n_steps)
        terminated = np.zeros(n_steps)
        terminated[-1] = float(batch.terminated)

        # --- critic: regress Q(s_t, u_t) on TD(λ) targets from the target critic
        x = critic_inputs(batch.states, batch.obs, actions, n_actions)
        q, cache = critic_forward(self._critic.params, x[:n_steps].reshape(n_rows, -1))
        q_next_all, _ = critic_forward(self._target.params, x[1:].reshape(n_rows, -1))
        # u_{t+1}, padded with action 0 after the last step (spec §9.13: the truncation bootstrap)
        u_next = np.zeros_like(actions)
        u_next[:-1] = actions[1:]
        q_next = q_next_all[rows, u_next.reshape(n_rows)].reshape(n_steps, n_agents)
        targets = td_lambda_targets(
            batch.rewards, q_next, terminated, step_mask, cfg.gamma, cfg.td_lambda
        )
        q_taken = q[rows, u]
        td_error = targets.reshape(n_rows).astype(np.float32) - q_taken
        d_q = np.zeros_like(q)
        d_q[rows, u] = (-2.0 / n_rows) * td_error
        critic_backward(self._critic.params, cache, d_q, self._critic.grads)

        # --- actor: counterfactual advantage with the pre-update Q
        logits, actor_cache = self._actor_activations(
            batch, actor_inputs(batch.obs, actions, n_actions)
        )
        avail = np.asarray(batch.masks[:n_steps]).reshape(n_rows, n_actions) > 0
        sources = (
            np.zeros(n_rows, dtype=np.int64)
            if batch.sources is None
            else np.asarray(batch.sources, dtype=np.int64).reshape(n_rows)
        )
        flat_logits = logits.reshape(n_rows, n_actions)
        actor_loss, d_logits, parts = policy_gradient(
            flat_logits,
            avail,
            u,
            q,
            batch.epsilon,
            sources > 0,
            imitation=cfg.guided_imitation,
            imitate=(
                sources == SOURCES.index("advice")
                if cfg.guided_imitation_of == "advice"
                else sources > 0
            ),
            imitate_until_greedy=cfg.guided_imitation_until == "greedy",
            nonnegative=cfg.guided_advantage == "nonnegative",
        )
        actor_backward(
            self._actor.params,
            actor_cache,
            d_logits.reshape(n_steps, n_agents, n_actions),
            self._actor.grads,
        )
        return {
            "critic_loss": float(np.mean(td_error * td_error)),
            "actor_loss": actor_loss,
            "q_taken_mean": float(q_taken.mean()),
            **source_sums(
                sources,
                advantage=parts["advantage"],
                weight=parts["weight"],
                # |w|·(1 − π(u)): the size of the row's gradient on its logits (up to the ε-mix)
                grad=np.abs(parts["weight"]) * (1.0 - parts["pi_taken"]),
                pi_taken=parts["pi_taken"],
                agree=parts["agree"],
                td_sq=td_error * td_error,
            ),
        }

    def _replay_advice(self, batch: EpisodeBatch) -> dict[str, float]:
        """``advice_replay``: add to the actor's gradient the imitation gradient of the advised
        steps of the replay's next episode, then keep ``batch`` if it holds fresh advice. Returns
        ``replay/rows`` (advised steps replayed) and ``replay/agree`` (how many of them have the
        network's greedy action before this update)."""
        stats = {"replay/rows": 0.0, "replay/agree": 0.0}
        demo = self._replay.next()
        if demo is not None:
            n_steps, n_agents, n_actions = demo.actions.shape[0], self.n_agents, self.n_actions
            n_rows = n_steps * n_agents
            logits, cache = actor_forward(
                self._actor.params, actor_inputs(demo.obs, demo.actions, n_actions)
            )
            advised = demo.advised.reshape(n_rows)
            _, d_logits, parts = policy_gradient(
                logits.reshape(n_rows, n_actions),
                demo.masks.reshape(n_rows, n_actions) > 0,
                demo.actions.reshape(n_rows),
                np.zeros((n_rows, n_actions), dtype=np.float32),
                0.0,  # the network's own softmax, no ε-mix
                advised,
                imitation=self.config.advice_replay_weight,
            )
            actor_backward(
                self._actor.params,
                cache,
                d_logits.reshape(n_steps, n_agents, n_actions),
                self._replay_grads,
            )
            self._actor.grad_flat += self._replay_grad_flat
            stats["replay/rows"] = float(advised.sum())
            stats["replay/agree"] = float(parts["agree"][advised].sum())
        if batch.sources is not None:
            advised_steps = np.asarray(batch.sources) == SOURCES.index("advice")
            if advised_steps.any():
                self._replay.add(batch.obs, batch.actions, batch.masks, advised_steps)
        return stats

    def update(self, batch: EpisodeBatch) -> dict[str, float]:
        """One COMA update on one episode: a critic step, then an actor step with the pre-update Q.

        Returns
        -------
        ``critic_loss``, ``actor_loss``, ``critic_grad_norm`` and ``actor_grad_norm`` (before
        clipping), ``q_taken_mean`` and ``target_updated`` (1.0 when the target critic was copied).
        """
        cfg = self.config
        stats = self._compute_gradients(batch)
        if cfg.advice_replay > 0:
            stats.update(self._replay_advice(batch))
        # The actor's gradient only depends on the pre-update critic, so both steps can follow.
        critic_norm = clip_grad_norm_(self._critic.grad_flat, cfg.grad_norm_clip)
        self.critic_optimizer.step()
        target_updated = self.train_step > 0 and self.train_step % cfg.target_update_cycle == 0
        if target_updated:
            np.copyto(self._target.flat, self._critic.flat)
        actor_norm = clip_grad_norm_(self._actor.grad_flat, cfg.grad_norm_clip)
        self.actor_optimizer.step()
        self._version += 1
        self.train_step += 1
        return {
            **stats,
            "critic_grad_norm": critic_norm,
            "actor_grad_norm": actor_norm,
            "target_updated": float(target_updated),
        }

    # --- persistence -------------------------------------------------------------------------

    def _dims(self) -> dict[str, int]:
        return {
            "obs_dim": self.obs_dim,
            "state_dim": self.state_dim,
            "n_actions": self.n_actions,
            "n_agents": self.n_agents,
        }

    def state_dict(self) -> dict[str, Any]:
        """A copy of everything needed to resume bit-exactly.

        Weights, target critic, both optimiser states and the counters. Contains only tensors and
        plain Python values, so it can be saved with ``torch.save`` and read back with
        ``torch.load(..., weights_only=True)``. The caller's ``rng`` state is not part of it.
        """

        def weights(module: nn.Module) -> dict[str, torch.Tensor]:
            return {k: v.clone() for k, v in module.state_dict().items()}

        return {
            "format": STATE_FORMAT,
            "config": asdict(self.config),
            "dims": self._dims(),
            "actor": weights(self.actor),
            "critic": weights(self.critic),
            "target_critic": weights(self.target_critic),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "train_step": self.train_step,
            "n_train_episodes": self.n_train_episodes,
            "epsilon": self._epsilon,
            **(
                {"advice_replay": self._replay.state_dict()}
                if self.config.advice_replay > 0
                else {}
            ),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` of a learner with the same config and sizes.

        Raises
        ------
        ConfigError : the state was saved with other sizes or another config.
        """
        check_state(state, self, learner="COMA", state_format=STATE_FORMAT)
        # load_state_dict copies in place, so the flat buffers and their numpy views stay valid
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.target_critic.load_state_dict(state["target_critic"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.train_step = int(state["train_step"])
        self.n_train_episodes = int(state["n_train_episodes"])
        self._epsilon = float(state["epsilon"])
        self._replay = AdviceReplay(self.config.advice_replay)
        if "advice_replay" in state:
            self._replay.load_state_dict(state["advice_replay"])
        self._version += 1
        self._weights = None

    def __getstate__(self) -> dict[str, Any]:
        # The numpy views of the flat buffers would not survive pickling or deepcopy as views, so a
        # copy is rebuilt from the state dict (an episode in progress is not carried over).
        return self.state_dict()

    def __setstate__(self, state: dict[str, Any]) -> None:
        type(self).__init__(self, ComaConfig(**state["config"]), **state["dims"], seed=0)
        self.load_state_dict(state)

    def policy_state_dict(self) -> dict[str, dict[str, torch.Tensor]]:
        """``{"actor": ..., "critic": ...}`` state dicts (copies) for teacher artefacts."""
        return {
            "actor": {k: v.clone() for k, v in self.actor.state_dict().items()},
            "critic": {k: v.clone() for k, v in self.critic.state_dict().items()},
        }

    def load_policy_state_dict(self, state: dict[str, dict[str, torch.Tensor]]) -> None:
        """Load actor and critic weights (strict); the target critic is set to the critic"""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        np.copyto(self._target.flat, self._critic.flat)
        self._version += 1
        self._weights = None

    @classmethod
    def from_legacy(
        cls,
        rnn_params: dict[str, torch.Tensor],
        critic_params: dict[str, torch.Tensor],
        *,
        obs_dim: int,
        state_dim: int,
        n_actions: int,
    ) -> ComaLearner:
        """A learner with the original release's weights (``rnn_params.pkl``, ``critic_params.pkl``)

        The state dicts load strictly and unchanged; a shape mismatch raises torch's
        ``RuntimeError``. Load the files with ``torch.load(path, weights_only=True,
        map_location="cpu")``.
        """
        learner = cls(
            ComaConfig(), obs_dim=obs_dim, state_dim=state_dim, n_actions=n_actions, seed=0
        )
        learner.load_policy_state_dict({"actor": rnn_params, "critic": critic_params})
        return learner


# --------------------------------------------------------------------------------------------------
# Rollout
# --------------------------------------------------------------------------------------------------


class EpisodeRecorder:
    """Preallocated buffers of one episode (CleanRL-style), turned into an :class:`EpisodeBatch`.

    Every rollout that trains a :class:`ComaLearner` records through one of these, so the batch
    layout (obs, state, masks at t = 0..T; executed actions, rewards at t < T) lives here once.
    """

    def __init__(self, learner: ComaLearner, limit: int) -> None:
        self.epsilon = float(learner.epsilon)
        """the ε of the episode (read when the recorder is made, after the annealing)"""
        n, n_actions = learner.n_agents, learner.n_actions
        self.b_obs = np.zeros((limit + 1, n, learner.obs_dim), dtype=np.float32)
        self.b_states = np.zeros((limit + 1, learner.state_dim), dtype=np.float32)
        self.b_masks = np.zeros((limit + 1, n, n_actions), dtype=np.int8)
        self.b_actions = np.zeros((limit, n), dtype=np.int64)
        self.b_sources = np.zeros((limit, n), dtype=np.int8)
        self.b_rewards = np.zeros(limit, dtype=np.float32)
        self.t = 0
        self.episode_return = 0.0

    def start(
        self,
        obs: NDArray[np.number[Any]],
        masks: NDArray[np.integer[Any]],
        state: NDArray[np.number[Any]],
    ) -> None:
        """Record the reset observation."""
        self.b_obs[0], self.b_masks[0], self.b_states[0] = obs, masks, state

    def propose(
        self,
        logits: NDArray[np.floating[Any]],
        masks: NDArray[np.integer[Any]],
        rng: np.random.Generator,
    ) -> NDArray[np.int64]:
        """The learner's own actions for this step: sampled from π at the episode's ε."""
        return sample_actions(logits, masks, self.epsilon, rng)

    def step(
        self,
        actions: NDArray[np.integer[Any]],
        reward: float,
        obs: NDArray[np.number[Any]],
        masks: NDArray[np.integer[Any]],
        state: NDArray[np.number[Any]],
        *,
        sources: NDArray[np.integer[Any]] | None = None,
        **_: Any,
    ) -> None:
        """Record the executed ``actions``, their ``reward`` and the next observation.

        ``sources`` says who decided each action (:attr:`EpisodeBatch.sources`; None = the
        learner). Other keywords of the online-recorder protocol (``proposal``, ``terminated``,
        ...) are accepted and ignored: COMA learns from the executed actions of whole episodes.
        """
        t = self.t
        self.b_actions[t], self.b_rewards[t] = actions, reward
        if sources is not None:
            self.b_sources[t] = sources
        self.t = t = t + 1
        self.b_obs[t], self.b_masks[t], self.b_states[t] = obs, masks, state
        self.episode_return += reward

    def finish(self, *, terminated: bool) -> tuple[EpisodeBatch, dict[str, float]]:
        """End of the episode: its batch (the caller runs the update) and no statistics yet."""
        return self.batch(terminated=terminated, epsilon=self.epsilon), {}

    def batch(self, *, terminated: bool, epsilon: float) -> EpisodeBatch:
        """The recorded episode, cut at its last step."""
        t = self.t
        return EpisodeBatch(
            obs=self.b_obs[: t + 1],
            states=self.b_states[: t + 1],
            actions=self.b_actions[:t],
            masks=self.b_masks[: t + 1],
            rewards=self.b_rewards[:t],
            terminated=bool(terminated),
            epsilon=float(epsilon),
            sources=self.b_sources[:t] if self.b_sources[:t].any() else None,
        )


def _rollout(
    env: Any,
    learner: ComaLearner,
    seed: int,
    rng: np.random.Generator | None,
    epsilon: float | None,
) -> tuple[EpisodeBatch, float]:
    """One episode through the env's array fast path; ``epsilon=None`` acts greedily."""
    limit = int(env.config.episode_limit)
    rec = EpisodeRecorder(learner, limit)
    obs, masks = env.reset_arrays(seed)
    rec.start(obs, masks, env.state())
    learner.start_episode()
    terminated = False
    while rec.t < limit:
        logits = learner.step_logits(obs)
        if epsilon is None:
            actions = greedy_actions(logits, masks)
        else:
            assert rng is not None, "sampling actions needs an rng"
            actions = sample_actions(logits, masks, epsilon, rng)
        learner.record_actions(actions)
        obs, masks, reward, terminated, truncated, _ = env.step_arrays(actions)
        rec.step(actions, reward, obs, masks, env.state())
        if terminated or truncated:
            break
    batch = rec.batch(terminated=terminated, epsilon=0.0 if epsilon is None else epsilon)
    return batch, float(rec.episode_return)


def run_episode(
    env: Any,
    learner: ComaLearner,
    *,
    seed: int,
    rng: np.random.Generator | None,
    explore: bool,
) -> tuple[EpisodeBatch, float]:
    """Play one episode with the learner's own policy; returns its batch and its return.

    ``explore=True`` samples from π at the learner's current ε (call
    :meth:`ComaLearner.begin_training_episode` first to anneal it, as the original does at the start
    of every training episode); ``explore=False`` acts greedily. ``seed`` seeds the env's reset,
    ``rng`` the action sampling (None: only with ``explore=False``). ``env`` needs the fast path
    ``reset_arrays``/``step_arrays``/``state`` and ``config.episode_limit``.
    """
    return _rollout(env, learner, seed, rng, learner.epsilon if explore else None)
