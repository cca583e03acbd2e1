"""SARSA(0) with CMAC tile coding: the HFO offense learner of the EAA authors (LARG's SarsaAgent).

Paper: G. A. Rummery and M. Niranjan, "On-line Q-learning using connectionist systems", 1994
(SARSA); R. S. Sutton, "Generalization in reinforcement learning: successful examples using sparse
coarse coding", NIPS 1996 (CMAC tile coding, ``tiles2``). Reference implementation: the EAA release
(``sophieyueguo/explainable_action_advising@a933b8c``: ``HFO/example/sarsa_offense/
high_level_sarsa_agent*.py`` on LARG's C++ ``SarsaAgent`` / ``CMAC`` through ``py_wrapper.py``),
described in ``spec/pacman_hfo_original.md`` §2.5-§2.8 (cited S§x). The module reads top to
bottom: config → pure helpers (quantisation, tiles, hashing, ε-greedy) → tile coder → learner →
online recorder → episode loop, CleanRL-style.

Model (S§2.7)
-------------
Each offense player is an independent SARSA agent with its own weights. The input is the 8
"purged" HFO features (raw indices 6-13, S§2.4). Every feature v and action a has its own 1-D tile
coding with ``n_tilings`` = 32 tilings of width ``resolution`` = 0.1 (tiling j offset by j/32 of a
tile), with no conjunctions across features, so Q is additive::

    Q(s, a) = Σ_{v=0..7} Σ_{j=0..31} w[tile(v, a, j, k_j(s_v))]
    k_j(x) = ⌊(q − j) / 32⌋,  q = ⌊32 · s_v / 0.1⌋        (Sutton's ``tiles``, one float)

that is 256 active tiles per (s, a).

Decision epochs and the update (S§2.6)
--------------------------------------
An agent decides only in cycles where it can kick (its mask allows more than one action); the env
sends MOVE otherwise, and those cycles are invisible to the learner (a semi-MDP). At each decision
epoch t, after choosing a_t, the previous decision's pair is updated::

    δ = r + γ·Q(s_t, a_t) − Q(s_{t−1}, a_{t−1}),    w[tiles(s_{t−1}, a_{t−1})] += (α / 256)·δ

with r = the reward received since that decision (HFO: 0), and at the end of the episode the last
pair is updated with δ = R − Q(s_last, a_last), R ∈ {+1, −1, 0}. An episode in which an agent never
had the ball updates nothing. The C++ agent lags one call behind (it stores (s, a, r) and applies
the update at the next call), which gives exactly these updates in the same order. λ = 0: the
replacing traces are cleared after every update, so only the 256 tiles of the updated pair move; a
tile listed twice (a hash collision) moves once, as with replacing traces.

Acting: ε-greedy with ε = 0.01 over the available actions; greedy ties (values within 1e-4 of the
running best) are broken uniformly at random by reservoir selection, as ``SarsaAgent::argmaxQ``.
The importance of a state is I(s) = max_a Q(s, a) − min_a Q(s, a) over the available actions
(S§2.8; :func:`eaa_cli.learners.policy.importance` on the Q-values).

Weight table
------------
The original hashes each tile (coordinate, tiling, action, feature) into 2^20 weights through a
collision table in safe mode, which behaves like a dict: a distinct weight per distinct tile.
``memory_size=None`` (default) does exactly that without hashing: features are clamped to
[``feature_low``, ``feature_high``] = [−1, 1] (HFO already clamps them there) and every tile has its
own slot (8 · 32 · 22 tiles · n_actions weights per agent). ``memory_size=2**20`` hashes the tiles
instead, with a fixed 64-bit integer mix (the same index in every process and on every machine;
Python's built-in string hash is never used) and no collision resolution: the original with safe
mode off (with 2^20 slots the 1,280 tiles of one state already share a slot now and then).

Deviations
----------
1. The table (above). Out-of-range features are clamped with ``memory_size=None``; HFO features
   never leave [−1, 1] under ``--fullstate`` (the invalid −2 cannot occur), so this changes nothing
   there. ``memory_size=2**20`` uses no clamping.
2. OUT_OF_TIME by the frame limit is a truncation in the env; like the original, the learner ends
   the episode with R = 0 and does not bootstrap.
3. All randomness comes from the ``rng`` the caller passes (``drand48`` / ``rand`` in the original);
   the weights start at ``initial_weight`` = 0 (S§2.7: the original's initial weight files are
   absent and probably zero).
4. The learner sees every cycle of both agents at once (the original ran one process per agent);
   its Q-values for MOVE and NOOP exist but are never trained (they are only ever the single
   available action).

Speed on the busy 2-core reference machine (``benchmarks/bench_sarsa.py``): ``step_logits`` for
the 2 agents ≈ 20-30 µs, one update ≈ 30-50 µs, against ≈ 200 µs for one simulator cycle.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from eaa_cli.errors import ConfigError, check_int, is_int, is_real
from eaa_cli.learners.policy import check_state, greedy_actions, importance

__all__ = [
    "HFO_SARSA_FEATURES",
    "SarsaConfig",
    "quantize",
    "tile_coordinates",
    "hash_tiles",
    "epsilon_greedy",
    "TileCoder",
    "Transition",
    "SarsaLearner",
    "SarsaGames",
    "SarsaRecorder",
    "SarsaEpisode",
    "run_episode",
]

logger = logging.getLogger(__name__)

STATE_FORMAT = "eaa.sarsa.v1"
MAX_LOOKUP = 50_000_000  # ints in the collision-free table's row lookup (400 MB); HFO: 164,096
HFO_SARSA_FEATURES = (6, 7, 8, 9, 10, 11, 12, 13)
"""Raw HFO feature indices the original keeps (``purge_features``, S§2.4): goal distance, goal
angle, goal opening, nearest-opponent distance, teammate's goal opening, teammate's nearest
opponent distance, pass opening, teammate x."""


# --------------------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class SarsaConfig:
    """SARSA / CMAC settings; defaults = the original HFO agents (S§2.6, S§2.7)."""

    feature_indices: tuple[int, ...] = HFO_SARSA_FEATURES
    """observation indices the learner reads, in order (HFO: raw 6-13, the "purged" 8 features,
    S§2.4); each gets its own tile codings"""
    n_tilings: int = 32
    """tilings per feature and action (``TILINGS_PER_GROUP`` 32), so 32 · 8 = 256 active tiles"""
    resolution: float = 0.1
    """tile width in feature units (``--resolution`` 0.1); tiling j is offset by j/32 of it"""
    feature_low: float = -1.0
    """lower end of the feature range of the collision-free table (the original's unused
    ``Min`` = −1); smaller values are clamped to it (``memory_size=None`` only)"""
    feature_high: float = 1.0
    """upper end of that range (``Min + Range`` = 1); larger values are clamped to it"""
    memory_size: int | None = None
    """None = one weight per distinct tile, collision-free (what the original's safe-mode
    collision table gives); an int = hash the tiles into that many weights, no collision
    resolution (the original's table size is 2**20, safe mode off)"""
    alpha: float = 0.1
    """learning rate α (``--learnRate`` 0.1); each active tile moves by α / 256 · δ"""
    gamma: float = 1.0
    """discount per decision epoch γ (the original: 1, a semi-MDP over the kickable cycles)"""
    epsilon: float = 0.01
    """exploration rate of ε-greedy acting (the original: 0.01, students and teachers alike)"""
    tie_tolerance: float = 1e-4
    """greedy ties: values within this of the running best are ties, broken uniformly at random
    (``SarsaAgent::argmaxQ``, EPS 1e-4)"""
    initial_weight: float = 0.0
    """every weight's starting value (the original loads initial files, probably zeros, S§2.7)"""

    def __post_init__(self) -> None:
        idx = self.feature_indices
        if isinstance(idx, list):  # read back from JSON
            idx = tuple(idx)
            object.__setattr__(self, "feature_indices", idx)
        if (
            not isinstance(idx, tuple)
            or not idx
            or not all(is_int(i) and i >= 0 for i in idx)
            or len(set(idx)) != len(idx)
        ):
            raise ConfigError(
                f"'feature_indices' must be a non-empty tuple of distinct ints >= 0; got {idx!r}."
            )
        check_int("n_tilings", self.n_tilings)
        for name in ("resolution", "alpha"):
            value = getattr(self, name)
            if not is_real(value) or not value > 0:
                raise ConfigError(f"'{name}' must be a float > 0; got {value!r}.")
        for name in ("feature_low", "feature_high", "initial_weight"):
            value = getattr(self, name)
            if not is_real(value) or not math.isfinite(value):
                raise ConfigError(f"'{name}' must be a finite float; got {value!r}.")
        if not self.feature_high > self.feature_low:
            raise ConfigError(
                f"'feature_high' must be a float > feature_low ({self.feature_low!r}); "
                f"got {self.feature_high!r}."
            )
        check_int("memory_size", self.memory_size, optional=True)
        for name in ("gamma", "epsilon"):
            value = getattr(self, name)
            if not is_real(value) or not 0.0 <= value <= 1.0:
                raise ConfigError(f"'{name}' must be a float in [0, 1]; got {value!r}.")
        if not is_real(self.tie_tolerance) or not self.tie_tolerance >= 0:
            raise ConfigError(f"'tie_tolerance' must be a float >= 0; got {self.tie_tolerance!r}.")
        if self.memory_size is None:
            q_low, q_high = quantize(
                np.array([self.feature_low, self.feature_high]),
                resolution=self.resolution,
                n_tilings=self.n_tilings,
            ).tolist()
            size = self.n_features * (q_high - q_low + 1) * self.n_tilings
            if size > MAX_LOOKUP:
                raise ConfigError(
                    f"the collision-free tile table over [{self.feature_low}, "
                    f"{self.feature_high}] at 'resolution' {self.resolution} needs {size:,} "
                    f"lookup entries (max {MAX_LOOKUP:,}); narrow the feature range or hash the "
                    f"tiles with 'memory_size' (e.g. 2**20)"
                )

    @property
    def n_features(self) -> int:
        """Features the learner reads (8)."""
        return len(self.feature_indices)

    @property
    def n_active(self) -> int:
        """Active tiles per (s, a): features × tilings (256)."""
        return self.n_features * self.n_tilings

    @property
    def step_size(self) -> float:
        """What one unit of TD error moves each active tile by: α / active tiles (0.1 / 256)."""
        return self.alpha / self.n_active


# --------------------------------------------------------------------------------------------------
# Pure helpers
# --------------------------------------------------------------------------------------------------


def quantize(
    values: NDArray[np.floating[Any]], *, resolution: float, n_tilings: int
) -> NDArray[np.int64]:
    """Sutton's quantised state ``q = ⌊n_tilings · x⌋`` of ``x = value / resolution``.

    ``x`` is rounded to float32 first, as the C++ passes it to ``GetTiles`` as a ``float`` (the
    product with a power of two is then exact).
    """
    x = (np.asarray(values, dtype=np.float64) / resolution).astype(np.float32)
    scaled: NDArray[np.floating[Any]] = np.floor(x * np.float32(n_tilings))
    return scaled.astype(np.int64)


def tile_coordinates(q: NDArray[np.int64], n_tilings: int) -> NDArray[np.int64]:
    """The tile of every tiling: ``k_j = ⌊(q − j) / n_tilings⌋``, ``(...) -> (..., n_tilings)``.

    Sutton's ``tiles`` gives tiling j (with ``base = j`` for the single float) the coordinate
    ``j + n_tilings · k_j``: the largest number ≤ q that is ≡ j modulo ``n_tilings``.

    Examples
    --------
    >>> tile_coordinates(np.array([80]), 32)[0, [0, 16, 17, 31]].tolist()
    [2, 2, 1, 1]
    """
    j = np.arange(n_tilings, dtype=np.int64)
    return (np.asarray(q, dtype=np.int64)[..., None] - j) // n_tilings


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def _mix64(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """splitmix64's finaliser (Steele et al. 2014), wrapping modulo 2^64."""
    x = x + _GOLDEN
    x = (x ^ (x >> np.uint64(30))) * _MIX1
    x = (x ^ (x >> np.uint64(27))) * _MIX2
    return x ^ (x >> np.uint64(31))


def hash_tiles(
    coordinate: NDArray[np.integer[Any]],
    tiling: NDArray[np.integer[Any]],
    feature: NDArray[np.integer[Any]],
    action: NDArray[np.integer[Any]],
    memory_size: int,
) -> NDArray[np.int64]:
    """Slot in ``[0, memory_size)`` of each tile key (coordinate, tiling, feature, action).

    The key holds what the original hashes (``coordinates`` = tile coordinate ``j + 32·k``, the
    tiling index j, and the ints a and v); the hash folds the four ints through splitmix64 in
    this order, so a key always gets the same slot, in every process (never Python's built-in
    string hash). The arguments broadcast against each other; the action comes last so that the
    first three folds run once for all actions.
    """
    as_int = [np.asarray(p, dtype=np.int64) for p in (coordinate, tiling, feature, action)]
    with np.errstate(over="ignore"):
        h = np.zeros(np.broadcast_shapes(*(p.shape for p in as_int[:3])), dtype=np.uint64)
        for part in as_int[:3]:
            h = _mix64(h ^ np.ascontiguousarray(part).view(np.uint64))
        h = _mix64(h ^ np.ascontiguousarray(as_int[3]).view(np.uint64))
    return (h % np.uint64(memory_size)).astype(np.int64)


def epsilon_greedy(
    q: NDArray[np.floating[Any]],
    masks: NDArray[np.integer[Any]] | None,
    epsilon: float,
    rng: np.random.Generator,
    *,
    tie_tolerance: float = 1e-4,
) -> NDArray[np.int64]:
    """One ε-greedy action per row over the available actions (``SarsaAgent::selectAction``).

    An agent with a single available action takes it and draws nothing. Otherwise one
    ``rng.random()`` decides exploration (< ε: a uniform available action, one ``rng.integers``);
    else the greedy action by ``argmaxQ``: scan the available actions in order, a value within
    ``tie_tolerance`` of the running best is a tie and replaces it with probability 1/(ties + 1)
    (one ``rng.random()`` per tie), a larger one replaces it and resets the ties.

    Parameters
    ----------
    q : (n_agents, n_actions) Q-values
    masks : (n_agents, n_actions) availability, 1 = available (None = all)
    """
    rows = np.asarray(q, dtype=np.float64).tolist()
    avail_rows = (
        [list(range(len(rows[0])))] * len(rows)
        if masks is None
        else [[a for a, m in enumerate(row) if m > 0] for row in np.asarray(masks).tolist()]
    )
    chosen = []
    for values, avail in zip(rows, avail_rows, strict=True):
        assert avail, "epsilon_greedy: a row has no available action"
        if len(avail) == 1:
            chosen.append(avail[0])
            continue
        if rng.random() < epsilon:
            chosen.append(avail[int(rng.integers(len(avail)))])
            continue
        best = avail[0]
        best_value = values[best]
        n_ties = 0
        for a in avail[1:]:
            value = values[a]
            if abs(value - best_value) < tie_tolerance:
                n_ties += 1
                if rng.random() < 1.0 / (n_ties + 1):
                    best, best_value = a, value
            elif value > best_value:
                best, best_value, n_ties = a, value, 0
        chosen.append(best)
    return np.array(chosen, dtype=np.int64)


# --------------------------------------------------------------------------------------------------
# Tile coder
# --------------------------------------------------------------------------------------------------


class TileCoder:
    """CMAC indices: the weight slot of every active tile of every (features, action).

    With ``memory_size=None`` slot = ``row·A + a`` with tile row ``(v·J + j)·K + k − k_min``
    (J tilings, K tiles per tiling over the clamped feature range, A actions): a perfect hash, so
    each agent's table is a ``(n_rows, A)`` matrix. The rows of every quantised value are
    precomputed (a lookup table of ``n_features × n_q × J`` ints). Otherwise slot =
    :func:`hash_tiles`.

    Parameters
    ----------
    config : the tile settings (``feature_indices``, ``n_tilings``, ``resolution``, range,
        ``memory_size``)
    n_actions : actions with their own tilings
    """

    def __init__(self, config: SarsaConfig, n_actions: int) -> None:
        check_int("n_actions", n_actions)
        self.config = config
        self.n_actions = int(n_actions)
        n_f, n_t = config.n_features, config.n_tilings
        self.hashed = config.memory_size is not None
        v = np.arange(n_f, dtype=np.int64)[:, None]
        j = np.arange(n_t, dtype=np.int64)[None, :]
        self._j = np.broadcast_to(j, (n_f, n_t)).reshape(-1)  # tiling of each active tile
        self._v = np.broadcast_to(v, (n_f, n_t)).reshape(-1)  # feature of each active tile
        self._actions = np.arange(self.n_actions, dtype=np.int64)
        q_low, q_high = quantize(
            np.array([config.feature_low, config.feature_high]),
            resolution=config.resolution,
            n_tilings=n_t,
        ).tolist()
        self.q_low = int(q_low)
        """quantised value of ``feature_low`` (−320 for −1, width 0.1, 32 tilings)"""
        self.k_min = (q_low - (n_t - 1)) // n_t
        """lowest tile coordinate over the clamped range (−11 for [−1, 1])"""
        self.n_tiles = q_high // n_t - self.k_min + 1
        """tiles per tiling over the clamped range (22 for [−1, 1], width 0.1, 32 tilings)"""
        self.n_rows = n_f * n_t * self.n_tiles
        """tile rows of the collision-free table (one weight per action each)"""
        self.n_weights = (
            int(config.memory_size)
            if config.memory_size is not None
            else self.n_rows * self.n_actions
        )
        """weights per agent"""
        self._low = float(config.feature_low)
        self._high = float(config.feature_high)
        if self.hashed:
            return
        # lookup: (v, q − q_low) -> the J tile rows, for every quantised value in the range
        n_q = q_high - q_low + 1
        assert n_f * n_q * n_t <= MAX_LOOKUP, "SarsaConfig checks the lookup size"
        q = np.arange(q_low, q_high + 1, dtype=np.int64)[:, None]
        rows = (v[:, :, None] * n_t + j[:, None, :]) * self.n_tiles  # (F, 1, J)
        rows = rows + tile_coordinates(q, n_t)[None, :, 0, :] - self.k_min  # (F, n_q, J)
        self._lookup = np.ascontiguousarray(rows.reshape(n_f * n_q, n_t))
        self._lookup_offset = np.arange(n_f, dtype=np.int64) * n_q

    def tile_rows(self, features: NDArray[np.number[Any]]) -> NDArray[np.int64]:
        """Collision-free table only: the tile row of each active tile, ``(B, F) -> (B, F·J)``.

        Features are clamped to [``feature_low``, ``feature_high``] first.
        """
        assert not self.hashed, "tile_rows needs memory_size=None"
        cfg = self.config
        x = np.minimum(np.maximum(features, self._low), self._high)
        q = quantize(x, resolution=cfg.resolution, n_tilings=cfg.n_tilings)
        q -= self.q_low
        q += self._lookup_offset
        return self._lookup.take(q, axis=0).reshape(len(q), -1)

    def indices(self, features: NDArray[np.number[Any]]) -> NDArray[np.int64]:
        """Weight slots of the active tiles of every action, ``(B, F) -> (B, A, F·J)``."""
        features = np.asarray(features, dtype=np.float64)
        assert features.ndim == 2 and features.shape[1] == self.config.n_features, (
            f"features must be (B, {self.config.n_features}); got {features.shape}"
        )
        assert np.isfinite(features).all(), "features must be finite"
        if not self.hashed:
            rows = self.tile_rows(features)
            return rows[:, None, :] * self.n_actions + self._actions[:, None]
        cfg = self.config
        assert cfg.memory_size is not None  # self.hashed
        q = quantize(features, resolution=cfg.resolution, n_tilings=cfg.n_tilings)
        k = tile_coordinates(q, cfg.n_tilings).reshape(len(features), -1)  # (B, F·J)
        coordinate = self._j + cfg.n_tilings * k
        return hash_tiles(
            coordinate[:, None, :], self._j, self._v, self._actions[:, None], int(cfg.memory_size)
        )


def _table_q(
    coder: TileCoder,
    weights: NDArray[np.float64],
    features: NDArray[np.float64],
    agents: NDArray[np.int64],
    row_offset: NDArray[np.int64],
    ones: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Q of every row of ``features`` (B, F), all actions, from the table of agent ``agents[b]``
    (B, 1); ``row_offset`` (B, 1) is where that agent's tile rows start, ``ones`` (F·J,) ones."""
    if coder.hashed:
        idx = coder.indices(features)  # (B, A, F·J)
        q: NDArray[np.float64] = weights[agents[:, :, None], idx].sum(axis=-1)
        return q
    rows = coder.tile_rows(features)  # (B, F·J)
    rows += row_offset
    table = weights.reshape(-1, coder.n_actions)  # every agent's tile rows, (rows, A)
    # Σ over the active tiles as a product with ones: ~4x faster than .sum(axis=1) here
    return ones @ table.take(rows, axis=0)


# --------------------------------------------------------------------------------------------------
# Learner
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Transition:
    """One SARSA(0) update of one agent: (s, a, r, s', a'), or (s, a, R) at the episode end."""

    agent_idx: int
    features: NDArray[np.number[Any]]
    """(n_features,) the tile-coded features of s"""
    action: int
    reward: float
    """the reward received between this decision and the next (or the episode end)"""
    next_features: NDArray[np.number[Any]] | None = None
    """(n_features,) the features of s' at the next decision; None = the episode ended"""
    next_action: int | None = None
    """the action executed at s' (None at the end)"""


class SarsaLearner:
    """Independent SARSA(0)/CMAC agents, one weight table each (HFO: offense 7 and 11).

    Acting and importance work on the Q-values :meth:`step_logits` returns; learning happens in
    :meth:`update`, one :class:`Transition` at a time, which the :class:`SarsaRecorder` of an
    episode (:meth:`online_recorder`) builds at the decision epochs.

    Parameters
    ----------
    obs_dim, n_actions : env sizes (HFO: 24, 5; the learner reads ``config.feature_indices``)
    config : settings (default :class:`SarsaConfig`)
    n_agents : independent agents, one observation row each
    seed : kept for the learner protocol; nothing is drawn (the weights start at
        ``config.initial_weight``, acting draws from the caller's ``rng``)
    """

    recurrent = False
    """acting reads the current observation only (a teacher need not see every step)"""

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        config: SarsaConfig | None = None,
        *,
        n_agents: int = 2,
        seed: int,
    ) -> None:
        check_int("obs_dim", obs_dim)
        check_int("n_actions", n_actions)
        check_int("n_agents", n_agents)
        check_int("seed", seed, minimum=0)
        self.config = SarsaConfig() if config is None else config
        if not isinstance(self.config, SarsaConfig):
            raise ConfigError(f"'config' must be a SarsaConfig; got {type(config).__name__}.")
        cfg = self.config
        if max(cfg.feature_indices) >= obs_dim:
            raise ConfigError(
                f"'feature_indices' must index the {obs_dim} observation features; got "
                f"{cfg.feature_indices!r}."
            )
        self.obs_dim, self.n_actions = int(obs_dim), int(n_actions)
        self.n_agents, self.seed = int(n_agents), int(seed)
        self.coder = TileCoder(cfg, self.n_actions)
        self.n_updates = 0
        """number of :meth:`update` calls (all agents)"""
        idx = cfg.feature_indices
        contiguous = list(idx) == list(range(idx[0], idx[0] + len(idx)))
        self._features_idx: slice | NDArray[np.int64] = (
            slice(idx[0], idx[0] + len(idx)) if contiguous else np.array(idx, dtype=np.int64)
        )
        self._agent_rows = np.arange(self.n_agents, dtype=np.int64)[:, None]
        self._ones = np.ones(cfg.n_active, dtype=np.float64)
        self._set_weights(np.full((self.n_agents, self.coder.n_weights), cfg.initial_weight))

    def _set_weights(self, weights: NDArray[np.float64]) -> None:
        self.weights = np.ascontiguousarray(weights, dtype=np.float64)
        """(n_agents, n_weights) float64 tile weights, one table per agent"""
        self._row_offset = self._agent_rows * (self.coder.n_weights // self.n_actions)

    @property
    def epsilon(self) -> float:
        """Exploration rate of the learner's own actions (constant, ``config.epsilon``)."""
        return float(self.config.epsilon)

    # --- values --------------------------------------------------------------------------------

    def features(self, obs: NDArray[np.number[Any]]) -> NDArray[np.float64]:
        """The tile-coded features of each row, ``(B, obs_dim) -> (B, n_features)`` float64."""
        return np.asarray(obs)[..., self._features_idx].astype(np.float64)

    def q_values(self, obs: NDArray[np.number[Any]]) -> NDArray[np.float64]:
        """Q(s, a) of every agent and action, ``(n_agents, obs_dim) -> (n_agents, n_actions)``."""
        obs = np.asarray(obs)
        assert obs.shape == (self.n_agents, self.obs_dim), (
            f"obs must be ({self.n_agents}, {self.obs_dim}); got {obs.shape}"
        )
        return self._q(self.features(obs))

    def _q(self, features: NDArray[np.float64]) -> NDArray[np.float64]:
        """Q of agent b's row of ``features`` (n_agents, F), all actions."""
        return _table_q(
            self.coder, self.weights, features, self._agent_rows, self._row_offset, self._ones
        )

    def _slots(self, features: NDArray[np.number[Any]], actions: list[int]) -> NDArray[np.int64]:
        """Weight slots (in one agent's table) of the active tiles of each (features row,
        action): ``(B, F), B actions -> (B, F·J)``."""
        b = np.arange(len(actions))
        if self.coder.hashed:
            return self.coder.indices(features)[b, actions]
        rows = self.coder.tile_rows(np.asarray(features, dtype=np.float64))
        return rows * self.n_actions + np.asarray(actions, dtype=np.int64)[:, None]

    def q_value(self, agent_idx: int, features: NDArray[np.number[Any]], action: int) -> float:
        """Q(s, a) of one agent for ``features`` (n_features,)."""
        slots = self._slots(np.asarray(features, dtype=np.float64)[None], [int(action)])[0]
        return float(self.weights[agent_idx].take(slots).sum())

    # --- step-policy protocol (learners.policy.StepPolicy) -------------------------------------

    def start_episode(self) -> None:
        """Nothing to reset: the policy is feed-forward."""

    def step_logits(self, obs: NDArray[np.float32]) -> NDArray[np.float64]:
        """This step's scores: the Q-values, ``(n_agents, obs_dim) -> (n_agents, n_actions)``.

        float64 (the original's weights are doubles). An agent that cannot kick has one
        available action (MOVE); its other values are meaningless and masked by the callers.
        """
        return self.q_values(obs)

    def record_actions(self, actions: NDArray[np.int64]) -> None:
        """Nothing to record: the policy does not read its past actions."""

    def start_games(self, n_games: int) -> SarsaGames:
        """The Q-values over ``n_games`` episodes stepped together (greedy evaluation), on a
        snapshot of the current weights."""
        return SarsaGames(self, n_games=int(n_games))

    def act(
        self,
        obs: NDArray[np.float32],
        masks: NDArray[np.int8] | None = None,
        *,
        explore: bool,
        rng: np.random.Generator | None = None,
    ) -> NDArray[np.int64]:
        """Actions ``(n_agents,)``: ε-greedy with reservoir ties (``explore``), else the argmax
        over the available actions (ties to the lowest index)."""
        q = self.q_values(obs)
        if explore:
            if rng is None:
                raise ValueError("act(explore=True) needs an rng")
            return epsilon_greedy(
                q, masks, self.config.epsilon, rng, tie_tolerance=self.config.tie_tolerance
            )
        return greedy_actions(q, masks)

    def importance(
        self, q: NDArray[np.floating[Any]], masks: NDArray[np.int8] | None = None
    ) -> NDArray[np.float64]:
        """I(s) per agent: max − min Q over the available actions (S§2.8; 0 with one action)."""
        return importance(q, masks)

    def online_recorder(self, limit: int) -> SarsaRecorder:
        """What an episode that trains this learner is recorded with (one per episode; it
        updates at the decision epochs and at :meth:`SarsaRecorder.finish`)."""
        return SarsaRecorder(self)

    # --- learning ------------------------------------------------------------------------------

    def update(self, transition: Transition) -> dict[str, float]:
        """One SARSA(0) step: ``δ = r + γ·Q(s', a') − Q(s, a)`` (``r − Q(s, a)`` at the end),
        then every active tile of (s, a) moves by ``α / 256 · δ``.

        Both values are read before the weights change. A slot listed twice in the active tiles
        (a hash collision) moves once: the original's replacing traces.

        Returns
        -------
        ``td_error`` δ, ``q`` = Q(s, a) before the update, ``target``.
        """
        cfg = self.config
        i = int(transition.agent_idx)
        assert 0 <= i < self.n_agents, f"agent_idx {i} out of range"
        w = self.weights[i]
        terminal = transition.next_features is None
        if transition.next_features is None:
            slots = self._slots(np.asarray(transition.features)[None], [int(transition.action)])
        else:
            assert transition.next_action is not None, "a non-terminal transition needs a'"
            slots = self._slots(
                np.stack([transition.features, transition.next_features]),
                [int(transition.action), int(transition.next_action)],
            )
        q = float(w.take(slots[0]).sum())
        target = float(transition.reward)
        if not terminal:
            target += cfg.gamma * float(w.take(slots[1]).sum())
        delta = target - q
        w[slots[0]] += cfg.step_size * delta
        self.n_updates += 1
        return {"td_error": delta, "q": q, "target": target}

    # --- persistence -------------------------------------------------------------------------

    def _dims(self) -> dict[str, int]:
        return {"obs_dim": self.obs_dim, "n_actions": self.n_actions, "n_agents": self.n_agents}

    def state_dict(self) -> dict[str, Any]:
        """A copy of everything needed to resume bit-exactly: the weights and the counter.

        Only tensors and plain values (``torch.save``, ``torch.load(..., weights_only=True)``).
        The caller's ``rng`` is not part of it.
        """
        return {
            "format": STATE_FORMAT,
            "config": asdict(self.config),
            "dims": self._dims(),
            "seed": self.seed,
            "weights": torch.from_numpy(self.weights.copy()),
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` of a learner with the same config and sizes.

        Raises
        ------
        ConfigError : the state is not a SARSA state, or was saved with other sizes or config.
        """
        check_state(state, self, learner="SARSA", state_format=STATE_FORMAT)
        self.load_policy_state_dict({"weights": state["weights"]})
        self.seed = int(state["seed"])
        self.n_updates = int(state["n_updates"])

    def policy_state_dict(self) -> dict[str, torch.Tensor]:
        """``{"weights": (n_agents, n_weights) float64 tensor}`` (a copy), for teacher artefacts."""
        return {"weights": torch.from_numpy(self.weights.copy())}

    def load_policy_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Load the weights of :meth:`policy_state_dict`; the update counter is left as it is.

        Raises
        ------
        ConfigError : the table has another shape (another config, env or number of agents).
        """
        weights = state["weights"]
        shape = tuple(weights.shape)
        if shape != self.weights.shape:
            raise ConfigError(
                f"the SARSA weights have shape {shape} but this learner has "
                f"{self.weights.shape}; build the learner with the config and env they were "
                f"trained with"
            )
        array = weights.detach().cpu().numpy() if isinstance(weights, torch.Tensor) else weights
        self._set_weights(np.array(array, dtype=np.float64))  # a copy


# --------------------------------------------------------------------------------------------------
# Online recorder: the decision epochs of one episode
# --------------------------------------------------------------------------------------------------


class SarsaGames:
    """A :class:`SarsaLearner`'s Q-values over ``n_games`` episodes at once (greedy evaluation):
    each step takes every game's observations ``(n_games, n_agents, obs_dim)`` in one call. Game
    k's values are, bit for bit, those of :meth:`SarsaLearner.step_logits` in an episode of its
    own (the sum over a row's active tiles is the same product per row)."""

    def __init__(self, learner: SarsaLearner, *, n_games: int) -> None:
        self.n_games, self.n_agents = n_games, learner.n_agents
        self.n_actions, self.obs_dim = learner.n_actions, learner.obs_dim
        self.coder = learner.coder
        self.weights = learner.weights.copy()
        """(n_agents, n_weights) the snapshot the games are played with"""
        self._features = learner.features
        self._ones = learner._ones
        self._agents = np.tile(learner._agent_rows, (n_games, 1))  # (games × agents, 1)
        self._row_offset = np.tile(learner._row_offset, (n_games, 1))

    def step_logits(
        self, obs: NDArray[np.float32], games: NDArray[np.int64] | None = None
    ) -> NDArray[np.float64]:
        """Q-values ``(n_games, n_agents, n_actions)`` of every game's agents; with ``games``
        (indices), those games' only, ``(len(games), n_agents, n_actions)``."""
        obs = np.asarray(obs)
        shape = (self.n_games, self.n_agents, self.obs_dim)
        assert obs.shape == shape, f"obs must be {shape}; got {obs.shape}"
        agents, offset = self._agents, self._row_offset
        if games is not None:
            obs = obs[games]
            rows = (np.asarray(games)[:, None] * self.n_agents + np.arange(self.n_agents)).ravel()
            agents, offset = agents[rows], offset[rows]
        features = self._features(obs.reshape(-1, self.obs_dim))
        q = _table_q(self.coder, self.weights, features, agents, offset, self._ones)
        return q.reshape(-1, self.n_agents, self.n_actions)

    def share_state(self, dst: NDArray[np.int64], src: NDArray[np.int64]) -> None:
        """Nothing to share: the policy keeps no state between steps."""

    def record_actions(self, actions: NDArray[np.int64]) -> None:
        """Nothing to record: the policy does not read its past actions."""


class SarsaRecorder:
    """Turns one episode's steps into SARSA updates at the decision epochs (S§2.6).

    The episode loop calls :meth:`start` with the reset observation; per step
    :meth:`SarsaLearner.step_logits`, :meth:`propose` (the learner's own ε-greedy action), then
    :meth:`step` with the EXECUTED actions (its own, reused or advised: the original always learns
    from the executed action, S§2.8) and the outcome; :meth:`finish` at the end. An agent whose
    mask allowed more than one action at a step made a decision there: the update of its previous
    decision happens in that :meth:`step`, the update of its last one in :meth:`finish`.
    """

    def __init__(self, learner: SarsaLearner) -> None:
        self.learner = learner
        self.epsilon = float(learner.config.epsilon)
        """the ε of the learner's own actions"""
        self.episode_return = 0.0
        """the team reward summed over the episode's steps"""
        n = learner.n_agents
        self._obs: NDArray[np.number[Any]] | None = None
        self._masks: NDArray[np.integer[Any]] | None = None
        self._prev_features: list[NDArray[np.float64] | None] = [None] * n
        self._prev_action = [-1] * n
        self._pending = [0.0] * n  # reward since each agent's last decision
        self.n_decisions = 0
        """decision epochs seen (all agents)"""
        self._abs_td: list[float] = []

    def start(
        self,
        obs: NDArray[np.number[Any]],
        masks: NDArray[np.integer[Any]],
        state: NDArray[np.number[Any]] | None = None,
    ) -> None:
        """The reset observation and masks (``state`` is not used)."""
        self._obs, self._masks = np.asarray(obs), np.asarray(masks)

    def propose(
        self,
        q: NDArray[np.floating[Any]],
        masks: NDArray[np.integer[Any]],
        rng: np.random.Generator,
    ) -> NDArray[np.int64]:
        """The learner's own actions: ε-greedy over the available ones (:func:`epsilon_greedy`)."""
        return epsilon_greedy(
            q, masks, self.epsilon, rng, tie_tolerance=self.learner.config.tie_tolerance
        )

    def _update(self, transition: Transition) -> None:
        stats = self.learner.update(transition)
        self._abs_td.append(abs(stats["td_error"]))

    def step(
        self,
        actions: NDArray[np.integer[Any]],
        reward: float,
        obs: NDArray[np.number[Any]],
        masks: NDArray[np.integer[Any]],
        state: NDArray[np.number[Any]] | None = None,
        **_: Any,
    ) -> None:
        """Record the EXECUTED ``actions`` of the current step, its ``reward`` and the next
        ``obs`` / ``masks``; update the agents that decided at this step.

        Extra keywords of the online-recorder protocol (``proposal``, ``terminated``,
        ``truncated``) are accepted and ignored: the episode's end is handled by :meth:`finish`.
        """
        assert self._obs is not None and self._masks is not None, "call start() before step()"
        features = None
        for i in range(self.learner.n_agents):
            if int(np.count_nonzero(self._masks[i])) > 1:  # a decision epoch of agent i
                if features is None:
                    features = self.learner.features(self._obs)
                action = int(actions[i])
                prev_features = self._prev_features[i]
                if self._prev_action[i] >= 0:
                    assert prev_features is not None  # set with the previous action
                    self._update(
                        Transition(
                            agent_idx=i,
                            features=prev_features,
                            action=self._prev_action[i],
                            reward=self._pending[i],
                            next_features=features[i],
                            next_action=action,
                        )
                    )
                self._prev_features[i], self._prev_action[i] = features[i], action
                self._pending[i] = 0.0
                self.n_decisions += 1
            self._pending[i] += float(reward)
        self.episode_return += float(reward)
        self._obs, self._masks = np.asarray(obs), np.asarray(masks)

    def finish(self, *, terminated: bool) -> tuple[None, dict[str, float]]:
        """End of the episode: update each agent's last decision toward the reward since then
        (no bootstrap, also after a truncation, as the original's OUT_OF_TIME). Returns no batch
        and the episode's statistics: ``decisions``, ``updates``, ``td_abs_mean`` (0 if none)."""
        for i in range(self.learner.n_agents):
            prev_features = self._prev_features[i]
            if self._prev_action[i] >= 0:
                assert prev_features is not None  # set with the previous action
                self._update(
                    Transition(
                        agent_idx=i,
                        features=prev_features,
                        action=self._prev_action[i],
                        reward=self._pending[i],
                    )
                )
                self._prev_action[i], self._prev_features[i] = -1, None
        stats = {
            "decisions": float(self.n_decisions),
            "updates": float(len(self._abs_td)),
            "td_abs_mean": float(np.mean(self._abs_td)) if self._abs_td else 0.0,
        }
        return None, stats


# --------------------------------------------------------------------------------------------------
# Episode loop
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SarsaEpisode:
    """One played episode."""

    episode_return: float
    length: int
    """env steps (cycles)"""
    terminated: bool
    status: int
    """the env's final status (HFO: ``HfoStatus``; -1 if the env reports none)"""
    stats: dict[str, float]
    """the recorder's statistics (training), empty for a greedy episode"""


def run_episode(
    env: Any,
    learner: SarsaLearner,
    *,
    seed: int,
    rng: np.random.Generator | None,
    explore: bool,
) -> SarsaEpisode:
    """Play one episode with the learner's own policy; with ``explore`` it also learns.

    ``explore=True``: ε-greedy actions drawn from ``rng``, SARSA updates at the decision epochs
    and at the end (:class:`SarsaRecorder`); ``explore=False``: greedy over the available actions,
    no learning. Steps where no agent has a choice skip the Q computation. ``seed`` resets the env
    (``reset_arrays``/``step_arrays`` and ``config.episode_limit`` are needed).
    """
    limit = int(env.config.episode_limit)
    obs, masks = env.reset_arrays(seed)
    rec = learner.online_recorder(limit) if explore else None
    if rec is not None:
        if rng is None:
            raise ValueError("run_episode(explore=True) needs an rng")
        rec.start(obs, masks)
    learner.start_episode()
    total, t = 0.0, 0
    terminated, status = False, -1
    while t < limit:
        if int(np.count_nonzero(masks, axis=1).max()) == 1:  # nobody decides: the driver's MOVE
            actions = masks.argmax(axis=1).astype(np.int64)
        else:
            q = learner.step_logits(obs)
            if rec is not None and rng is not None:  # exploring (rng checked above)
                actions = rec.propose(q, masks, rng)
            else:
                actions = greedy_actions(q, masks)
        obs, masks, reward, terminated, truncated, info = env.step_arrays(actions)
        if rec is not None:
            rec.step(actions, reward, obs, masks, terminated=terminated, truncated=truncated)
        total += float(reward)
        t += 1
        status = int(info.get("status", -1))
        if terminated or truncated:
            break
    stats = rec.finish(terminated=bool(terminated))[1] if rec is not None else {}
    return SarsaEpisode(
        episode_return=total, length=t, terminated=bool(terminated), status=status, stats=stats
    )
