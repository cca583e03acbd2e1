"""USAR: heterogeneous medic + engineer search-and-rescue (PettingZoo ``ParallelEnv``).

| | |
|---|---|
| Ids | `usar-4room`, `usar-4room-norubble`, `usar-4room-rubble3`, `usar-14room` |
| Import | `from eaa_cli.envs import make; env = make("usar-4room")` |
| Parallel API | yes (`UsarEnv`); fast array path `reset_arrays` / `step_arrays` |
| Agents | `agents = ["medic", "engineer"]` (index 0 = medic, 1 = engineer) |
| Action space | `Discrete(6)` (4-room) / `Discrete(10)` (14-room) |
| Action mask | `obs[agent]["action_mask"]`, `Box(0, 1, (n_actions,), int8)` |
| Observation | `obs[agent]["observation"]`, belief `Box(0, 1, (4R,), float32)`: 16 / 56 |
| State | `state()`, `(4R + 8 + 8R,)` float32: 56 / 176 |
| Step limit | 15 (4-room), 50 (14-room) |

## Description

The urban search-and-rescue task of "Explainable Action Advising for Multi-Agent
Reinforcement Learning" (Guo et al., ICRA 2023). A medic and an engineer move through a
graph of rooms. Victims may be buried under rubble: the engineer digs rubble away, the medic
heals (triages) victims. Both share one team reward. Each agent sees only the room it is in
and remembers what it last saw elsewhere (its *belief*), so the medic learns that a room was
cleared only by visiting it. The rules follow the authors' code
(`USAR/env/hetro_usar_simple_4_room.py`, `hetro_usar_14_room.py`) as described in
`spec/usar_original.md` §1, so the authors' trained COMA teachers run unchanged on these
observations.

Within a step the agents are resolved in order, medic first, then engineer; each first moves,
then applies its role action in its new room. A heal needs the victim in the medic's room and
no rubble there *when the medic is processed*: rubble that the engineer digs in the same step
helps only on the next step. Unavailable actions are no-ops (an illegal move stays put; triage
by the engineer and dig by the medic do nothing); they never raise.

Layouts (rules are data: `MOVES`, `MASK_TABLES`, `HALLWAYS`, `START_ROOMS`, ...):

- **4room**: a 2x2 grid on a 4-cycle. Room 0 top-left, 1 top-right, 2 bottom-right,
  3 bottom-left.
- **14room**: twelve rooms and two hallways (8, 9), a tree with 13 edges (`EDGES["14room"]`).
  Compass directions as drawn by `render()`:

      13  12  11  10        rooms 10-13 hang off the hallways
        9 ---- 8            hallways (9 is west of 8)
       7   6   5   4        rooms 4-7 hang off the hallways
       3   2   1   0        rooms 0-3 hang off rooms 4-7 (0 -N-> 4 ...)

## Action Space

| action | 4room | 14room |
|---|---|---|
| 0 | up | N |
| 1 | right | NE |
| 2 | down | E |
| 3 | left | SE |
| 4 | triage (medic only) | S |
| 5 | dig (engineer only) | SW |
| 6 | | W |
| 7 | | NW |
| 8 | | triage (medic only) |
| 9 | | dig (engineer only) |

Masks (`MASK_TABLES`, spec §1.2 / §1.3): every legal move of the room plus the agent's own
role action, which is always legal (even with nothing to heal or dig). The 14-room compass
names are inferred (opposite moves are k and k + 4).

## Observation Space

The belief vector: index `4*r + k` describes room `r` (hallways 8 and 9 are named "hallway")
with `k` in {0: victim seen, 1: rubble seen, 2: medic here, 3: engineer here}. 4-room:

| index | feature | index | feature |
|---|---|---|---|
| 0 | room 0: victim seen | 8 | room 2: victim seen |
| 1 | room 0: rubble seen | 9 | room 2: rubble seen |
| 2 | room 0: medic here | 10 | room 2: medic here |
| 3 | room 0: engineer here | 11 | room 2: engineer here |
| 4 | room 1: victim seen | 12 | room 3: victim seen |
| 5 | room 1: rubble seen | 13 | room 3: rubble seen |
| 6 | room 1: medic here | 14 | room 3: medic here |
| 7 | room 1: engineer here | 15 | room 3: engineer here |

The 14-room vector (56) has the same pattern for rooms 0..13. After reset and after each
step, for each agent: (i) the presence flags of the room it was in are cleared; (ii) the block
of its current room is replaced by its current view
`[victim and not rubble, rubble, medic here, engineer here]` (a buried victim is invisible).
So the block of the agent's current room is its **local** view (always fresh, marked by its
own presence flag); every other block keeps the last seen victim/rubble flags, possibly
stale, with zero presence flags. Unvisited rooms are all zero.

State (`state()`, for centralised critics), in this order: the true per-room blocks (4R:
victim present even if buried, rubble present, medic here, engineer here), the medic's and
the engineer's current views (4 + 4), then the medic's and the engineer's beliefs (4R + 4R).
Names in `state_names`.

## Rewards

+10 to each agent (one team reward) per victim healed in the step. Nothing else.

## Starting State

- 4room: each agent's room uniform and independent (co-location possible); `n_rubble`
  distinct rubble rooms uniform; when `n_rubble > 0` the victims are drawn (distinct) among
  the rubble rooms, so every victim starts buried; with `n_rubble = 0` they are uniform over
  all rooms.
- 14room: both agents in hallway 9; `n_victims` distinct victim rooms and `n_rubble`
  distinct rubble rooms, each uniform over the 12 non-hallway rooms, drawn independently.

All draws come from `self.np_random`, re-seeded by `reset(seed=...)` / `reset_arrays(seed)`
only when a seed is given (`gymnasium.utils.seeding.np_random`).

## Episode End

1. *Termination*: no victim and no rubble remain. In rubble envs the team must also clear
   every pile, even after the last heal.
2. *Truncation*: `episode_limit` steps taken without termination.

## Arguments

```python
make("usar-4room", n_victims=1, n_rubble=None, legacy_moves=False, episode_limit=15)
```

| parameter | type | default | description |
|---|---|---|---|
| layout | "4room" or "14room" | "4room" | room graph |
| n_victims | int | 1 | victims in distinct rooms (4room: <= n_rubble if n_rubble > 0) |
| n_rubble | int or None | None | rubble rooms; None = every eligible room (4 / 12) |
| legacy_moves | bool | False | 14room only: the original's move overshoot |
| episode_limit | int | 15 | truncation step (14room: 50 in the paper) |

`render_mode="ansi"` makes `render()` return a text picture.

## Differences from the original code

- Rubble is in every eligible room by default ("rubble in every room", paper text); the
  original set the count by editing a module constant (`N_RUBBLE = 3` in the 4-room file,
  0 in the 14-room file). `n_rubble=0` / `n_rubble=3` give the transfer source and target.
- The 14-room graph is the intended one. The original's chain of `if` blocks let four moves
  fire twice (4 -NW-> 11, 5 -NE-> 10, 6 -NW-> 13, 7 -NE-> 12); `legacy_moves=True` restores
  that (spec §1.3).
- 14-room defaults follow the paper and the inferred "seen_rubble" setup: 2 victims in
  non-hallway rooms, rubble in all 12 non-hallway rooms. The shipped file used 4 victims
  anywhere and no rubble.
- Seeded RNG (`self.np_random`) instead of the global NumPy RNG; the 4-room file's
  always-true `uniform(0, 1) <= 1.0` gate on each belief update is dropped (it only consumed
  random numbers), and the victim is drawn uniformly among the rubble rooms instead of by
  rejection (same distribution).
- Truncation at `episode_limit` happens in the env (the original checked it in the rollout
  loop).
- No `battle_won` info (a broken win signal in rubble envs, spec §9 item 10); `infos` carries
  `healed` instead.

## Version History

* v0: initial release (spec/usar_original.md §1).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from eaa_cli.errors import ConfigError, is_int

__all__ = [
    "AGENTS",
    "ACTION_NAMES",
    "EDGES",
    "HALLWAYS",
    "LAYOUTS",
    "LEGACY_MOVES",
    "MASKS",
    "MASK_TABLES",
    "MOVES",
    "N_ROOMS",
    "REWARD_PER_HEAL",
    "OVERSHOOT",
    "START_ROOMS",
    "VICTIMS_UNDER_RUBBLE",
    "UsarConfig",
    "UsarEnv",
]

logger = logging.getLogger(__name__)

# ----------------------------------------------------------------------------------------------
# Rules as data (spec/usar_original.md §1.2, §1.3)
# ----------------------------------------------------------------------------------------------

AGENTS: tuple[str, str] = ("medic", "engineer")
"""Agent names; index 0 = medic (heals), 1 = engineer (digs). Resolution order within a step."""

LAYOUTS: tuple[str, ...] = ("4room", "14room")

REWARD_PER_HEAL = 10.0
"""Team reward per victim healed (spec §1.1)."""

N_ROOMS: dict[str, int] = {"4room": 4, "14room": 14}

ACTION_NAMES: dict[str, tuple[str, ...]] = {
    "4room": ("up", "right", "down", "left", "triage", "dig"),
    "14room": ("N", "NE", "E", "SE", "S", "SW", "W", "NW", "triage", "dig"),
}
"""Action names by index; the last two are always triage (medic) and dig (engineer)."""

EDGES: dict[str, tuple[tuple[int, int, int, int], ...]] = {
    # (room a, room b, move a->b, move b->a)
    "4room": ((0, 1, 1, 3), (1, 2, 2, 0), (2, 3, 3, 1), (3, 0, 0, 2)),
    "14room": (
        (0, 4, 0, 4),
        (1, 5, 0, 4),
        (2, 6, 0, 4),
        (3, 7, 0, 4),
        (4, 8, 7, 3),
        (5, 8, 1, 5),
        (6, 9, 7, 3),
        (7, 9, 1, 5),
        (8, 9, 6, 2),
        (8, 10, 1, 5),
        (8, 11, 7, 3),
        (9, 12, 1, 5),
        (9, 13, 7, 3),
    ),
}
"""Undirected room graph with the move action in each direction (14room: spec §1.3, intended)."""

OVERSHOOT: dict[str, dict[tuple[int, int], int]] = {
    "14room": {(4, 7): 11, (5, 1): 10, (6, 7): 13, (7, 1): 12},
}
"""(room, action) -> room where the original's move code fired twice (spec §1.3)."""

HALLWAYS: dict[str, tuple[int, ...]] = {"4room": (), "14room": (8, 9)}

START_ROOMS: dict[str, tuple[int, int] | None] = {"4room": None, "14room": (9, 9)}
"""Fixed (medic, engineer) start rooms; None = each agent uniform over all rooms, independently."""

VICTIMS_UNDER_RUBBLE: dict[str, bool] = {"4room": True, "14room": False}
"""True: with rubble, victims are drawn among the rubble rooms (the 4-room redraw loop)."""

MASK_TABLES: dict[str, dict[str, tuple[str, ...]]] = {
    # one string per room, bit k = action k legal (spec §1.2 table)
    "4room": {
        "medic": ("011010", "001110", "100110", "110010"),
        "engineer": ("011001", "001101", "100101", "110001"),
    },
    # spec §1.3 table; the engineer's masks are the medic's with bit 8 (triage) moved to bit 9 (dig)
    "14room": {
        "medic": (
            "1000000010",
            "1000000010",
            "1000000010",
            "1000000010",
            "0000100110",
            "0100100010",
            "0000100110",
            "0100100010",
            "0101011110",
            "0111010110",
            "0000010010",
            "0001000010",
            "0000010010",
            "0001000010",
        ),
    },
}
MASK_TABLES["14room"]["engineer"] = tuple(m[:8] + "01" for m in MASK_TABLES["14room"]["medic"])

_RENDER_GRID: dict[str, tuple[tuple[int | None, ...], ...]] = {
    "4room": ((0, 1), (3, 2)),
    "14room": (
        (13, None, 12, None, 11, None, 10),
        (None, 9, None, None, None, 8, None),
        (7, None, 6, None, 5, None, 4),
        (3, None, 2, None, 1, None, 0),
    ),
}
"""Where each room is drawn by ``render()`` (rows top to bottom)."""


def _move_table(
    n_rooms: int, n_actions: int, edges: Sequence[tuple[int, int, int, int]]
) -> tuple[tuple[int, ...], ...]:
    """Full ``[room][action] -> room`` table; actions without an edge (and role actions) stay."""
    table = [[room] * n_actions for room in range(n_rooms)]
    for a, b, move_ab, move_ba in edges:
        table[a][move_ab] = b
        table[b][move_ba] = a
    return tuple(tuple(row) for row in table)


def _with_overshoot(
    table: tuple[tuple[int, ...], ...], overshoot: dict[tuple[int, int], int]
) -> tuple[tuple[int, ...], ...]:
    rows = [list(row) for row in table]
    for (room, action), dest in overshoot.items():
        rows[room][action] = dest
    return tuple(tuple(row) for row in rows)


MOVES: dict[str, tuple[tuple[int, ...], ...]] = {
    name: _move_table(N_ROOMS[name], len(ACTION_NAMES[name]), EDGES[name]) for name in LAYOUTS
}
"""``MOVES[layout][room][action] -> room`` (intended graph)."""

LEGACY_MOVES: dict[str, tuple[tuple[int, ...], ...]] = {
    name: _with_overshoot(MOVES[name], OVERSHOOT[name]) for name in OVERSHOOT
}
"""``LEGACY_MOVES["14room"][room][action] -> room``: the original's effective directed adjacency."""


def _mask_array(layout: str) -> NDArray[np.int8]:
    arr = np.array(
        [[[int(c) for c in row] for row in MASK_TABLES[layout][agent]] for agent in AGENTS],
        dtype=np.int8,
    )
    arr.flags.writeable = False
    return arr


MASKS: dict[str, NDArray[np.int8]] = {name: _mask_array(name) for name in LAYOUTS}
"""``MASKS[layout][agent_idx, room]`` -> (n_actions,) int8 availability mask (read-only)."""

_BLOCK_FEATURES = ("victim seen", "rubble seen", "medic here", "engineer here")
_TRUTH_FEATURES = ("victim present", "rubble present", "medic here", "engineer here")

# (victim seen, rubble, medic here, engineer here) as a 4-bit code -> the 4-float block
_BLOCKS = np.array(
    [[(c >> 3) & 1, (c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(16)], np.float32
)


def _room_label(layout: str, room: int) -> str:
    return f"hallway {room}" if room in HALLWAYS[layout] else f"room {room}"


# ----------------------------------------------------------------------------------------------
# Config
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class UsarConfig:
    """Settings of one USAR variant; the defaults are the paper's 4-room task (`usar-4room`).

    The paper's 14-room task is ``UsarConfig(layout="14room", n_victims=2, episode_limit=50)``
    (registered as `usar-14room`).
    """

    layout: Literal["4room", "14room"] = "4room"
    """room graph: "4room" (2x2 cycle, spec §1.2) or "14room" (12 rooms + 2 hallways, spec §1.3)"""
    n_victims: int = 1
    """number of victims, in distinct rooms; 4room: 1..4 (at most n_rubble when n_rubble > 0,
    as victims are buried), 14room: 1..12 (non-hallway rooms); paper: 1 (4room), 2 (14room)"""
    n_rubble: int | None = None
    """number of rubble rooms, distinct; None = every eligible room (4room: all 4, paper text;
    14room: the 12 non-hallway rooms); 0 and 3 are the original's 4-room transfer source/target"""
    legacy_moves: bool = False
    """14room only: use the original's move overshoot 4-NW->11, 5-NE->10, 6-NW->13, 7-NE->12
    (spec §1.3); the shipped 14-room teachers were trained under it"""
    episode_limit: int = 15
    """truncation after this many steps; paper: 15 (4room), 50 (14room)"""

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            valid = ", ".join(repr(n) for n in LAYOUTS)
            raise ConfigError(f"'layout' must be one of {valid}; got {self.layout!r}.")
        eligible = self.n_rubble_rooms
        if self.n_rubble is not None and not (
            is_int(self.n_rubble) and 0 <= self.n_rubble <= eligible
        ):
            raise ConfigError(
                f"'n_rubble' must be None or an int in [0, {eligible}] for layout "
                f"{self.layout!r}; got {self.n_rubble!r}."
            )
        n_max = self.max_victims
        if not (is_int(self.n_victims) and 1 <= self.n_victims <= n_max):
            why = (
                f" with n_rubble={self.effective_n_rubble} (victims are buried under rubble)"
                if VICTIMS_UNDER_RUBBLE[self.layout] and self.effective_n_rubble > 0
                else ""
            )
            raise ConfigError(
                f"'n_victims' must be an int in [1, {n_max}] for layout {self.layout!r}{why}; "
                f"got {self.n_victims!r}."
            )
        if not isinstance(self.legacy_moves, bool):
            raise ConfigError(f"'legacy_moves' must be a bool; got {self.legacy_moves!r}.")
        if self.legacy_moves and self.layout not in LEGACY_MOVES:
            raise ConfigError(
                f"'legacy_moves' must be False for layout {self.layout!r} (the move overshoot "
                f"exists only in '14room'); got True."
            )
        if not (is_int(self.episode_limit) and self.episode_limit >= 1):
            raise ConfigError(f"'episode_limit' must be an int >= 1; got {self.episode_limit!r}.")

    @property
    def rubble_rooms(self) -> tuple[int, ...]:
        """Rooms that may hold rubble (every non-hallway room)."""
        hallways = HALLWAYS[self.layout]
        return tuple(r for r in range(N_ROOMS[self.layout]) if r not in hallways)

    @property
    def victim_rooms(self) -> tuple[int, ...]:
        """Rooms that may hold a victim before the rubble rule applies (every non-hallway room)."""
        return self.rubble_rooms

    @property
    def n_rubble_rooms(self) -> int:
        """Number of rooms eligible for rubble (4 / 12)."""
        return len(self.rubble_rooms)

    @property
    def effective_n_rubble(self) -> int:
        """``n_rubble`` with None resolved to every eligible room."""
        return self.n_rubble_rooms if self.n_rubble is None else int(self.n_rubble)

    @property
    def max_victims(self) -> int:
        """Largest valid ``n_victims`` for this layout and rubble count."""
        if VICTIMS_UNDER_RUBBLE[self.layout] and self.effective_n_rubble > 0:
            return self.effective_n_rubble
        return len(self.victim_rooms)


# ----------------------------------------------------------------------------------------------
# Env
# ----------------------------------------------------------------------------------------------


# pettingzoo ships no types, so mypy sees ParallelEnv as Any (subclassing Any is [misc])
class UsarEnv(ParallelEnv[str, dict[str, NDArray[Any]], int]):  # type: ignore[misc]
    """The USAR medic + engineer task as a PettingZoo ``ParallelEnv`` (see the module docstring).

    The PettingZoo methods ``reset`` / ``step`` wrap the array fast path ``reset_arrays`` /
    ``step_arrays``, which training loops should call directly.

    Examples
    --------
    >>> env = UsarEnv(UsarConfig(n_rubble=0))
    >>> obs, masks = env.reset_arrays(seed=0)
    >>> obs.shape, masks.shape, env.state().shape
    ((2, 16), (2, 6), (56,))
    """

    metadata: dict[str, Any] = {
        "render_modes": ["ansi"],
        "name": "usar_v0",
        "is_parallelizable": True,
        "render_fps": 2,
    }
    replayable = True
    """reset with a seed and given the same actions, the env makes the same steps (its draws come
    from the reset's seed), so batched evaluation may play one game for two of the same seed"""

    def __init__(self, config: UsarConfig | None = None, *, render_mode: str | None = None) -> None:
        config = UsarConfig() if config is None else config
        if not isinstance(config, UsarConfig):
            raise ConfigError(f"'config' must be a UsarConfig; got {type(config).__name__}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"'render_mode' must be None or 'ansi'; got {render_mode!r}.")
        self.config = config
        self.render_mode = render_mode
        layout = config.layout
        self.possible_agents: list[str] = list(AGENTS)
        self.agents: list[str] = []
        self.n_rooms: int = N_ROOMS[layout]
        self.n_actions: int = len(ACTION_NAMES[layout])
        self.obs_dim: int = 4 * self.n_rooms
        self.state_dim: int = 4 * self.n_rooms + 8 + 8 * self.n_rooms
        self._moves = LEGACY_MOVES[layout] if config.legacy_moves else MOVES[layout]
        self._triage = self.n_actions - 2
        self._dig = self.n_actions - 1
        masks = MASKS[layout]
        # joint masks for every (medic room, engineer room): one lookup per step
        joint = np.empty((self.n_rooms, self.n_rooms, 2, self.n_actions), np.int8)
        joint[:, :, 0] = masks[0][:, None, :]
        joint[:, :, 1] = masks[1][None, :, :]
        self._joint_masks = joint
        self._start_rooms = START_ROOMS[layout]
        self._rubble_pool = np.array(config.rubble_rooms, dtype=np.int64)
        self._victim_pool = np.array(config.victim_rooms, dtype=np.int64)
        self._victims_under_rubble = VICTIMS_UNDER_RUBBLE[layout]

        # one space object per agent, built once (parallel_api_test checks identity)
        self._observation_spaces = {
            agent: spaces.Dict(
                {
                    "observation": spaces.Box(0.0, 1.0, (self.obs_dim,), np.float32),
                    "action_mask": spaces.Box(0, 1, (self.n_actions,), np.int8),
                }
            )
            for agent in AGENTS
        }
        self._action_spaces = {a: spaces.Discrete(self.n_actions) for a in AGENTS}
        self.state_space = spaces.Box(0.0, 1.0, (self.state_dim,), np.float32)

        self._np_random: np.random.Generator | None = None
        self.np_random_seed: int | None = None
        # the last seeded reset: (seed, its draws, the generator's state after them); an env
        # reset with one seed again and again (an evaluation game) skips re-seeding and drawing
        self._seeded_reset: tuple[Any, tuple[Any, ...], Mapping[str, Any]] | None = None
        # episode state (valid after reset)
        self._medic = 0
        self._engineer = 0
        self._victim = [False] * self.n_rooms
        self._rubble = [False] * self.n_rooms
        self._n_victims_left = 0
        self._n_rubble_left = 0
        self._t = 0
        self._belief = np.zeros((2, self.n_rooms, 4), np.float32)
        self._needs_reset = True
        self._has_reset = False

    # ------------------------------------------------------------------------------------------
    # descriptive attributes
    # ------------------------------------------------------------------------------------------

    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator (unseeded on first use; re-seeded by ``reset(seed)``)."""
        if self._np_random is None:
            self._np_random, self.np_random_seed = seeding.np_random()
        return self._np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._np_random = value
        self._seeded_reset = None

    @property
    def feature_names(self) -> tuple[str, ...]:
        """One name per observation index, e.g. "room 2: rubble seen", "hallway 8: medic here"."""
        layout = self.config.layout
        return tuple(
            f"{_room_label(layout, r)}: {feat}"
            for r in range(self.n_rooms)
            for feat in _BLOCK_FEATURES
        )

    @property
    def feature_set(self) -> frozenset[str]:
        """Names of the features this env can ever set: the rubble features exist only in a
        variant with rubble (``effective_n_rubble > 0``). Transfer compares these sets."""
        names = self.feature_names
        if self.config.effective_n_rubble > 0:
            return frozenset(names)
        return frozenset(n for n in names if not n.endswith(": rubble seen"))

    def local_features(self, agent_idx: int, obs_row: NDArray[np.number[Any]]) -> tuple[int, ...]:
        """Indices of the features in agent ``agent_idx``'s local view of ``obs_row``: the four
        features of the room it stands in (its "here" flag at index ``4r + 2 + agent_idx``)."""
        here = (np.asarray(obs_row).reshape(-1)[2 + agent_idx :: 4] > 0.5).tolist()
        out: list[int] = []
        for r, flag in enumerate(here):  # a plain loop: this runs at every advised step
            if flag:
                out.extend(range(4 * r, 4 * r + 4))
        return tuple(out)

    @property
    def state_names(self) -> tuple[str, ...]:
        """One name per ``state()`` index (truth, current views, beliefs; spec §1.1 order)."""
        layout = self.config.layout
        truth = [
            f"true {_room_label(layout, r)}: {f}"
            for r in range(self.n_rooms)
            for f in _TRUTH_FEATURES
        ]
        views = [f"{agent} view: {f}" for agent in AGENTS for f in _BLOCK_FEATURES]
        beliefs = [f"{agent} belief, {name}" for agent in AGENTS for name in self.feature_names]
        return tuple(truth + views + beliefs)

    @property
    def action_names(self) -> tuple[str, ...]:
        """Action names by index (4room: up, right, down, left, triage, dig; 14room: N..NW, ...)."""
        return ACTION_NAMES[self.config.layout]

    @property
    def agent_rooms(self) -> tuple[int, int]:
        """Current (medic room, engineer room)."""
        return (self._medic, self._engineer)

    @property
    def victim_rooms(self) -> tuple[int, ...]:
        """Rooms that still hold a victim (buried or not)."""
        return tuple(r for r, v in enumerate(self._victim) if v)

    @property
    def rubble_rooms(self) -> tuple[int, ...]:
        """Rooms that still hold rubble."""
        return tuple(r for r, v in enumerate(self._rubble) if v)

    @property
    def t(self) -> int:
        """Steps taken in the current episode."""
        return self._t

    def observation_space(self, agent: str) -> spaces.Dict:
        """``Dict(observation=Box(0, 1, (4R,), float32), action_mask=Box(0, 1, (A,), int8))``."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        """``Discrete(n_actions)``."""
        return self._action_spaces[agent]

    # ------------------------------------------------------------------------------------------
    # fast array path (the one core; the PettingZoo methods wrap it)
    # ------------------------------------------------------------------------------------------

    def reset_arrays(self, seed: int | None = None) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        """Start an episode; re-seed ``np_random`` first when ``seed`` is given.

        Returns
        -------
        obs : (2, 4R) float32 beliefs, row 0 medic, row 1 engineer (a fresh array)
        masks : (2, n_actions) int8 availability masks (a fresh array)
        """
        if seed is not None:
            last = self._seeded_reset
            if last is not None and last[0] == seed and self._np_random is not None:
                # the same seed as the last seeded reset: the same draws, the same generator state
                self._np_random.bit_generator.state = last[2]
                self.np_random_seed, self._medic, self._engineer, rubble, victim = last[1]
                self._rubble, self._victim = list(rubble), list(victim)
                self._n_rubble_left, self._n_victims_left = sum(rubble), sum(victim)
                return self._start_episode()
            self._np_random, self.np_random_seed = seeding.np_random(seed)
        rng = self.np_random
        cfg = self.config
        n = self.n_rooms
        # --- agents
        if self._start_rooms is None:
            self._medic = int(rng.integers(n))
            self._engineer = int(rng.integers(n))
        else:
            self._medic, self._engineer = self._start_rooms
        # --- rubble (no draw when every eligible room has rubble)
        n_rubble = cfg.effective_n_rubble
        if n_rubble == len(self._rubble_pool):
            rubble_rooms = self._rubble_pool
        else:
            rubble_rooms = rng.choice(self._rubble_pool, size=n_rubble, replace=False)
        # --- victims: among the rubble rooms (buried) or over the eligible rooms
        pool = rubble_rooms if (self._victims_under_rubble and n_rubble > 0) else self._victim_pool
        victim_rooms = rng.choice(pool, size=cfg.n_victims, replace=False)

        self._rubble = [False] * n
        for r in rubble_rooms:
            self._rubble[int(r)] = True
        self._victim = [False] * n
        for r in victim_rooms:
            self._victim[int(r)] = True
        self._n_rubble_left = n_rubble
        self._n_victims_left = cfg.n_victims
        self._seeded_reset = (
            None
            if seed is None
            else (
                seed,
                (
                    self.np_random_seed,
                    self._medic,
                    self._engineer,
                    tuple(self._rubble),
                    tuple(self._victim),
                ),
                rng.bit_generator.state,
            )
        )
        return self._start_episode()

    def reset_arrays_to(
        self,
        *,
        rooms: Sequence[int],
        victim_rooms: Iterable[int] = (),
        rubble_rooms: Iterable[int] = (),
    ) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        """Start an episode from a given situation instead of a random one (tests, demos).

        Nothing is drawn from ``np_random``; the beliefs start as after ``reset_arrays``. The
        episode ends, as usual, when no victim and no rubble remain.

        Parameters
        ----------
        rooms : (medic room, engineer room)
        victim_rooms, rubble_rooms : rooms holding a victim / rubble (any rooms of the layout)

        Returns
        -------
        obs, masks : as ``reset_arrays``
        """
        n = self.n_rooms
        rooms = tuple(rooms)
        victims = sorted({int(r) for r in victim_rooms})
        rubble = sorted({int(r) for r in rubble_rooms})
        for name, values in (("rooms", rooms), ("victim_rooms", victims), ("rubble_rooms", rubble)):
            if not all(is_int(r) and 0 <= r < n for r in values):
                raise ConfigError(f"'{name}' must hold room ids in [0, {n - 1}]; got {values!r}.")
        if len(rooms) != 2:
            raise ConfigError(f"'rooms' must be (medic room, engineer room); got {rooms!r}.")
        self._medic, self._engineer = int(rooms[0]), int(rooms[1])
        self._victim = [r in victims for r in range(n)]
        self._rubble = [r in rubble for r in range(n)]
        self._n_victims_left = len(victims)
        self._n_rubble_left = len(rubble)
        return self._start_episode()

    def _start_episode(self) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        self._t = 0
        self._belief[:] = 0.0
        self._observe(self._medic, self._engineer)
        self._needs_reset = False
        self._has_reset = True
        self.agents = list(self.possible_agents)
        return self._belief.reshape(2, self.obs_dim).copy(), self._joint_masks[
            self._medic, self._engineer
        ].copy()

    def step_arrays(
        self, actions: Sequence[int] | NDArray[np.integer]
    ) -> tuple[NDArray[np.float32], NDArray[np.int8], float, bool, bool, int]:
        """Apply one joint action ``(medic action, engineer action)``.

        Returns
        -------
        obs : (2, 4R) float32 beliefs after the step (a fresh array)
        masks : (2, n_actions) int8 masks for the next step (a fresh array)
        reward : team reward, 10 per victim healed
        terminated : no victim and no rubble remain
        truncated : ``episode_limit`` steps reached without termination
        healed : victims healed in this step
        """
        assert not self._needs_reset, (
            "Call reset_arrays/reset before step_arrays (the episode ended)."
        )
        a_medic = int(actions[0])
        a_engineer = int(actions[1])
        n_actions = self.n_actions
        assert 0 <= a_medic < n_actions, f"medic action {a_medic!r} invalid (0..{n_actions - 1})"
        assert 0 <= a_engineer < n_actions, (
            f"engineer action {a_engineer!r} invalid (0..{n_actions - 1})"
        )
        moves = self._moves
        victim = self._victim
        rubble = self._rubble
        prev_medic = self._medic
        prev_engineer = self._engineer
        # --- medic: move, then triage (needs no rubble *now*, before the engineer digs)
        medic = moves[prev_medic][a_medic]
        healed = 0
        if a_medic == self._triage and victim[medic] and not rubble[medic]:
            victim[medic] = False
            self._n_victims_left -= 1
            healed = 1
        # --- engineer: move, then dig
        engineer = moves[prev_engineer][a_engineer]
        if a_engineer == self._dig and rubble[engineer]:
            rubble[engineer] = False
            self._n_rubble_left -= 1
        self._medic = medic
        self._engineer = engineer
        # --- belief update (i): clear the presence flags of the room each agent was in
        belief = self._belief
        belief[0, prev_medic, 2:] = 0.0
        belief[1, prev_engineer, 2:] = 0.0
        self._observe(medic, engineer)

        self._t += 1
        terminated = self._n_victims_left == 0 and self._n_rubble_left == 0
        truncated = (not terminated) and self._t >= self.config.episode_limit
        if terminated or truncated:
            self._needs_reset = True
            self.agents = []
        return (
            belief.reshape(2, self.obs_dim).copy(),
            self._joint_masks[medic, engineer].copy(),
            REWARD_PER_HEAL * healed,
            terminated,
            truncated,
            healed,
        )

    def _observe(self, medic: int, engineer: int) -> None:
        """Belief update (ii): each agent's current-room block becomes its current view."""
        victim = self._victim
        rubble = self._rubble
        belief = self._belief
        same = 1 if medic == engineer else 0
        rm = rubble[medic]
        belief[0, medic] = _BLOCKS[((victim[medic] and not rm) << 3) | (rm << 2) | 2 | same]
        re = rubble[engineer]
        belief[1, engineer] = _BLOCKS[
            ((victim[engineer] and not re) << 3) | (re << 2) | (same << 1) | 1
        ]

    def state(self) -> NDArray[np.float32]:
        """The global state, ``(4R + 8 + 8R,)`` float32 (56 / 176), in spec §1.1 order.

        ``[truth per room (victim present even if buried, rubble, medic here, engineer here)]``
        ``++ [medic view (4), engineer view (4)] ++ [medic belief (4R), engineer belief (4R)]``.
        """
        assert self._has_reset, "Call reset_arrays/reset before state()."
        n = self.n_rooms
        truth = np.zeros((n, 4), np.float32)
        truth[:, 0] = self._victim
        truth[:, 1] = self._rubble
        truth[self._medic, 2] = 1.0
        truth[self._engineer, 3] = 1.0
        belief = self._belief
        return np.concatenate(
            [truth.ravel(), belief[0, self._medic], belief[1, self._engineer], belief.ravel()]
        )

    # ------------------------------------------------------------------------------------------
    # PettingZoo API (thin wrappers over the fast path)
    # ------------------------------------------------------------------------------------------

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, NDArray[Any]]], dict[str, dict[str, int]]]:
        """Start an episode; returns per-agent ``{"observation", "action_mask"}`` dicts, infos."""
        obs, masks = self.reset_arrays(seed)
        return self._obs_dicts(obs, masks), self._infos(0)

    def step(
        self, actions: dict[str, int]
    ) -> tuple[
        dict[str, dict[str, NDArray[Any]]],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, int]],
    ]:
        """Step both agents; returns obs, rewards, terminations, truncations, infos by agent."""
        assert self.agents, "Call reset before step (the episode ended)."
        agents = self.agents
        missing = [a for a in agents if a not in actions]
        assert not missing, f"[{self._t}] no action for {missing}"
        obs, masks, reward, terminated, truncated, healed = self.step_arrays(
            (actions[AGENTS[0]], actions[AGENTS[1]])
        )
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        obs_dicts = self._obs_dicts(obs, masks)
        infos = self._infos(healed)
        return obs_dicts, rewards, terminations, truncations, infos

    def _obs_dicts(
        self, obs: NDArray[np.float32], masks: NDArray[np.int8]
    ) -> dict[str, dict[str, NDArray[Any]]]:
        return {
            agent: {"observation": obs[i], "action_mask": masks[i]}
            for i, agent in enumerate(AGENTS)
        }

    def _infos(self, healed: int) -> dict[str, dict[str, int]]:
        rooms = (self._medic, self._engineer)
        return {agent: {"healed": healed, "room": rooms[i]} for i, agent in enumerate(AGENTS)}

    def render(self) -> str | None:
        """With ``render_mode="ansi"``: a text picture of rooms, victims, rubble and agents."""
        if self.render_mode is None:
            warnings.warn(
                "render() called without a render mode; create the env with render_mode='ansi'.",
                stacklevel=2,
            )
            return None
        if not self._has_reset:
            return "(not reset)"
        lines = [
            f"t={self._t}/{self.config.episode_limit}  victims left={self._n_victims_left}  "
            f"rubble left={self._n_rubble_left}"
        ]
        for row in _RENDER_GRID[self.config.layout]:
            lines.append(" ".join(self._cell(r) for r in row).rstrip())
        lines.append("cell = room, V victim / v buried victim, # rubble, M medic, E engineer")
        return "\n".join(lines)

    def _cell(self, room: int | None) -> str:
        if room is None:
            return " " * 6
        victim = self._victim[room]
        mark_victim = ("v" if self._rubble[room] else "V") if victim else "."
        return (
            f"{room:>2}{mark_victim}{'#' if self._rubble[room] else '.'}"
            f"{'M' if self._medic == room else '.'}{'E' if self._engineer == room else '.'}"
        )

    def close(self) -> None:
        """Nothing to release."""
