"""The HFO 2v2 half-field simulator core: rcssserver cycle physics, macro-actions, NPCs, referee.

Pure Python floats for the 5 moving objects (faster than numpy at this size) and for the
candidate searches of SHOOT, PASS and DRIBBLE (per-candidate loops with early exits); numpy only
where a vectorised form pays (ranking shot courses, many can-shoot tests) or where its last bits
must be kept (numpy's arctan2 / arcsin / exp / log / power / hypot differ from `math`'s in the
last bit; a `math` shortcut defers to numpy whenever that could flip a decision). Every shortcut
keeps each formula's operation order, so trajectories are bit-identical to the straightforward
vectorised version. It reads nothing and writes nothing;
`eaa_cli.envs.hfo.HfoEnv` wraps it as a PettingZoo env and documents the rules (the manual is that
module's docstring). Spec: `spec/hfo_simulator.md` (cited as §x) and `spec/pacman_hfo_original.md`
§2 (cited as S§x).

The same file is also compiled with mypyc (``eaa_cli.envs.hfo_native``; ``make install``), which
runs it 2-2.7x as fast with bit-identical results. Edits must keep it valid for mypyc: it must
type-check (``mypy eaa_cli/envs/hfo_sim.py``), module constants are ``Final`` (inlined), ``math``
functions are called as ``math.f(...)`` (not through local aliases, which defeat mypyc's direct
calls), every ``HfoSim`` attribute is set in ``__init__`` and listed in ``_PICKLED`` (the compiled
class has no instance ``__dict__``), and nothing outside may add attributes or patch methods.

Objects: the ball and 4 players, player index 0 = offense unum 7, 1 = offense unum 11, 2 = goalie
(unum 1), 3 = field defender (unum 2). Coordinates are the offense frame (§1): x toward the
attacked goal at x = 52.5, origin at the centre spot, angles atan2(dy, dx) in radians.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from itertools import chain
from typing import Any, Final, Literal

import numpy as np

__all__ = [
    "HfoStatus",
    "HfoState",
    "HfoSim",
    "SHOOT",
    "DRIBBLE",
    "PASS",
    "MOVE",
    "NOOP",
    "N_ACTIONS",
    "ACTION_NAMES",
    "HFO_ACTION_IDS",
    "UNUMS",
    "N_FEATURES",
    "FEATURE_NAMES",
    "dash_distances",
]

# ----------------------------------------------------------------------------------------------
# Rules as data: actions, statuses, players
# ----------------------------------------------------------------------------------------------

SHOOT: Final = 0
DRIBBLE: Final = 1
PASS: Final = 2
MOVE: Final = 3
NOOP: Final = 4
"""Action ids: 0-2 are the SARSA learner's choices in S§2.5's order (SHOOT, DRIBBLE, PASS to the
teammate, whose unum is raw feature 15); 3 MOVE is what the driver sends when not kickable; 4 NOOP
is what HFO's `step()` sends after a terminal cycle."""
N_ACTIONS: Final = 5
ACTION_NAMES: Final[tuple[str, ...]] = ("SHOOT", "DRIBBLE", "PASS", "MOVE", "NOOP")
HFO_ACTION_IDS: Final[tuple[int, ...]] = (9, 11, 10, 8, 13)
"""HFO's `hfo_py` action constant for each of our ids (§4: MOVE 8, SHOOT 9, PASS 10, DRIBBLE 11,
NOOP 13); PASS takes the teammate unum as its one float parameter."""


class HfoStatus(IntEnum):
    """HFO's `step()` status codes (`hfo_py`, §8.2)."""

    IN_GAME = 0
    GOAL = 1
    CAPTURED_BY_DEFENSE = 2
    OUT_OF_BOUNDS = 3
    OUT_OF_TIME = 4
    SERVER_DOWN = 5


_IN_GAME: Final = int(HfoStatus.IN_GAME)
_GOAL: Final = int(HfoStatus.GOAL)
_CAPTURED: Final = int(HfoStatus.CAPTURED_BY_DEFENSE)
_OUT_OF_BOUNDS: Final = int(HfoStatus.OUT_OF_BOUNDS)
_OUT_OF_TIME: Final = int(HfoStatus.OUT_OF_TIME)

UNUMS: Final[tuple[int, int, int, int]] = (7, 11, 1, 2)
"""Uniform numbers by player index: offense 7, offense 11, goalie 1, field defender 2 (S§2.2)."""
_GOALIE: Final = 2
_DEFENDER: Final = 3
_UNUMS_F = tuple(float(u) for u in UNUMS)

# ----------------------------------------------------------------------------------------------
# rcssserver default constants (§2 table; [SP] serverparam.cpp)
# ----------------------------------------------------------------------------------------------

PITCH_HALF_LENGTH: Final = 52.5
PITCH_HALF_WIDTH: Final = 34.0
GOAL_HALF_WIDTH: Final = 7.01  # goal_width 14.02 / 2
GOAL_POST_RADIUS: Final = 0.06
PENALTY_AREA_X: Final = 36.0  # 52.5 - penalty_area_length 16.5
PENALTY_AREA_HALF_WIDTH: Final = 20.16  # penalty_area_width 40.32 / 2

BALL_SIZE: Final = 0.085
BALL_DECAY: Final = 0.94
BALL_RAND: Final = 0.05
BALL_SPEED_MAX: Final = 3.0
BALL_ACCEL_MAX: Final = 2.7
PLAYER_SIZE: Final = 0.3
PLAYER_DECAY: Final = 0.4
PLAYER_RAND: Final = 0.1
PLAYER_SPEED_MAX: Final = 1.05
PLAYER_ACCEL_MAX: Final = 1.0
INERTIA_MOMENT: Final = 5.0
DASH_POWER_RATE: Final = 0.006
MAX_POWER: Final = 100.0
KICK_POWER_RATE: Final = 0.027
KICKABLE_MARGIN: Final = 0.7
KICK_RAND: Final = 0.1
KICKABLE_AREA: Final = PLAYER_SIZE + KICKABLE_MARGIN + BALL_SIZE  # 1.085: kicks and the referee
# 1.030: librcsc's isKickable under fullstate (§3, [SO])
CLIENT_KICKABLE: Final = KICKABLE_AREA - 0.055
CATCHABLE_AREA_LENGTH: Final = 1.2
CATCH_BAN_CYCLES: Final = 5
TACKLE_DIST: Final = 2.0
TACKLE_WIDTH: Final = 1.25
TACKLE_EXPONENT: Final = 6.0
FOUL_EXPONENT: Final = 10.0
TACKLE_POWER_RATE: Final = 0.027
TACKLE_CYCLES: Final = 10
TACKLE_RAND_FACTOR: Final = 2.0
STAMINA_MAX: Final = 8000.0
STAMINA_INC_MAX: Final = 45.0
COLLISION_BALL: Final = PLAYER_SIZE + BALL_SIZE  # 0.385
_COLLISION_BALL2: Final = COLLISION_BALL * COLLISION_BALL
_KICKABLE_AREA2: Final = KICKABLE_AREA * KICKABLE_AREA
_CLIENT_KICKABLE2: Final = CLIENT_KICKABLE * CLIENT_KICKABLE

GOAL_TEST_X: Final = PITCH_HALF_LENGTH + BALL_SIZE  # 52.585 [REF crossGoalLine]
GOAL_TEST_HALF_WIDTH: Final = GOAL_HALF_WIDTH + GOAL_POST_RADIUS  # 7.07

# feature normalisation (§1, [FE normalize])
X_MIN: Final = -0.1 * PITCH_HALF_LENGTH
X_MAX: Final = 1.1 * PITCH_HALF_LENGTH  # [-5.25, 57.75]
Y_MAX: Final = 1.1 * PITCH_HALF_WIDTH  # 37.4
MAX_R: Final = math.sqrt(PITCH_HALF_LENGTH**2 + (2 * PITCH_HALF_WIDTH) ** 2)  # 85.9069
OPEN_HALF_WIDTH: Final = 0.5 * KICKABLE_AREA  # 0.5425, blocker half-width [FE calcLargestOpenAngle]
_X_SCALE: Final = 2.0 / (X_MAX - X_MIN)
_D_SCALE: Final = 2.0 / MAX_R

_PI: Final = math.pi
_INF: Final = math.inf
_TWO_PI: Final = 2.0 * math.pi
_DEG: Final = math.pi / 180.0
_DEG_12: Final = 12.0 * _DEG
_DEG_50: Final = 50.0 * _DEG
_DEG_20: Final = 20.0 * _DEG
_COS_12: Final = math.cos(12.0 * math.pi / 180.0)
_NEVER: Final = 1000  # reach cycle for "cannot reach within the horizon"
_HORIZON: Final = 50  # reach-cycle search horizon (§4.1)
# control radius of a field player in the reach-cycle estimate
_C_FIELD: Final = KICKABLE_AREA - 0.15

# ----------------------------------------------------------------------------------------------
# Feature names (S§2.4 table, T = 1, O = 2)
# ----------------------------------------------------------------------------------------------

N_FEATURES: Final = 24
FEATURE_NAMES: Final[tuple[str, ...]] = (
    "self x",
    "self y",
    "self body angle",
    "ball x",
    "ball y",
    "able to kick",
    "goal-centre distance",
    "goal-centre angle",
    "goal opening angle",
    "closest-opponent distance",
    "teammate goal opening angle",
    "teammate closest-opponent distance",
    "pass opening angle to teammate",
    "teammate x",
    "teammate y",
    "teammate unum",
    "opponent 1 x",
    "opponent 1 y",
    "opponent 1 unum",
    "opponent 2 x",
    "opponent 2 y",
    "opponent 2 unum",
    "last action status",
    "stamina",
)
"""One name per high-level feature index (opponents ordered by distance from self)."""


def dash_distances(n: int = 61) -> tuple[float, ...]:
    """Cumulative distance (m) of ``k`` full-power (100) dashes from rest, k = 0..n-1 (§2).

    0, 0.60, 1.44, 2.376, 3.35, 4.34, ... then about +1.0 per cycle (terminal speed 1.0).
    """
    out = [0.0]
    vel = pos = 0.0
    for _ in range(n - 1):
        vel = min(vel + DASH_POWER_RATE * MAX_POWER, PLAYER_SPEED_MAX)
        pos += vel
        vel *= PLAYER_DECAY
        out.append(pos)
    return tuple(out)


_DASH_D: Final[tuple[float, ...]] = dash_distances(61)
_DASH_D_NP = np.array(_DASH_D)
# D padded with -inf / +inf: bisect_left(D, x) <= k  <=>  x <= _DX_PAD[k + _DX_OFF], any int k
_DX_OFF: Final = 4
_DX_PAD = np.concatenate([np.full(_DX_OFF, -np.inf), _DASH_D_NP, np.full(_DX_OFF, np.inf)])
_DX_PAD_F: Final[tuple[float, ...]] = tuple(_DX_PAD.tolist())
# ball travel after t cycles per unit first speed, and player drift per unit velocity
_FB: Final[tuple[float, ...]] = tuple((1.0 - BALL_DECAY**t) / (1.0 - BALL_DECAY) for t in range(61))
_FP: Final[tuple[float, ...]] = tuple(
    (1.0 - PLAYER_DECAY**t) / (1.0 - PLAYER_DECAY) for t in range(61)
)
_FB_NP = np.array(_FB)
_FP_NP = np.array(_FP)
_FP_INF: Final = 1.0 / (1.0 - PLAYER_DECAY)
# reach-cycle start bounds: running maxima of D(t) - q * ball travel(t), t = 0..50, for ball
# speeds away from the player q = -3.2, -3.15, ..., 3.2 (non-decreasing, so bisectable)
_LO_STEPS_PER_MPS: Final = 20.0
_LO_Q: Final[tuple[float, ...]] = tuple((k - 64) / _LO_STEPS_PER_MPS for k in range(129))


def _running_max(values: Sequence[float]) -> tuple[float, ...]:
    out = []
    top = -math.inf
    for v in values:
        top = v if v > top else top
        out.append(top)
    return tuple(out)


_LO_TABLES: Final[tuple[tuple[float, ...], ...]] = tuple(
    _running_max([_DASH_D[t] - q * _FB[t] for t in range(_HORIZON + 1)]) for q in _LO_Q
)
_LOG_DECAY: Final = math.log(BALL_DECAY)

# reset distribution (S§2.3, [REF resetField])
_OFFSETS: Final[tuple[tuple[float, float], ...]] = (
    (-1, -1),
    (-1, 1),
    (1, 1),
    (1, -1),
    (0, 2),
    (0, -2),
    (-2, -2),
    (-2, 2),
    (2, 2),
    (2, -2),
)

# formation fits (§4.2 [FIT]); the defender's H2 follows the spec's sample points at by = 0
# (ball (0,0) -> (15.5, 5.4), (25,0) -> (32.9, 3.2), (40,0) -> (44.6, 1.8)) plus the fit's
# by-slopes, since the printed linear fit misses those samples by 1.7-3.6 m [INF].
_H2_BX = (0.0, 25.0, 40.0)
_H2_X = (15.5, 32.9, 44.6)
_H2_Y = (5.4, 3.2, 1.8)

# dribble candidates (§4.5): 16 directions (body + k * 22.5 deg) x dash counts 4, 3, 2, flat
_DR_REL16 = np.arange(16) * (math.pi / 8.0)
_DR_REL = np.repeat(_DR_REL16, 3)
_DR_ABS_REL = np.abs(np.remainder(_DR_REL + math.pi, 2.0 * math.pi) - math.pi)
_DR_ND = np.tile(np.array([4, 3, 2]), 16)
_TRAP_AHEAD: Final = PLAYER_SIZE + 0.2 * KICKABLE_MARGIN + BALL_SIZE  # 0.525
_DR_AHEAD = _DASH_D_NP[_DR_ND] + _TRAP_AHEAD
_BALL_DECAY_POW = BALL_DECAY ** np.arange(61)
_COS_100: Final = math.cos(100.0 * math.pi / 180.0)
# the same tables as plain floats for the per-candidate loop (values taken from the arrays)
_DR_REL16_F: Final[tuple[float, ...]] = tuple(_DR_REL16.tolist())
_DR_ABS_REL16: Final[tuple[float, ...]] = tuple(_DR_ABS_REL[::3].tolist())
_DR_ND3: Final[tuple[int, ...]] = tuple(_DR_ND[:3].tolist())
_DR_AHEAD3: Final[tuple[float, ...]] = tuple(_DR_AHEAD[:3].tolist())
_DR_FAC: Final[tuple[float, ...]] = (math.inf,) + tuple(
    ((1.0 - BALL_DECAY) / (1.0 - _BALL_DECAY_POW[1:])).tolist()
)  # (1 - decay) / (1 - decay^n): first speed per metre for a ball arriving after n cycles
_DR_CLEAR2: Final = 0.485 * 0.485
# per number of turns n_t (0-2): (n, drift factor _FP[n], trap distance, _DR_FAC[n]) for the
# dash counts 4, 3, 2, where n = 1 + n_t + dashes is the number of cycles until the trap
_DR_STEPS: Final[tuple[tuple[tuple[int, float, float, float], ...], ...]] = tuple(
    tuple((n, _FP[n], ahead, _DR_FAC[n]) for n, ahead in zip(ns, _DR_AHEAD3, strict=True))
    for ns in ([1 + n_t + nd for nd in _DR_ND3] for n_t in range(3))
)
_BALL_SPEED_MAX2: Final = BALL_SPEED_MAX * BALL_SPEED_MAX
_CAN_SHOOT_Y = np.linspace(-GOAL_HALF_WIDTH + 0.5, GOAL_HALF_WIDTH - 0.5, 14)
_CAN_SHOOT_Y_F: Final[tuple[float, ...]] = tuple(_CAN_SHOOT_Y.tolist())
_SHOOT_SPEED_STEPS = 0.3 * np.arange(6)
_SHOOT_SPEED_STEPS_F: Final[tuple[float, ...]] = tuple(_SHOOT_SPEED_STEPS.tolist())
_K24: Final[tuple[float, ...]] = tuple(float(k) for k in range(24))
_PREP_SPEED: Final = 2.5  # best first speed reachable after a preparatory kick (§4.6) [INF]


def _norm_angle(a: float) -> float:
    return math.remainder(a, _TWO_PI)


def _clip1(v: float) -> float:
    return -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


def _in_penalty_area(x: float, y: float, margin: float = 0.0) -> bool:
    return x >= PENALTY_AREA_X + margin and abs(y) <= PENALTY_AREA_HALF_WIDTH - margin


def _cycles_to_cover(dist: float) -> int:
    """Full-power dash cycles from rest to cover ``dist`` (librcsc cyclesToReachDistance)."""
    if dist <= 0.0:
        return 0
    return bisect_left(_DASH_D, dist)


def _open_angle(
    sx: float, sy: float, bot: float, top: float, opps: Sequence[tuple[float, float]], max_d: float
) -> float:
    """HFO's calcLargestOpenAngle: largest gap of [bot, top] left by opponents nearer than max_d."""
    blockers = []
    for ox, oy in opps:
        dx = ox - sx
        dy = oy - sy
        blockers.append((ox, oy, math.sqrt(dx * dx + dy * dy)))
    return _largest_gap(sx, sy, bot, top, blockers, max_d)


def _largest_gap(
    sx: float,
    sy: float,
    bot: float,
    top: float,
    blockers: Sequence[tuple[float, float, float]],
    max_d: float,
) -> float:
    """The widest part of [bot, top] left after cutting out each blocker (x, y, distance) nearer
    than ``max_d``, seen from (sx, sy) with half-width atan(OPEN_HALF_WIDTH / distance)."""
    intervals = [(bot, top)]
    for ox, oy, d in blockers:
        if d < max_d:
            phi = math.atan2(oy - sy, ox - sx)
            h = math.atan2(OPEN_HALF_WIDTH, d)
            lo = phi - h
            hi = phi + h
            split = []
            for a, b in intervals:
                if hi < a or lo > b:
                    split.append((a, b))
                else:
                    split.append((a, lo))
                    split.append((hi, b))
            intervals = split
    best = 0.0
    for a, b in intervals:
        if b - a > best:
            best = b - a
    return best


def _largest_gap2(bot: float, top: float, lo1: float, hi1: float, lo2: float, hi2: float) -> float:
    """:func:`_largest_gap` unrolled for two blockers already turned into angular cuts
    [lo, hi] (phi -+ atan(OPEN_HALF_WIDTH / distance)), applied in that order; a blocker that
    is not nearer than ``max_d`` is passed as the cut (inf, inf), which leaves every interval
    whole. Same splits, same subtractions, same result as the list version."""
    if hi1 < bot or lo1 > top:
        ivs: tuple[tuple[float, float], ...] = ((bot, top),)
    else:
        ivs = ((bot, lo1), (hi1, top))
    best = 0.0
    for a, b in ivs:
        if hi2 < a or lo2 > b:
            w = b - a
            if w > best:
                best = w
        else:
            w = lo2 - a
            if w > best:
                best = w
            w = b - hi2
            if w > best:
                best = w
    return best


def _turn_needed1(dx: float, dy: float, dist: float, ctrl: float, cb: float, sb: float) -> bool:
    """`HfoSim._turn_needed` for one element, (cb, sb) = (cos, sin) of the body angle."""
    dist = dist + 1e-9
    cos_err = (dx * cb + dy * sb) / dist
    r = ctrl / dist
    if r > 1.0:
        r = 1.0
    cos_tol = math.sqrt(1.0 - r * r)
    if cos_tol > _COS_12:
        cos_tol = _COS_12
    return cos_err < cos_tol


def _defender_home(bx: float, by: float) -> tuple[float, float]:
    """Home position of the field defender for the ball at (bx, by): piecewise linear in bx
    through the spec's samples (extrapolated at both ends) plus the fit's by-slopes (§5.2)."""
    k = 0 if bx <= _H2_BX[1] else 1
    f = (bx - _H2_BX[k]) / (_H2_BX[k + 1] - _H2_BX[k])
    hx = _H2_X[k] + f * (_H2_X[k + 1] - _H2_X[k]) + 0.008 * by
    hy = _H2_Y[k] + f * (_H2_Y[k + 1] - _H2_Y[k]) + 0.328 * by
    return hx, hy


# ----------------------------------------------------------------------------------------------
# Snapshot of a state
# ----------------------------------------------------------------------------------------------


def _zeros4() -> tuple[tuple[float, float], ...]:
    return ((0.0, 0.0),) * 4


@dataclass(frozen=True, kw_only=True)
class HfoState:
    """Every simulated quantity of one cycle (positions in m, velocities in m/cycle, radians).

    Player tuples are ordered offense 7, offense 11, goalie (unum 1), defender (unum 2).
    ``HfoEnv.snapshot()`` returns one; ``HfoEnv.set_state(state)`` installs one (tests, demos).
    """

    ball: tuple[float, float]
    """ball position (x, y)"""
    players: tuple[tuple[float, float], ...]
    """the 4 player positions"""
    ball_vel: tuple[float, float] = (0.0, 0.0)
    """ball velocity, already decayed (added to the position in the next cycle)"""
    player_vels: tuple[tuple[float, float], ...] = field(default_factory=_zeros4)
    """the 4 player velocities (already decayed)"""
    bodies: tuple[float, ...] = (0.0, 0.0, math.pi, math.pi)
    """the 4 body angles; defaults face the attacked goal (offense) and the offense (defense)"""
    stamina: tuple[float, ...] = (STAMINA_MAX,) * 4
    """the 4 staminas in [0, 8000]"""
    cycle: int = 0
    """cycles simulated since the trial was placed (the frames-per-trial clock)"""
    untouched: int = 0
    """cycles since any player was within 1.085 m of the ball (referee counter)"""
    take_time: int = 0
    """referee possession counter of the defense (CAPTURED at 2)"""
    last_action_ok: tuple[bool, bool] = (False, False)
    """each learner's previous action status (feature 22)"""
    tackle_frozen: tuple[int, ...] = (0, 0, 0, 0)
    """cycles each player stays frozen after a tackle"""
    status: int = 0
    """HfoStatus after this cycle (informational; ``set_state`` ignores it)"""


# ----------------------------------------------------------------------------------------------
# The simulator
# ----------------------------------------------------------------------------------------------

# what a pickle of HfoSim holds besides the unread random draws: every attribute `__init__`
# sets except the draw iterators `_u` / `_ublock`
_PICKLED: Final[tuple[str, ...]] = (
    "episode_limit",
    "untouched_limit",
    "shoot_fallback",
    "dribble_preprocess_wins",
    "noise",
    "rng",
    "bx",
    "by",
    "bvx",
    "bvy",
    "px",
    "py",
    "pvx",
    "pvy",
    "body",
    "stamina",
    "frozen",
    "t",
    "untouched",
    "take_time",
    "last_ok",
    "status",
    "since_catch",
    "stale_shot",
    "_dball",
    "_kick",
    "_reach",
    "_reach_x",
    "_reach_y",
)

# command kinds
_C_NONE, _C_DASH, _C_TURN, _C_KICK, _C_TACKLE, _C_CATCH = range(6)
_NO_CMD = (_C_NONE, 0.0, 0.0)


class HfoSim:
    """One half-field trial: the state, one `cycle()` of rcssserver, the 24 features per learner.

    Parameters
    ----------
    episode_limit : frames per trial; OUT_OF_TIME once more cycles than this have passed
    untouched_limit : OUT_OF_TIME once the ball was untouched for more cycles than this
    shoot_fallback : SHOOT with no interception-free course: re-kick the agent's last course
        ("stale", §4.3 item 6) or kick the best course ignoring interception
    dribble_preprocess_wins : let agent2d's preprocessing (strict shot / simultaneous kick)
        replace the dribble (False = the chain action's command survives, §4.5)
    noise : add rcssserver's ball, player, kick, turn and tackle noise
    rng : the only source of randomness (the env re-creates it on a seeded reset)
    """

    def __init__(
        self,
        *,
        episode_limit: int,
        untouched_limit: int,
        shoot_fallback: Literal["stale", "best_ignoring_interception"],
        dribble_preprocess_wins: bool,
        noise: bool,
        rng: np.random.Generator,
    ) -> None:
        self.episode_limit = episode_limit
        self.untouched_limit = untouched_limit
        self.shoot_fallback = shoot_fallback
        self.dribble_preprocess_wins = dribble_preprocess_wins
        self.noise = noise
        self.set_rng(rng)
        # state (fresh-server values)
        self.bx = self.by = self.bvx = self.bvy = 0.0
        self.px = [0.0] * 4
        self.py = [0.0] * 4
        self.pvx = [0.0] * 4
        self.pvy = [0.0] * 4
        self.body = [0.0, 0.0, _PI, _PI]
        self.stamina = [STAMINA_MAX] * 4
        self.frozen = [0] * 4
        self.t = 0
        self.untouched = 0
        self.take_time = 0
        self.last_ok = [False, False]
        self.status = _IN_GAME
        self.since_catch = 1000
        self.fresh_server()
        # per-cycle scratch (filled by _prepare)
        self._dball = [0.0] * 4
        self._kick = [False] * 4
        self._reach = [0] * 4
        self._reach_x = [0.0] * 4
        self._reach_y = [0.0] * 4

    # ------------------------------------------------------------------------------------------
    # randomness: one buffered stream of U[0, 1) drawn from the env's generator
    # ------------------------------------------------------------------------------------------

    def set_rng(self, rng: np.random.Generator) -> None:
        """Use ``rng`` from now on (drops the buffered draws of the previous generator)."""
        self.rng = rng
        self._start_stream([])

    def _start_stream(self, rest: list[float]) -> None:
        # `self._u()` returns the next U[0, 1): a builtin `__next__` over `rest`, then over
        # blocks of 4096 draws, each drawn from `self.rng` only when the previous one is used
        # up (so the generator's stream interleaves with `place()`'s draws exactly as
        # one-at-a-time buffering would); `_ublock` is the block being read
        self._ublock: Iterator[float] = iter(rest)
        blocks = chain((self._ublock,), iter(self._next_block, None))
        self._u: Callable[[], float] = chain.from_iterable(blocks).__next__

    def _next_block(self) -> Iterator[float]:
        self._ublock = iter(self.rng.random(4096).tolist())
        return self._ublock

    def __reduce__(self) -> tuple[Callable[[dict[str, Any]], HfoSim], tuple[dict[str, Any]]]:
        # rebuilt through __init__: the compiled class cannot be created without it
        return _unpickle_sim, (self.__getstate__(),)

    def __getstate__(self) -> dict[str, Any]:
        # pickle / deepcopy: the unread draws of the current block instead of the iterators;
        # attributes by name, as the compiled class (hfo_native) has no instance __dict__
        rest = list(self._ublock)
        self._start_stream(rest)  # reading them emptied the live block: restart from a copy
        state = {name: getattr(self, name) for name in _PICKLED}
        state["_ublock"] = rest
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        if "_ubuf" in state:  # pickled by the earlier one-draw-at-a-time buffer
            rest = state.pop("_ubuf")[state.pop("_ui") :]
        else:
            rest = state.pop("_ublock")
        for name in _PICKLED:
            setattr(self, name, state[name])
        self._start_stream(list(rest))

    def fresh_server(self) -> None:
        """Values a newly started server has: default body angles, default stale shot courses."""
        self.body = [0.0, 0.0, _PI, _PI]
        self.stale_shot = [(PITCH_HALF_LENGTH, 0.0, BALL_SPEED_MAX)] * 2

    # ------------------------------------------------------------------------------------------
    # reset and state access
    # ------------------------------------------------------------------------------------------

    def place(self) -> None:
        """Place ball and players by HFO's reset distribution (S§2.3); zero velocities.

        Body angles keep their values (rcssserver `place`); stamina is recovered.
        """
        rng = self.rng
        u = rng.random(9).tolist()  # plain floats: the same IEEE arithmetic, less overhead
        bx = u[0] * 0.2 * PITCH_HALF_LENGTH  # U[0, 10.5]
        by = (2.0 * u[1] - 1.0) * 0.8 * PITCH_HALF_WIDTH  # U[-27.2, 27.2]
        order = rng.permutation(len(_OFFSETS)).tolist()
        self.bx, self.by, self.bvx, self.bvy = bx, by, 0.0, 0.0
        for k in range(2):  # attacker k (connection order: unum 7 first) takes offset k
            ox, oy = _OFFSETS[order[k]]
            x = bx + 10.5 * (u[2 + 2 * k] + ox)
            y = by + 10.5 * (u[3 + 2 * k] + oy)
            self.px[k] = min(max(x, -0.1), PITCH_HALF_LENGTH)
            self.py[k] = min(max(y, -0.8 * PITCH_HALF_WIDTH), 0.8 * PITCH_HALF_WIDTH)
        self.px[_GOALIE], self.py[_GOALIE] = PITCH_HALF_LENGTH, 0.0
        self.px[_DEFENDER] = 42.0 + u[6] * 10.5  # U[42, 52.5]
        self.py[_DEFENDER] = (2.0 * u[7] - 1.0) * 0.8 * PITCH_HALF_WIDTH
        for i in range(4):
            self.pvx[i] = self.pvy[i] = 0.0
            self.stamina[i] = STAMINA_MAX
            self.frozen[i] = 0
        self.t = 0
        self.untouched = 0
        self.take_time = 0
        self.since_catch = 1000
        self.status = _IN_GAME

    def snapshot(self) -> HfoState:
        """The current state as an immutable :class:`HfoState`."""
        return HfoState(
            ball=(self.bx, self.by),
            ball_vel=(self.bvx, self.bvy),
            players=tuple(zip(self.px, self.py, strict=True)),
            player_vels=tuple(zip(self.pvx, self.pvy, strict=True)),
            bodies=tuple(self.body),
            stamina=tuple(self.stamina),
            cycle=self.t,
            untouched=self.untouched,
            take_time=self.take_time,
            last_action_ok=(self.last_ok[0], self.last_ok[1]),
            tackle_frozen=tuple(self.frozen),
            status=self.status,
        )

    def install(self, state: Any) -> None:
        """Copy ``state``, an :class:`HfoState`, into the simulator (validated by the caller).

        Typed ``Any``: the compiled core (``hfo_native``) has its own twin of the dataclass and
        would refuse the env's; only the fields are read.
        """
        self.bx, self.by = (float(v) for v in state.ball)
        self.bvx, self.bvy = (float(v) for v in state.ball_vel)
        for i in range(4):
            self.px[i], self.py[i] = (float(v) for v in state.players[i])
            self.pvx[i], self.pvy[i] = (float(v) for v in state.player_vels[i])
            self.body[i] = _norm_angle(float(state.bodies[i]))
            self.stamina[i] = float(state.stamina[i])
            self.frozen[i] = int(state.tackle_frozen[i])
        self.t = int(state.cycle)
        self.untouched = int(state.untouched)
        self.take_time = int(state.take_time)
        self.last_ok = [bool(state.last_action_ok[0]), bool(state.last_action_ok[1])]
        self.since_catch = 1000
        self.status = _IN_GAME

    def kickable(self, i: int) -> bool:
        """Feature 5 of learner ``i``: the ball within 1.030 m (client-side kickable)."""
        dx = self.bx - self.px[i]
        dy = self.by - self.py[i]
        return dx * dx + dy * dy < CLIENT_KICKABLE * CLIENT_KICKABLE

    def kickable_pair(self) -> tuple[bool, bool]:
        """(:meth:`kickable` of learner 0, of learner 1)."""
        bx, by = self.bx, self.by
        px, py = self.px, self.py
        dx = bx - px[0]
        dy = by - py[0]
        dx1 = bx - px[1]
        dy1 = by - py[1]
        return (
            dx * dx + dy * dy < _CLIENT_KICKABLE2,
            dx1 * dx1 + dy1 * dy1 < _CLIENT_KICKABLE2,
        )

    # ------------------------------------------------------------------------------------------
    # one cycle
    # ------------------------------------------------------------------------------------------

    def cycle(self, action0: int, action1: int) -> int:
        """Advance one server cycle with the learners' actions; returns the HfoStatus value.

        Order (§2): every player issues one body command computed from the state at the start
        of the cycle; kicks, tackles and the catch act on the ball; all objects move (accel
        capped, added, speed capped, noise, pos += vel, decay); ball-player collisions; the
        referee; stamina.
        """
        self._prepare()
        frozen = self.frozen
        cmds = (
            self._learner_cmd(0, action0),
            self._learner_cmd(1, action1),
            _NO_CMD if frozen[_GOALIE] else self._goalie_cmd(),
            _NO_CMD if frozen[_DEFENDER] else self._defender_cmd(),
        )
        prev_bx, prev_by = self.bx, self.by

        # --- body commands in player order (kicks first, then the tackle, then the catch,
        # which wins); the order matters: turns, kicks and tackles draw noise
        bax = bay = 0.0
        dash = [0.0, 0.0, 0.0, 0.0]
        for i, (kind, arg1, arg2) in enumerate(cmds):
            if kind == _C_DASH:
                dash[i] = arg1
            elif kind == _C_TURN:
                self._exec_turn(i, arg1)
            elif kind == _C_KICK:
                ax, ay = self._exec_kick(i, arg1, arg2)
                bax += ax
                bay += ay
            elif kind == _C_TACKLE:
                ax, ay = self._exec_tackle(i, arg1, arg2)
                bax += ax
                bay += ay
        caught = cmds[_GOALIE][0] == _C_CATCH and self._exec_catch()
        if caught:
            bax = bay = 0.0

        # --- movement
        self._move_ball(bax, bay)
        self._move_players(dash)

        # --- collisions (ball-player only; §2 makes player-player optional)
        self._collide()

        # --- referee, then stamina
        self.t += 1
        status = self._referee(prev_bx, prev_by)
        stamina = self.stamina
        for i in range(4):
            s = stamina[i] - dash[i] + STAMINA_INC_MAX
            stamina[i] = STAMINA_MAX if s > STAMINA_MAX else (0.0 if s < 0.0 else s)
            if frozen[i]:
                frozen[i] -= 1
        self.since_catch += 1
        self.status = status
        return status

    # ------------------------------------------------------------------------------------------
    # server side: commands, movement, collisions, referee
    # ------------------------------------------------------------------------------------------

    def _kick_rate(self, i: int) -> tuple[float, float, float]:
        """(kick rate, |ball bearing - body| in rad, gap = dist - 0.385) of player i [PLY kick]."""
        dx = self.bx - self.px[i]
        dy = self.by - self.py[i]
        dist = math.sqrt(dx * dx + dy * dy)
        dir_diff = abs(_norm_angle(math.atan2(dy, dx) - self.body[i])) if dist > 0 else 0.0
        gap = dist - PLAYER_SIZE - BALL_SIZE
        rate = KICK_POWER_RATE * (1.0 - 0.25 * dir_diff / _PI - 0.25 * gap / KICKABLE_MARGIN)
        return rate, dir_diff, gap

    def _exec_kick(self, i: int, ax: float, ay: float) -> tuple[float, float]:
        """Server kick: (ax, ay) is the client's wanted acceleration; returns the real one."""
        dx = self.bx - self.px[i]
        dy = self.by - self.py[i]
        if dx * dx + dy * dy > KICKABLE_AREA * KICKABLE_AREA:
            return 0.0, 0.0
        rate, dir_diff, gap = self._kick_rate(i)
        mag = math.sqrt(ax * ax + ay * ay)
        if mag <= 0.0 or rate <= 0.0:
            return 0.0, 0.0
        power = min(MAX_POWER, mag / rate)
        scale = power * rate / mag
        ax *= scale
        ay *= scale
        if self.noise:
            pos_rate = 0.5 + 0.25 * (dir_diff / _PI + gap / KICKABLE_MARGIN)
            speed = math.sqrt(self.bvx * self.bvx + self.bvy * self.bvy)
            speed_rate = 0.5 + 0.5 * speed / (BALL_SPEED_MAX * BALL_DECAY)
            r = self._u() * KICK_RAND * (power / MAX_POWER) * (pos_rate + speed_rate)
            th = (2.0 * self._u() - 1.0) * _PI
            ax += r * math.cos(th)
            ay += r * math.sin(th)
        return ax, ay

    def _exec_turn(self, i: int, moment: float) -> None:
        moment = moment if moment < _PI else _PI  # max(-pi, min(pi, moment))
        moment = moment if moment > -_PI else -_PI
        if moment == 0.0:
            return
        speed = math.sqrt(self.pvx[i] ** 2 + self.pvy[i] ** 2)
        noise = 1.0 + (2.0 * self._u() - 1.0) * PLAYER_RAND if self.noise else 1.0
        body = self.body
        body[i] = math.remainder(body[i] + moment * noise / (1.0 + INERTIA_MOMENT * speed), _TWO_PI)

    def tackle_probability(self, i: int, foul: bool) -> float:
        """Tackle success probability of player i now (§2 Tackle; foul exponent if it applies)."""
        dx = self.bx - self.px[i]
        dy = self.by - self.py[i]
        c = math.cos(self.body[i])
        s = math.sin(self.body[i])
        fx = dx * c + dy * s
        fy = -dx * s + dy * c
        if fx <= 0.0:  # tackle_back_dist 0
            return 0.0
        exponent = FOUL_EXPONENT if foul and self._attacker_in_kick_range() else TACKLE_EXPONENT
        p = 1.0 - ((fx / TACKLE_DIST) ** exponent + (abs(fy) / TACKLE_WIDTH) ** exponent)
        return p if p > 0.0 else 0.0

    def _attacker_in_kick_range(self) -> bool:
        for k in (0, 1):
            dx = self.bx - self.px[k]
            dy = self.by - self.py[k]
            if dx * dx + dy * dy <= KICKABLE_AREA * KICKABLE_AREA:
                return True
        return False

    def _exec_tackle(self, i: int, rel_dir: float, foul: float) -> tuple[float, float]:
        prob = self.tackle_probability(i, bool(foul))
        foul_applies = bool(foul) and self._attacker_in_kick_range()
        self.frozen[i] = 0 if foul_applies else TACKLE_CYCLES
        if prob <= 0.0 or self._u() >= prob:
            return 0.0, 0.0
        body = self.body[i]
        bearing = abs(_norm_angle(math.atan2(self.by - self.py[i], self.bx - self.px[i]) - body))
        eff_power = MAX_POWER * (1.0 - abs(rel_dir) / _PI)
        mag = eff_power * TACKLE_POWER_RATE * (1.0 - 0.5 * bearing / _PI)
        ang = body + rel_dir
        ax = mag * math.cos(ang)
        ay = mag * math.sin(ang)
        if self.noise:
            r = self._u() * TACKLE_RAND_FACTOR * KICK_RAND * eff_power / MAX_POWER
            th = (2.0 * self._u() - 1.0) * _PI
            ax += r * math.cos(th)
            ay += r * math.sin(th)
        return ax, ay

    def _exec_catch(self) -> bool:
        """Goalie catch: ball within 1.2 m and in the penalty area -> ball stopped, goalie by it."""
        g = _GOALIE
        dx = self.bx - self.px[g]
        dy = self.by - self.py[g]
        dist = math.sqrt(dx * dx + dy * dy)
        if dist > CATCHABLE_AREA_LENGTH or self.since_catch <= CATCH_BAN_CYCLES:
            return False
        if not _in_penalty_area(self.bx, self.by, -BALL_SIZE):
            return False
        self.bvx = self.bvy = 0.0
        if dist > 0.6:
            self.px[g] = self.bx - dx / dist * 0.6
            self.py[g] = self.by - dy / dist * 0.6
        self.pvx[g] = self.pvy[g] = 0.0
        self.since_catch = 0
        return True

    def _move_ball(self, ax: float, ay: float) -> None:
        vx, vy = self.bvx, self.bvy
        if ax or ay:
            a = math.sqrt(ax * ax + ay * ay)
            if a > BALL_ACCEL_MAX:
                ax *= BALL_ACCEL_MAX / a
                ay *= BALL_ACCEL_MAX / a
            vx += ax
            vy += ay
            s = math.sqrt(vx * vx + vy * vy)
            if s > BALL_SPEED_MAX:
                vx *= BALL_SPEED_MAX / s
                vy *= BALL_SPEED_MAX / s
        if self.noise and (vx or vy):
            u = self._u
            r = u() * BALL_RAND * math.sqrt(vx * vx + vy * vy)
            th = (2.0 * u() - 1.0) * _PI
            vx += r * math.cos(th)
            vy += r * math.sin(th)
        self.bx += vx
        self.by += vy
        self.bvx = vx * BALL_DECAY
        self.bvy = vy * BALL_DECAY

    def _move_players(self, dash: Sequence[float]) -> None:
        """Move the 4 players in index order with dash powers ``dash`` (0 = no dash)."""
        px, py, pvx, pvy, body = self.px, self.py, self.pvx, self.pvy, self.body
        noise = self.noise
        u = self._u
        for i in range(4):
            vx = pvx[i]
            vy = pvy[i]
            power = dash[i]
            if power > 0.0:
                a = DASH_POWER_RATE * power  # effort 1 (stamina ignored, §2)
                b = body[i]
                vx += a * math.cos(b)
                vy += a * math.sin(b)
                s = math.sqrt(vx * vx + vy * vy)
                if s > PLAYER_SPEED_MAX:
                    vx *= PLAYER_SPEED_MAX / s
                    vy *= PLAYER_SPEED_MAX / s
            if noise and (vx or vy):
                r = u() * PLAYER_RAND * math.sqrt(vx * vx + vy * vy)
                th = (2.0 * u() - 1.0) * _PI
                vx += r * math.cos(th)
                vy += r * math.sin(th)
            px[i] += vx
            py[i] += vy
            pvx[i] = vx * PLAYER_DECAY
            pvy[i] = vy * PLAYER_DECAY

    def _collide(self) -> None:
        """Ball and player closer than 0.385: both pushed to touching distance about their
        midpoint, both velocities times -0.1 [STD collisions]."""
        bx, by = self.bx, self.by
        px, py = self.px, self.py
        for i in range(4):
            dx = bx - px[i]
            dy = by - py[i]
            d2 = dx * dx + dy * dy
            if d2 >= _COLLISION_BALL2:
                continue
            d = math.sqrt(d2)
            if d > 0.0:
                ux, uy = dx / d, dy / d
            else:
                ux, uy = math.cos(self.body[i]), math.sin(self.body[i])
            mx = 0.5 * (bx + px[i])
            my = 0.5 * (by + py[i])
            half = 0.5 * COLLISION_BALL
            bx, by = mx + ux * half, my + uy * half
            px[i], py[i] = mx - ux * half, my - uy * half
            self.bvx *= -0.1
            self.bvy *= -0.1
            self.pvx[i] *= -0.1
            self.pvy[i] *= -0.1
        self.bx, self.by = bx, by

    def _referee(self, prev_bx: float, prev_by: float) -> int:
        """HFORef after movement (§6), tests in order: goal, out of bounds, captured, time."""
        bx, by = self.bx, self.by
        # 1. GOAL [REF crossGoalLine]: crossed x = 52.585 between the posts (+ post radius)
        if prev_bx <= GOAL_TEST_X < bx and not (
            abs(prev_by) > GOAL_TEST_HALF_WIDTH and prev_bx > PITCH_HALF_LENGTH
        ):
            grad = (by - prev_by) / (bx - prev_bx)
            if abs(prev_by + grad * (GOAL_TEST_X - prev_bx)) <= GOAL_TEST_HALF_WIDTH:
                return _GOAL
        # 2. OUT_OF_BOUNDS on the previous ball position (fires one cycle late)
        if prev_bx < 0.0 or prev_bx > PITCH_HALF_LENGTH or abs(prev_by) > PITCH_HALF_WIDTH:
            return _OUT_OF_BOUNDS
        # 3. CAPTURED: the defense held the ball for TURNOVER_TIME = 2 cycles
        if self.take_time >= 2:
            return _CAPTURED
        # 4. OUT_OF_TIME
        if self.untouched > self.untouched_limit or self.t > self.episode_limit:
            return _OUT_OF_TIME
        # 5. counters: scan offense 7, 11, then goalie, defender
        self.untouched += 1
        offense_poss = False
        r2 = _KICKABLE_AREA2
        px, py = self.px, self.py
        for i in range(4):
            dx = bx - px[i]
            dy = by - py[i]
            if dx * dx + dy * dy < r2:
                self.untouched = 0
                if i < 2:
                    offense_poss = True
                else:
                    offense_poss = False
                    self.take_time += 1
                    if i == _GOALIE:
                        return _CAPTURED
                    break
        if offense_poss:
            self.take_time = 0
        return _IN_GAME

    # ------------------------------------------------------------------------------------------
    # client side: shared world model of this cycle
    # ------------------------------------------------------------------------------------------

    def _prepare(self) -> None:
        """The shared world model of this cycle: each player's ball distance, client-side
        kickability and reach-cycle estimate (§4.1) with its intercept point.

        Reach cycle: the first t in [0, 50] at which the distance from the player's drift
        point to the ball, minus the control radius, is covered by t - n_turn full dashes from
        rest (_NEVER if none). The heading test compares cosines (no trigonometry in the loop)
        and runs only when t full dashes would suffice.

        Speed-ups that cannot change the answer: an unreachable ball is recognised up front
        (the ball heading straight at the player at full speed); a t is skipped without the
        distance when a lower bound of the distance already rules it out (the projection of
        the ball-to-drift-point vector on the initial player-to-ball direction, minus c_max
        and a 1e-9 m margin against rounding); and the scan starts at a bisected t before
        which that skip test surely passes (tabulated for the ball's speed away from the
        player, rounded down).
        """
        bx, by, bvx, bvy = self.bx, self.by, self.bvx, self.bvy
        px, py, pvx, pvy, body = self.px, self.py, self.pvx, self.pvy, self.body
        dball, kick = self._dball, self._kick
        reach, reach_x, reach_y = self._reach, self._reach_x, self._reach_y
        dash_d = _DASH_D
        f_ball = _FB
        f_player = _FP
        c_field = _C_FIELD
        bspeed = math.sqrt(bvx * bvx + bvy * bvy)
        never_dash = dash_d[_HORIZON] + bspeed * f_ball[_HORIZON]
        for i in range(4):
            x = px[i]
            y = py[i]
            ddx = bx - x
            ddy = by - y
            d2 = ddx * ddx + ddy * ddy
            d0 = dball[i] = math.sqrt(d2)
            kick[i] = d2 < _CLIENT_KICKABLE2
            vx = pvx[i]
            vy = pvy[i]
            goalie = i == _GOALIE
            c_max = CATCHABLE_AREA_LENGTH if goalie else c_field
            speed = math.sqrt(vx * vx + vy * vy)
            # unreachable: D(t) + ball travel(t) never covers d0 - control - own drift
            need0 = d0 - c_max - speed * _FP_INF
            if need0 > 0.0 and never_dash < need0:
                reach[i] = _NEVER
                reach_x[i] = bx + bvx * f_ball[_HORIZON]
                reach_y[i] = by + bvy * f_ball[_HORIZON]
                continue
            # skip test: dash_d[t] < skip0 + b_away * fb - v_away * fp  =>  dash_d[t] < dist - c
            lo = 0
            if d0 > 0.0:
                b_away = (bvx * ddx + bvy * ddy) / d0
                v_away = (vx * ddx + vy * ddy) / d0
                skip0 = d0 - c_max - 1e-9
                # every t before the first with D(t) - b_away * fb(t) >= skip0 - max(v_away,
                # 0) / 0.6 passes the skip test; that first t is found in the table of a grid
                # value q <= b_away (a start at most as late: rounding is monotone)
                bound = skip0 - (v_away * _FP_INF if v_away > 0.0 else 0.0)
                if bound > 0.0:
                    k = int((b_away - _LO_Q[0]) * _LO_STEPS_PER_MPS)
                    if k >= len(_LO_Q):
                        k = len(_LO_Q) - 1
                    if k > 0 and _LO_Q[k] > b_away:
                        k -= 1
                    if k >= 0 and _LO_Q[k] <= b_away:  # else (a ball faster than any kick): 0
                        lo = bisect_left(_LO_TABLES[k], bound, 0, _HORIZON)
            else:
                b_away = v_away = 0.0
                skip0 = -_INF
            b = body[i]
            cb = math.cos(b)
            sb = math.sin(b)
            cos_max_turn = math.cos(_PI / (1.0 + INERTIA_MOMENT * speed))
            c = c_field
            c2 = c * c
            for t in range(lo, _HORIZON + 1):
                fb = f_ball[t]
                fp = f_player[t]
                dash = dash_d[t]
                if dash < skip0 + b_away * fb - v_away * fp:
                    continue
                tx = bx + bvx * fb
                ty = by + bvy * fb
                dx = tx - x - vx * fp
                dy = ty - y - vy * fp
                d2 = dx * dx + dy * dy
                if goalie:
                    if tx >= PENALTY_AREA_X and abs(ty) <= PENALTY_AREA_HALF_WIDTH:
                        c = CATCHABLE_AREA_LENGTH
                    else:
                        c = c_field
                    c2 = c * c
                if d2 <= c2:
                    break
                dist = math.sqrt(d2)
                need = dist - c
                if dash < need:
                    continue
                cos_err = (dx * cb + dy * sb) / dist
                r = c / dist
                cos_tol = math.sqrt(1.0 - r * r)  # cos(max(12 deg, asin(c / dist)))
                if cos_tol > _COS_12:
                    cos_tol = _COS_12
                if cos_err >= cos_tol:
                    k = t
                elif cos_err >= cos_max_turn:
                    k = t - 1
                else:
                    k = t - 2
                if k > 0 and dash_d[k] >= need:
                    break
            else:
                reach[i] = _NEVER
                reach_x[i] = bx + bvx * f_ball[_HORIZON]
                reach_y[i] = by + bvy * f_ball[_HORIZON]
                continue
            reach[i] = t
            reach_x[i] = tx
            reach_y[i] = ty

    def _ball_at(self, t: int) -> tuple[float, float]:
        t = 0 if t < 0 else (_HORIZON if t > _HORIZON else t)
        fb = _FB[t]
        return self.bx + self.bvx * fb, self.by + self.bvy * fb

    def _offside_line(self) -> float:
        """max(ball x, the second-last defender's x) (§4.2)."""
        px = self.px
        gx, dx = px[_GOALIE], px[_DEFENDER]
        second_last = dx if dx < gx else gx
        bx = self.bx
        return second_last if second_last > bx else bx

    # --- basic body behaviours (return command tuples) -----------------------------------------

    def _turn_to(self, i: int, tx: float, ty: float) -> tuple[int, float, float]:
        err = math.remainder(math.atan2(ty - self.py[i], tx - self.px[i]) - self.body[i], _TWO_PI)
        if abs(err) < _DEG:
            return _NO_CMD
        speed = math.sqrt(self.pvx[i] ** 2 + self.pvy[i] ** 2)
        return (_C_TURN, err * (1.0 + INERTIA_MOMENT * speed), 0.0)

    def _go_to(
        self, i: int, tx: float, ty: float, dist_thr: float, power: float, stop: float = 0.0
    ) -> tuple[int, float, float] | None:
        """Body_GoToPoint stand-in (§4.1): turn if the heading error is too large, else dash
        (power reduced to stop ``stop`` m short of the target); None once within dist_thr."""
        pvx = self.pvx[i]
        pvy = self.pvy[i]
        dx = tx - (self.px[i] + pvx)
        dy = ty - (self.py[i] + pvy)
        dist = math.sqrt(dx * dx + dy * dy)
        if dist - stop < dist_thr:
            return None
        err = math.remainder(math.atan2(dy, dx) - self.body[i], _TWO_PI)
        tol = math.atan2(dist_thr, dist)
        if abs(err) > (tol if tol > _DEG_12 else _DEG_12):
            speed = math.sqrt(pvx**2 + pvy**2)
            return (_C_TURN, err * (1.0 + INERTIA_MOMENT * speed), 0.0)
        p = (dist * math.cos(err) - stop) / DASH_POWER_RATE
        p = power if p > power else p
        if p <= 0.0:
            return _NO_CMD
        return (_C_DASH, p, 0.0)

    def _intercept(self, i: int, power: float = MAX_POWER) -> tuple[int, float, float]:
        """Run to the intercept point, stopping about 0.55 m short of the ball's track."""
        cmd = self._go_to(i, self._reach_x[i], self._reach_y[i], 0.3, power, stop=0.55)
        if cmd is None or cmd is _NO_CMD:
            return self._turn_to(i, self.bx, self.by)
        return cmd

    def _kick_to(self, i: int, vx: float, vy: float) -> tuple[int, float, float]:
        """A kick that gives the ball the velocity (vx, vy) (wanted acceleration v - v_ball)."""
        return (_C_KICK, vx - self.bvx, vy - self.bvy)

    def _max_accel(self, i: int) -> float:
        rate = self._kick_rate(i)[0]
        return max(0.0, min(BALL_ACCEL_MAX, MAX_POWER * rate))

    def _smart_kick(
        self, i: int, ux: float, uy: float, speed: float, thr: float
    ) -> tuple[int, float, float]:
        """SmartKick (§4.6): kick at min(speed, one-step max) if that max reaches thr * speed
        (capped at the ~2.5 m/cycle a prepared ball allows), else a preparatory kick that puts
        the ball about 0.55 m in front of the player's next position."""
        a_max = self._max_accel(i)
        bvx, bvy = self.bvx, self.bvy
        p = ux * bvx + uy * bvy
        disc = p * p - (bvx * bvx + bvy * bvy) + a_max * a_max
        s_max = min(BALL_SPEED_MAX, p + math.sqrt(disc)) if disc >= 0.0 else 0.0
        if s_max >= thr * min(speed, _PREP_SPEED):
            s = min(speed, s_max)
            return self._kick_to(i, s * ux, s * uy)
        b = self.body[i]
        tx = self.px[i] + self.pvx[i] + 0.55 * math.cos(b)
        ty = self.py[i] + self.pvy[i] + 0.55 * math.sin(b)
        ax = tx - self.bx - bvx
        ay = ty - self.by - bvy
        a = math.sqrt(ax * ax + ay * ay)
        if a > a_max > 0.0:
            ax *= a_max / a
            ay *= a_max / a
        return (_C_KICK, ax, ay)

    def _hold(self, i: int, opponents: Sequence[int]) -> tuple[int, float, float]:
        """Body_HoldBall stand-in (§4.5): keep the ball 0.7 m from the player's next position on
        the side away from the nearest opponent; a turn toward the goal if it is already there."""
        nx = self.px[i] + self.pvx[i]
        ny = self.py[i] + self.pvy[i]
        j = min(opponents, key=lambda k: (self.px[k] - nx) ** 2 + (self.py[k] - ny) ** 2)
        ax = nx - self.px[j]
        ay = ny - self.py[j]
        a = math.sqrt(ax * ax + ay * ay)
        if a > 0.0:
            hx, hy = nx + 0.7 * ax / a, ny + 0.7 * ay / a
        else:
            hx, hy = nx + 0.7 * math.cos(self.body[i]), ny + 0.7 * math.sin(self.body[i])
        ex = self.bx + self.bvx - hx
        ey = self.by + self.bvy - hy
        if ex * ex + ey * ey < 0.04:
            goal_x = PITCH_HALF_LENGTH if i < 2 else 0.0
            return self._turn_to(i, goal_x, 0.0)
        kx = hx - self.bx - self.bvx
        ky = hy - self.by - self.bvy
        k = math.sqrt(kx * kx + ky * ky)
        a_max = self._max_accel(i)
        if k > a_max > 0.0:
            kx *= a_max / k
            ky *= a_max / k
        return (_C_KICK, kx, ky)

    # --- learners ------------------------------------------------------------------------------

    def _learner_cmd(self, i: int, action: int) -> tuple[int, float, float]:
        """The command of learner i for one HFO high-level action; sets feature 22's status."""
        kickable = self._kick[i]
        if action == MOVE:
            self.last_ok[i] = True
            return self._move(i)
        if action == NOOP:
            self.last_ok[i] = False
            return _NO_CMD
        if not kickable:  # SHOOT / PASS / DRIBBLE without the ball issue no command
            self.last_ok[i] = False
            return _NO_CMD
        self.last_ok[i] = True
        if action == SHOOT:
            return self._shoot(i)
        if action == PASS:
            return self._pass(i)
        return self._dribble(i)

    def _move(self, i: int) -> tuple[int, float, float]:
        """Bhv_BasicMove (§4.2): intercept when fastest enough, else the formation position."""
        mate = 1 - i
        r = self._reach
        self_min = r[i]
        rg, rd = r[_GOALIE], r[_DEFENDER]
        opp_min = rd if rd < rg else rg
        mate_kicks = self._kick[mate]
        if (
            self_min < _NEVER
            and not mate_kicks
            and (self_min <= 3 or (self_min <= r[mate] and self_min < opp_min + 3))
        ):
            return self._intercept(i)
        # --- formation: home position of the ball at the ball step, offside-clipped
        # (min / max written as comparisons that pick the same operand as the builtins)
        t = min(r)  # >= 0; the ball at step t (_ball_at)
        fb = _FB[t if t < _HORIZON else _HORIZON]
        bx, by = self.bx, self.by
        bsx = bx + self.bvx * fb
        bsy = by + self.bvy * fb
        if i == 1:  # unum 11, CenterForward
            hx = 0.644 * bsx + 13.5
            hy = 0.55 * bsy - 0.2
        else:  # unum 7, OffensiveHalf
            hx = 0.761 * bsx + 0.134 * bsy - 0.3
            hy = 0.079 * bsx + 0.442 * bsy - 12.3
        px = self.px
        gx, dfx = px[_GOALIE], px[_DEFENDER]  # offside line (_offside_line)
        second_last = dfx if dfx < gx else gx
        line = second_last if second_last > bx else bx
        cap = (bsx if bsx > line else line) - 1.0
        if cap < hx:
            hx = cap
        if 0.0 > hx:
            hx = 0.0
        if PITCH_HALF_LENGTH - 1.0 < hx:
            hx = PITCH_HALF_LENGTH - 1.0
        if -PITCH_HALF_WIDTH + 1.0 > hy:
            hy = -PITCH_HALF_WIDTH + 1.0
        if PITCH_HALF_WIDTH - 1.0 < hy:
            hy = PITCH_HALF_WIDTH - 1.0
        dball = self._dball[i]
        if mate_kicks and dball < 20.0:
            power = 49.5
        elif px[i] > line:
            power = 100.0
        else:
            power = 76.5
        thr = 0.1 * dball
        cmd = self._go_to(i, hx, hy, thr if thr > 1.0 else 1.0, power)
        return self._turn_to(i, bx, by) if cmd is None else cmd

    # --- SHOOT (§4.3) --------------------------------------------------------------------------

    def _course_check(
        self,
        ux: np.ndarray,
        uy: np.ndarray,
        speeds: np.ndarray,
        dists: np.ndarray,
        *,
        defender_zone: bool,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Interception test of ball courses (§4.3 item 3), broadcast over courses.

        ``ux, uy`` (n, 1) unit directions, ``speeds`` (n, m) first speeds, ``dists`` (n, 1)
        distances to the end point. Returns (valid, safe, goalie_never, defender_never), (n, m).
        """
        ratio = 0.06 * dists / speeds
        valid = ratio < 1.0
        n_b = np.where(valid, np.ceil(np.log(np.where(valid, 1.0 - ratio, 1.0)) / _LOG_DECAY), 0)
        n_max = int(min(n_b.max(initial=1), _HORIZON))
        if n_max <= 1:
            ones = np.ones_like(valid)
            return valid, valid.copy(), ones, ones
        c = np.arange(1, n_max)
        fb = _FB_NP[1:n_max]
        fp = _FP_NP[1:n_max]
        travel = speeds[..., None] * fb  # (n, m, C)
        bxs = self.bx + ux[..., None] * travel
        bys = self.by + uy[..., None] * travel
        active = c < n_b[..., None]
        in_pa = (bxs >= PENALTY_AREA_X) & (np.abs(bys) <= PENALTY_AREA_HALF_WIDTH)
        # goalie: catches if steps <= c (penalty area) or <= c - 1 outside
        g = _GOALIE
        gx = self.px[g] + self.pvx[g] * fp
        gy = self.py[g] + self.pvy[g] * fp
        gdx = bxs - gx
        gdy = bys - gy
        gd = np.sqrt(gdx * gdx + gdy * gdy)
        ctrl = np.where(in_pa, CATCHABLE_AREA_LENGTH, KICKABLE_AREA)
        # agent2d's steps = n_dash + 2 * turn (n_dash = bisect_left(D, cover) full-power dash
        # cycles, turn: heading error beyond max(12 deg, asin(ctrl / dist))) is only compared
        # with step counts k, so `steps <= k` is tested as `cover <= D[k - 2 * turn]` (the
        # same truth value, no search; _DX_PAD is D padded with -inf / +inf)
        g_cover = gd - 0.9 * (ctrl + 0.15)
        g_turn = self._turn_needed(gdx, gdy, gd, ctrl, self.body[g])
        # catch: steps <= c (penalty area) or <= c - 1 outside; catch or may-catch: steps <=
        # c + 1 in the penalty area, <= c - 1 outside
        k_g = (c + (_DX_OFF - 1)) + in_pa - 2 * g_turn
        catch = active & (g_cover <= _DX_PAD[k_g])
        g_any = active & (g_cover <= _DX_PAD[k_g + in_pa])
        # field defender: intercepts if steps <= c - 1 or already within reach; may if <= c + 1
        d = _DEFENDER
        dpx, dpy = self.px[d], self.py[d]
        rel_x = dpx - self.bx
        rel_y = dpy - self.by
        ahead = (rel_x * ux + rel_y * uy) >= 0.0  # within 90 deg of the course
        if defender_zone:
            ahead = ahead & (dpx >= 6.0) & (abs(dpy) <= PENALTY_AREA_HALF_WIDTH)
        if not ahead.any():  # considered nowhere: no interception, never reaches
            caught = catch.any(-1)
            return valid, valid & ~caught, ~g_any.any(-1), np.ones_like(caught)
        ddx = bxs - (dpx + self.pvx[d] * fp)
        ddy = bys - (dpy + self.pvy[d] * fp)
        dd = np.sqrt(ddx * ddx + ddy * ddy)
        d_cover = dd - 0.8 * KICKABLE_AREA
        k_d = (c + (_DX_OFF - 1)) - 2 * self._turn_needed(ddx, ddy, dd, KICKABLE_AREA, self.body[d])
        considered = active & ahead[..., None]
        in_reach = dd <= KICKABLE_AREA
        inter = considered & ((d_cover <= _DX_PAD[k_d]) | in_reach)
        d_any = considered & ((d_cover <= _DX_PAD[k_d + 2]) | in_reach)
        caught = (catch | inter).any(-1)
        g_never = ~g_any.any(-1)
        d_never = ~d_any.any(-1)
        return valid, valid & ~caught, g_never, d_never

    @staticmethod
    def _turn_needed(
        dx: np.ndarray, dy: np.ndarray, dist: np.ndarray, ctrl: np.ndarray | float, body: float
    ) -> np.ndarray:
        """agent2d's turn test before dashing to a point: the heading error exceeds
        max(12 deg, asin(ctrl / dist)), compared through cosines (one turn costs 2 steps)."""
        dist = dist + 1e-9
        cos_err = (dx * math.cos(body) + dy * math.sin(body)) / dist
        r = np.minimum(1.0, ctrl / dist)
        cos_tol = np.minimum(_COS_12, np.sqrt(1.0 - r * r))
        return cos_err < cos_tol

    def shoot_course(self, i: int) -> tuple[float, float, float] | None:
        """ShootGenerator (§4.3): the best interception-free (target x, target y, first speed),
        or None when every course can be intercepted."""
        return self._shoot_search(i, want_any=False)[0]

    def _shoot_search(
        self, i: int, *, want_any: bool
    ) -> tuple[tuple[float, float, float] | None, tuple[float, float, float] | None]:
        """(best interception-free course or None, best valid course ignoring interception if
        ``want_any`` else None), each (target x, target y, first speed)."""
        bx, by, bvx, bvy = self.bx, self.by, self.bvx, self.bvy
        post = GOAL_HALF_WIDTH
        dp_l = math.hypot(PITCH_HALF_LENGTH - bx, -post - by)
        dp_r = math.hypot(PITCH_HALF_LENGTH - bx, post - by)
        y_l = -post + min(1.5, 0.6 + 0.042 * dp_l)
        y_r = post - min(1.5, 0.6 + 0.042 * dp_r)
        # 25 target points, first speeds: plain floats, element by element as numpy would
        # (np.linspace = arange * step + start with the last point = stop; np.minimum /
        # np.maximum written as comparisons that keep the same operand)
        step = (y_r - y_l) / 24
        ty_l = [k * step + y_l for k in _K24] + [y_r]
        dx = PITCH_HALF_LENGTH - bx
        a_max = self._max_accel(i)
        a_max2 = a_max * a_max
        bv2 = bvx * bvx + bvy * bvy
        d_l, ux_l, uy_l, s1_l, v0_l = [], [], [], [], []
        for t_y in ty_l:
            dy = t_y - by
            dist = math.sqrt(dx * dx + dy * dy)
            u_x = dx / dist
            u_y = dy / dist
            p = u_x * bvx + u_y * bvy
            disc = p * p - bv2 + a_max2
            if disc >= 0:
                s1 = p + math.sqrt(disc)
                s1 = s1 if s1 < BALL_SPEED_MAX else BALL_SPEED_MAX
            else:
                s1 = 0.0
            v0 = 0.06 * (dist + 5.0)
            v0 = s1 if s1 > v0 else v0
            v0 = 1.5 if 1.5 > v0 else v0
            v0 = BALL_SPEED_MAX if v0 > BALL_SPEED_MAX else v0
            d_l.append(dist)
            ux_l.append(u_x)
            uy_l.append(u_y)
            s1_l.append(s1)
            v0_l.append(v0)
        n_speeds = 1 + int((BALL_SPEED_MAX + 1e-9 - min(v0_l)) / 0.3)
        steps = _SHOOT_SPEED_STEPS_F[:n_speeds]  # +0.3 steps up to 3.0 (§4.3 item 2)
        if not want_any:
            # nearly every shot from afar can be intercepted: prove that course by course
            # (early exits) before the vectorised search, which is needed only to rank
            courses = []
            for u_x, u_y, v0, dist in zip(ux_l, uy_l, v0_l, d_l, strict=True):
                for st in steps:
                    sp = v0 + st
                    if sp <= BALL_SPEED_MAX + 1e-9:
                        sp = sp if sp <= BALL_SPEED_MAX else BALL_SPEED_MAX
                        courses.append((u_x, u_y, sp, dist))
            if not any(self._courses_safe(courses, defender_zone=True, first_only=True)):
                return None, None
        raw = [[v0 + st for st in steps] for v0 in v0_l]
        ty = np.array(ty_l)[:, None]
        d = np.array(d_l)[:, None]
        ux = np.array(ux_l)[:, None]
        uy = np.array(uy_l)[:, None]
        s1a = np.array(s1_l)[:, None]
        speeds = np.array(raw)
        in_range = speeds <= BALL_SPEED_MAX + 1e-9
        speeds = np.minimum(speeds, BALL_SPEED_MAX)
        valid, safe, g_never, d_never = self._course_check(ux, uy, speeds, d, defender_zone=True)
        valid &= in_range
        safe &= in_range
        any_safe = bool(safe.any())
        if not (any_safe or want_any):
            return None, None  # nothing to rank
        score = 1.0 + 50.0 * (speeds <= s1a + 1e-9) + 100.0 * g_never + 100.0 * d_never
        g_angle = math.atan2(self.py[_GOALIE] - by, self.px[_GOALIE] - bx)
        delta = np.abs(np.remainder(np.arctan2(uy, ux) - g_angle + _PI, _TWO_PI) - _PI) / _DEG
        sigma = np.where(g_never, 1.0, 10.0)
        score = score * (1.0 - np.exp(-(delta**2) / (2.0 * sigma**2)))
        score = score * np.where(
            d > 8.0, np.exp(-(np.maximum(0.0, np.abs(ty) - 4.0) ** 2) / (2.0 * 5.51**2)), 1.0
        )
        best_safe = best_any = None
        if any_safe:
            k = int(np.argmax(np.where(safe, score, -1.0)))
            r, m = divmod(k, speeds.shape[1])
            best_safe = (PITCH_HALF_LENGTH, float(ty[r, 0]), float(speeds[r, m]))
        if want_any:
            k = int(np.argmax(np.where(valid, score, -1.0)))
            r, m = divmod(k, speeds.shape[1])
            best_any = (PITCH_HALF_LENGTH, float(ty[r, 0]), float(speeds[r, m]))
        return best_safe, best_any

    def _shoot(self, i: int) -> tuple[int, float, float]:
        best_safe, best_any = self._shoot_search(i, want_any=self.shoot_fallback != "stale")
        if best_safe is not None:
            course = best_safe
            self.stale_shot[i] = course
        elif self.shoot_fallback == "stale":
            # the empty-container dereference re-kicks the last non-empty course (§4.3 item 6)
            course = self.stale_shot[i]
        else:
            assert best_any is not None
            course = best_any
        tx, ty, speed = course
        dx = tx - self.bx
        dy = ty - self.by
        d = math.sqrt(dx * dx + dy * dy) or 1.0
        return self._smart_kick(i, dx / d, dy / d, speed, 0.99)

    # --- PASS (§4.4) ---------------------------------------------------------------------------

    @staticmethod
    def pass_speed(dist: float) -> float:
        """First speed for a pass over ``dist`` m: arrival about 1.5 (not below 0.8), <= 3.0."""
        v_end = 1.5
        v0 = 0.06 * dist + BALL_DECAY * v_end
        while v0 >= BALL_SPEED_MAX and v_end > 0.8 + 1e-9:
            v_end -= 0.1
            v0 = 0.06 * dist + BALL_DECAY * v_end
        return min(v0, BALL_SPEED_MAX)

    def _pass(self, i: int) -> tuple[int, float, float]:
        j = 1 - i
        qx = self.px[j] + self.pvx[j] / PLAYER_DECAY
        qy = self.py[j] + self.pvy[j] / PLAYER_DECAY
        dx = qx - self.bx
        dy = qy - self.by
        d = math.sqrt(dx * dx + dy * dy) or 1e-9
        speed = self.pass_speed(d)
        target = (dx / d, dy / d, speed)
        onside = qx <= self._offside_line() + 1.0 and qx >= self.bx - 25.0
        if onside and 6.0 <= d <= 40.0 and dx >= 0.0:
            rot = 1.085 / d
            a = math.atan2(dy, dx)
            angs = (0.0 + a, rot + a, -rot + a)
            ux = [math.cos(v) for v in angs]
            uy = [math.sin(v) for v in angs]
            speeds = [speed, 0.94 * speed, 0.94 * speed]
            safe = self._courses_safe(
                [(ux[k], uy[k], speeds[k], d) for k in range(3)], defender_zone=False
            )
            n_safe = sum(safe)
            if n_safe == 1:  # the only positive score of the argmax below
                k = safe.index(True)
                target = (ux[k], uy[k], speeds[k])
            elif n_safe:
                # numpy's hypot and power differ from math's in the last bits: kept as is
                ux_a = np.array(ux)
                uy_a = np.array(uy)
                ex = self.bx + ux_a * d
                ey = self.by + uy_a * d
                opp_d = np.min(
                    [np.hypot(ex - self.px[k], ey - self.py[k]) for k in (_GOALIE, _DEFENDER)],
                    axis=0,
                )
                score = (
                    0.99 ** np.maximum(0.0, 30.0 - opp_d)
                    * 0.98 ** np.maximum(0.0, 30.0 - (ex - self.bx))
                    * 0.98 ** np.maximum(5.0, np.abs(ey - self.by))
                )
                k = int(np.argmax(np.where(safe, score, -1.0)))
                target = (ux[k], uy[k], speeds[k])
        return self._smart_kick(i, target[0], target[1], target[2], 0.96)

    def _courses_safe(
        self,
        courses: Sequence[tuple[float, float, float, float]],
        *,
        defender_zone: bool,
        first_only: bool = False,
    ) -> list[bool]:
        """:meth:`_course_check`'s ``safe`` for a few courses (unit x, unit y, first speed,
        distance), one step at a time with an early exit at an interception (steps are
        tried from the last: the goalie waits near the goal line); with ``first_only`` the
        list ends at the first safe course.

        n_b's logarithm is numpy's whenever math's could round it to another integer step.
        """
        bx, by = self.bx, self.by
        px, py, pvx, pvy = self.px, self.py, self.pvx, self.pvy
        g, dfn = _GOALIE, _DEFENDER
        gx0, gy0, gvx, gvy = px[g], py[g], pvx[g], pvy[g]
        dpx, dpy, dvx, dvy = px[dfn], py[dfn], pvx[dfn], pvy[dfn]
        g_cb, g_sb = math.cos(self.body[g]), math.sin(self.body[g])
        d_cb, d_sb = math.cos(self.body[dfn]), math.sin(self.body[dfn])
        rel_x = dpx - bx
        rel_y = dpy - by
        zone_ok = not defender_zone or (dpx >= 6.0 and abs(dpy) <= PENALTY_AREA_HALF_WIDTH)
        dxp = _DX_PAD_F
        out = []
        for u_x, u_y, speed, dist in courses:
            ratio = 0.06 * dist / speed
            if not ratio < 1.0:
                out.append(False)  # invalid
                continue
            q = math.log(1.0 - ratio) / _LOG_DECAY
            if abs(q - round(q)) < 1e-9:
                q = float(np.log(np.float64(1.0 - ratio))) / _LOG_DECAY
            n_b = math.ceil(q)
            ahead = zone_ok and (rel_x * u_x + rel_y * u_y) >= 0.0
            safe = True
            for c in range((n_b if n_b < _HORIZON else _HORIZON) - 1, 0, -1):
                fp = _FP[c]
                travel = speed * _FB[c]
                bxs = bx + u_x * travel
                bys = by + u_y * travel
                in_pa = bxs >= PENALTY_AREA_X and abs(bys) <= PENALTY_AREA_HALF_WIDTH
                # goalie catches: steps <= c - 1 + in_pa
                gdx = bxs - (gx0 + gvx * fp)
                gdy = bys - (gy0 + gvy * fp)
                gd = math.sqrt(gdx * gdx + gdy * gdy)
                ctrl = CATCHABLE_AREA_LENGTH if in_pa else KICKABLE_AREA
                k = c + _DX_OFF - 1 + in_pa
                cover = gd - 0.9 * (ctrl + 0.15)
                if cover <= dxp[k] and (
                    cover <= dxp[k - 2] or not _turn_needed1(gdx, gdy, gd, ctrl, g_cb, g_sb)
                ):
                    safe = False
                    break
                if ahead:
                    # defender intercepts: steps <= c - 1 or already within reach
                    ddx = bxs - (dpx + dvx * fp)
                    ddy = bys - (dpy + dvy * fp)
                    dd = math.sqrt(ddx * ddx + ddy * ddy)
                    if dd <= KICKABLE_AREA:
                        safe = False
                        break
                    k = c + _DX_OFF - 1
                    cover = dd - 0.8 * KICKABLE_AREA
                    if cover <= dxp[k] and (
                        cover <= dxp[k - 2]
                        or not _turn_needed1(ddx, ddy, dd, KICKABLE_AREA, d_cb, d_sb)
                    ):
                        safe = False
                        break
            out.append(safe)
            if safe and first_only:
                break
        return out

    # --- DRIBBLE (§4.5) ------------------------------------------------------------------------

    @staticmethod
    def _field_base(x: float, y: float) -> tuple[float, bool]:
        """agent2d SampleFieldEvaluator without the shot bonus: (x + max(0, 40 - goal
        distance), within 17 m of the goal); the value adds 1e6 when `_can_shoot_at` too."""
        dx = PITCH_HALF_LENGTH - x
        gd = math.sqrt(dx * dx + y * y)
        m = 40.0 - gd
        return x + (m if m > 0.0 else 0.0), gd <= 17.0  # np.maximum(0, m) keeps 0.0 on -0.0

    def _can_shoot_at(self, x: float, y: float) -> bool:
        """:meth:`_can_shoot_from` for one point with math's trigonometry and early exits.

        numpy's arctan2 / arcsin differ from math's in the last bits, so a gap within 1e-9 rad
        of its margin (the two libraries disagree by ~1e-15) is decided by the numpy version.
        An opponent whose blocked arc holds the first and the last course with 1e-9 rad to
        spare (no wrap between them) blocks every course in both versions: False at once.
        """
        px, py = self.px, self.py
        dx = PITCH_HALF_LENGTH - x
        ahead = dx > 0.0  # the courses' angles then rise from the first to the last (< pi)
        first = last = 0.0
        if ahead:
            first = math.atan2(_CAN_SHOOT_Y_F[0] - y, dx)
            last = math.atan2(_CAN_SHOOT_Y_F[-1] - y, dx)
        opps = []
        for k, ctrl in ((_GOALIE, CATCHABLE_AREA_LENGTH), (_DEFENDER, KICKABLE_AREA)):
            ox = px[k] - x
            oy = py[k] - y
            od = math.sqrt(ox * ox + oy * oy)
            if od > 20.0:
                continue  # clears every course
            r = ctrl / (od if od >= 1e-9 else 1e-9)
            phi = math.atan2(oy, ox)
            margin = _DEG_20 + math.asin(1.0 if r > 1.0 else r)
            if ahead:
                lo = (first - phi + _PI) % _TWO_PI - _PI
                hi = (last - phi + _PI) % _TWO_PI - _PI
                inner = margin - 1e-9
                if lo <= hi and -inner < lo and hi < inner:
                    return False
            opps.append((phi, margin))
        if not opps:
            return True
        for yc in _CAN_SHOOT_Y_F:
            shot = math.atan2(yc - y, dx)
            for phi, margin in opps:
                gap = abs((shot - phi + _PI) % _TWO_PI - _PI)
                if abs(gap - margin) < 1e-9:
                    return bool(self._can_shoot_from(np.array([x]), np.array([y]))[0])
                if gap < margin:
                    break
            else:
                return True
        return False

    def _can_shoot_from(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """FieldAnalyzer::can_shoot_from: some course inside the posts (shrunk by 0.5 m) clears
        every opponent within 20 m by >= 20 deg (angle gap minus asin(control / dist))."""
        x = x[:, None]
        y = y[:, None]
        shot = np.arctan2(_CAN_SHOOT_Y - y, PITCH_HALF_LENGTH - x)  # (n, n_courses)
        clear = np.ones(shot.shape, dtype=bool)
        for k, ctrl in ((_GOALIE, CATCHABLE_AREA_LENGTH), (_DEFENDER, KICKABLE_AREA)):
            ox = self.px[k] - x
            oy = self.py[k] - y
            od = np.sqrt(ox * ox + oy * oy)
            if (od > 20.0).all():
                continue  # clears every course of every point
            margin = 20.0 * _DEG + np.arcsin(np.minimum(1.0, ctrl / np.maximum(od, 1e-9)))
            gap = np.abs(np.remainder(shot - np.arctan2(oy, ox) + _PI, _TWO_PI) - _PI)
            clear &= (od > 20.0) | (gap >= margin)
        return np.asarray(clear.any(1))

    def _dribble(self, i: int) -> tuple[int, float, float]:
        """Short-dribble chain action of length 1 (§4.5) over 16 directions x 3 dash counts.

        A candidate survives when it passes the kick tests and no opponent that can interfere
        (within 20 m, not more than 4 m behind the ball) reaches the trap point before it: its
        steps, n_dash + 2 * turn (:meth:`_turn_needed`; the goalie's control radius is the catch
        area inside the penalty area), must exceed the candidate's step limit.
        """
        if self.dribble_preprocess_wins:
            pre = self._dribble_preprocess(i)
            if pre is not None:
                return pre
        px, py, pvx, pvy = self.px, self.py, self.pvx, self.pvy
        x, y, vx, vy, body = px[i], py[i], pvx[i], pvy[i], self.body[i]
        bx, by, bvx, bvy = self.bx, self.by, self.bvx, self.bvy
        dash_d = _DASH_D
        # --- turns after the kick cycle (speed decaying), at most 2; backward dirs dropped
        s = math.sqrt(vx * vx + vy * vy) * PLAYER_DECAY
        t1 = _PI / (1.0 + INERTIA_MOMENT * s) + 1e-9
        t2 = t1 + _PI / (1.0 + INERTIA_MOMENT * s * PLAYER_DECAY)
        a_max = self._max_accel(i)
        a_max2 = a_max * a_max
        own_half = x < 16.0
        # opponents that can interfere: (x, y, vx, vy, cos body, sin body, is the goalie)
        opps = []
        for k in (_GOALIE, _DEFENDER):
            ox, oy = px[k], py[k]
            if (ox - x) ** 2 + (oy - y) ** 2 > 400.0 or ox < bx - 4.0:
                continue
            ob = self.body[k]
            opps.append((ox, oy, pvx[k], pvy[k], math.cos(ob), math.sin(ob), k == _GOALIE))
        # --- candidates in the order direction k, then dash count 4, 3, 2 (argmax ties pick
        # the first); each test in turn drops a candidate, as the vectorised mask would
        cands: list[tuple[float, float, float, float]] = []  # surviving (tx, ty, wx, wy)
        bases = []  # their field values without the shot bonus (`_field_base`, inlined)
        near = []  # indices of those within 17 m of the goal
        # the player's drift point after n cycles, x + vx * fp(n), per number of turns and
        # dash count (the first two terms of tx, added in the same order)
        drift = [
            [(n, x + vx * fpn, y + vy * fpn, fpn, ahead, fac) for n, fpn, ahead, fac in row]
            for row in _DR_STEPS
        ]
        for k in range(16):
            abs_rel = _DR_ABS_REL16[k]
            n_t = (abs_rel > 1e-9) + (abs_rel > t1) + (abs_rel > t2)
            if n_t >= 3:
                continue
            ang = body + _DR_REL16_F[k]
            ux = math.cos(ang)
            if own_half and not ux >= _COS_100:
                continue
            uy = math.sin(ang)
            for n, drift_x, drift_y, fpn, ahead, fac in drift[n_t]:
                tx = drift_x + ahead * ux
                ty = drift_y + ahead * uy
                if not (-51.5 <= tx <= 51.5 and -33.0 <= ty <= 33.0):  # |tx|, |ty| in bounds
                    continue
                wx = (tx - bx) * fac
                wy = (ty - by) * fac
                ex = wx - bvx
                ey = wy - bvy
                if not ex * ex + ey * ey <= a_max2:
                    continue
                if not wx * wx + wy * wy <= _BALL_SPEED_MAX2:
                    continue
                cx = bx + wx - x - vx
                cy = by + wy - y - vy
                if not cx * cx + cy * cy >= _DR_CLEAR2:  # the kicked ball must not hit the kicker
                    continue
                limit = n + (tx < 30.0)  # interception step limit
                for ox, oy, ovx, ovy, ocb, osb, goalie in opps:
                    ctrl = KICKABLE_AREA
                    if goalie and tx >= PENALTY_AREA_X and abs(ty) <= PENALTY_AREA_HALF_WIDTH:
                        ctrl = CATCHABLE_AREA_LENGTH
                    ddx = tx - ox - ovx * fpn
                    ddy = ty - oy - ovy * fpn
                    dd = math.sqrt(ddx * ddx + ddy * ddy)
                    # n_dash + 2 * turn, one element at a time (np.minimum(a, b) picks b only
                    # when b < a); n_dash > limit already decides (n_dash = bisect_left(D, cover))
                    cover = dd - 0.5 * ctrl - 0.2
                    if cover > dash_d[limit]:
                        continue
                    n_dash = bisect_left(dash_d, cover)
                    if n_dash + 2 <= limit:
                        break
                    dist = dd + 1e-9
                    cos_err = (ddx * ocb + ddy * osb) / dist
                    r = ctrl / dist
                    if r > 1.0:
                        r = 1.0
                    cos_tol = math.sqrt(1.0 - r * r)
                    if cos_tol > _COS_12:
                        cos_tol = _COS_12
                    if not n_dash + 2 * (cos_err < cos_tol) > limit:
                        break
                else:
                    gdx = PITCH_HALF_LENGTH - tx
                    gd = math.sqrt(gdx * gdx + ty * ty)
                    m = 40.0 - gd
                    if gd <= 17.0:
                        near.append(len(cands))
                    bases.append(tx + (m if m > 0.0 else 0.0))
                    cands.append((tx, ty, wx, wy))
        if cands:
            # the first candidate of the largest field value; a shot bonus (+1e6) outweighs
            # any position, so the shot test runs near the goal only, best value first, until
            # one candidate can shoot (ties keep the lower index, as argmax does); the ball's
            # own shot bonus matters only when the best value lies in (here, here + 1e6]
            here, here_near = self._field_base(bx, by)
            near.sort(key=lambda c: (-(bases[c] + 1e6), c))
            best = -1
            for c in near:
                if self._can_shoot_at(cands[c][0], cands[c][1]):
                    best = c
                    best_value = bases[c] + 1e6
                    break
            if best < 0:
                best_value = max(bases)  # max() keeps the first of equal values
                best = bases.index(best_value)
            if here_near and best_value > here and not best_value > here + 1e6:
                here += 1e6 if self._can_shoot_at(bx, by) else 0.0
            if best_value > here:
                return self._kick_to(i, cands[best][2], cands[best][3])
        return self._hold(i, (_GOALIE, _DEFENDER))

    def _dribble_preprocess(self, i: int) -> tuple[int, float, float] | None:
        """agent2d doPreprocess (§4.5), used only with dribble_preprocess_wins=True."""
        if self._kick[_GOALIE] or self._kick[_DEFENDER]:  # simultaneous kick toward the goal
            dx = PITCH_HALF_LENGTH - self.bx
            dy = -self.by
            d = math.sqrt(dx * dx + dy * dy) or 1.0
            return self._smart_kick(i, dx / d, dy / d, BALL_SPEED_MAX, 0.0)
        if math.hypot(PITCH_HALF_LENGTH - self.bx, self.by) <= 30.0:
            course = self.shoot_course(i)
            if course is not None:
                dx = course[0] - self.bx
                dy = course[1] - self.by
                d = math.sqrt(dx * dx + dy * dy) or 1.0
                return self._smart_kick(i, dx / d, dy / d, course[2], 0.99)
        return None

    # --- NPCs (§5) -----------------------------------------------------------------------------

    def _clear_tackle(self, i: int, foul: bool) -> tuple[int, float, float]:
        """Tackle toward the direction whose ball rest point lies farthest from the own goal."""
        body = self.body[i]
        bearing = abs(_norm_angle(math.atan2(self.by - self.py[i], self.bx - self.px[i]) - body))
        best_dir, best = 0.0, -1.0
        for deg in (-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0):
            rel = deg * _DEG
            mag = MAX_POWER * (1.0 - abs(rel) / _PI) * TACKLE_POWER_RATE
            mag *= 1.0 - 0.5 * bearing / _PI
            mag = min(mag, BALL_ACCEL_MAX)
            vx = self.bvx + mag * math.cos(body + rel)
            vy = self.bvy + mag * math.sin(body + rel)
            rx = self.bx + vx / (1.0 - BALL_DECAY)
            ry = self.by + vy / (1.0 - BALL_DECAY)
            score = math.hypot(rx - PITCH_HALF_LENGTH, ry)
            if score > best:
                best_dir, best = rel, score
        return (_C_TACKLE, best_dir, 1.0 if foul else 0.0)

    def _ball_to_own_goal(self) -> bool:
        """The ball's track crosses the goal line between the posts (a shot on goal)."""
        bvx = self.bvx
        if bvx <= 0.0:
            return False
        dx = PITCH_HALF_LENGTH - self.bx
        if dx * (1.0 - BALL_DECAY) >= bvx:  # stops before the line
            return False
        y = self.by + self.bvy * dx / bvx
        return abs(y) <= GOAL_HALF_WIDTH + 0.5

    def _goalie_cmd(self) -> tuple[int, float, float]:
        """RoleGoalie (§5.1): catch, chase, tackle, else the basic position."""
        g = _GOALIE
        r = self._reach
        kick = self._kick
        d = self._dball[g]
        bx, by = self.bx, self.by
        if (
            d < CATCHABLE_AREA_LENGTH
            and _in_penalty_area(bx, by, 1.0)
            and self.since_catch > CATCH_BAN_CYCLES
        ):
            return (_C_CATCH, 0.0, 0.0)
        r0, r1, self_min, mate_min = r
        opp_min = r1 if r1 < r0 else r0
        chase = False
        if self_min < _NEVER:
            if (
                bx + self.bvx > PITCH_HALF_LENGTH - 8.0
                and abs(by + self.bvy) < 10.01
                and not kick[_DEFENDER]
            ):
                chase = (d < 3.0 and self_min <= 3) or not (self_min > opp_min + 3 and opp_min < 7)
            if not chase and self_min < opp_min:
                chase = (
                    math.hypot(PITCH_HALF_LENGTH - bx, by) < 30.0
                    and bx > 34.5
                    and self._ball_to_own_goal()
                )
            if not chase:
                ix, iy = self._reach_x[g], self._reach_y[g]
                thr = 0.1 * d + 1.0
                if (
                    ix >= PENALTY_AREA_X + thr  # _in_penalty_area(ix, iy, thr)
                    and abs(iy) <= PENALTY_AREA_HALF_WIDTH - thr
                    and ix <= PITCH_HALF_LENGTH
                    and opp_min > self_min - 2
                ):
                    px, py = self.px, self.py
                    gd = math.hypot(ix - px[g], iy - py[g])
                    chase = math.hypot(ix - px[0], iy - py[0]) > gd - 2.0 and (
                        math.hypot(ix - px[1], iy - py[1]) > gd - 2.0
                    )
        if chase:
            return self._intercept(g)
        if (kick[0] or kick[1]) and self.tackle_probability(g, False) >= 0.8:
            return self._clear_tackle(g, False)
        # --- basic position
        if kick[0] or kick[1] or kick[_DEFENDER]:
            ball_t = 0
        else:
            ball_t = opp_min if opp_min < mate_min else mate_min
        # the ball at step ball_t >= 0 (_ball_at)
        bvx, bvy = self.bvx, self.bvy
        fb = _FB[ball_t if ball_t < _HORIZON else _HORIZON]
        b_x = bx + bvx * fb
        b_y = by + bvy * fb
        side = 1.0 if b_y >= 0.0 else -1.0
        post_y = side * GOAL_HALF_WIDTH
        if (
            abs(b_y) > 10.01
            and abs(math.atan2(PITCH_HALF_LENGTH - b_x, abs(b_y) - GOAL_HALF_WIDTH)) <= _DEG_50
        ):
            tx, ty = 51.5, post_y
        elif b_x > 44.5 and abs(b_y) > 9.01:
            tx, ty = 49.8, side * 6.91
        else:
            fb = _FB[5 if 5 < ball_t else ball_t]  # the ball at step min(5, ball_t)
            fx = bx + bvx * fb
            fy = by + bvy * fb
            denom = 59.5 - fx
            yy = fy * (59.5 - 49.8) / denom if denom > 1e-6 else fy
            yy = yy if yy < 6.51 else 6.51  # max(-6.51, min(6.51, yy))
            tx, ty = 49.8, (yy if yy > -6.51 else -6.51)
        power = 100.0 if abs(tx - self.px[g]) > 3.0 else 60.0
        cmd = self._go_to(g, tx, ty, 0.5, power)
        return self._turn_to(g, bx, by) if cmd is None else cmd

    def _defender_cmd(self) -> tuple[int, float, float]:
        """RoleCenterBack (§5.2): hold its ball, tackle, intercept, else the formation."""
        j = _DEFENDER
        kick = self._kick
        if kick[j]:
            return self._hold(j, (0, 1))
        r = self._reach
        r0, r1, mate_min, self_min = r
        opp_min = r1 if r1 < r0 else r0
        bx, by = self.bx, self.by
        dball = self._dball[j]
        if dball < TACKLE_DIST:
            foul = not _in_penalty_area(bx, by, -0.5)
            if (
                kick[0]
                or kick[1]
                or self._ball_to_own_goal()
                or opp_min + 3 < (mate_min if mate_min < self_min else self_min)
            ) and self.tackle_probability(j, foul) >= 0.8:
                return self._clear_tackle(j, foul)
        if (
            self_min < _NEVER
            and not kick[_GOALIE]
            and (self_min <= 3 or (self_min <= mate_min and self_min < opp_min + 3))
        ):
            return self._intercept(j)
        t = min(r)  # >= 0; the ball at step t (_ball_at)
        fb = _FB[t if t < _HORIZON else _HORIZON]
        hx, hy = _defender_home(bx + self.bvx * fb, by + self.bvy * fb)
        if PITCH_HALF_LENGTH - 1.0 < hx:
            hx = PITCH_HALF_LENGTH - 1.0
        power = 100.0 if bx > self.px[j] else 76.5
        thr = 0.1 * dball
        cmd = self._go_to(j, hx, hy, thr if thr > 1.0 else 1.0, power)
        return self._turn_to(j, bx, by) if cmd is None else cmd

    # ------------------------------------------------------------------------------------------
    # features (S§2.4, §3)
    # ------------------------------------------------------------------------------------------

    def features(self) -> list[float]:
        """The two learners' 24 high-level features, concatenated (48 floats)."""
        px, py = self.px, self.py
        bx, by = self.bx, self.by
        x0, x1, gx, dfx = px
        y0, y1, gy, dfy = py
        # normalised positions by player index (clipped to [-1, 1] as _clip1 does)
        v = (x0 - X_MIN) * _X_SCALE - 1.0
        nx0 = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        v = (x1 - X_MIN) * _X_SCALE - 1.0
        nx1 = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        v = (gx - X_MIN) * _X_SCALE - 1.0
        nxg = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        v = (dfx - X_MIN) * _X_SCALE - 1.0
        nxd = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        v = y0 / Y_MAX
        ny0 = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        v = y1 / Y_MAX
        ny1 = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        v = gy / Y_MAX
        nyg = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        v = dfy / Y_MAX
        nyd = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        v = (bx - X_MIN) * _X_SCALE - 1.0
        nbx = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        v = by / Y_MAX
        nby = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        # each opponent's (x, y, unum) features; the nearer one is listed first (goalie on a tie)
        opp_g = (nxg, nyg, _UNUMS_F[_GOALIE])
        opp_d = (nxd, nyd, _UNUMS_F[_DEFENDER])
        # per attacker: distances to goalie / defender, the two blockers' angular cuts
        # phi -+ atan(OPEN_HALF_WIDTH / d) (shared by the goal opening and the pass opening),
        # goal opening (every blocker counts: max_d = 1e9), closest opponent
        geo = []
        for x, y in ((x0, y0), (x1, y1)):
            gdx = gx - x
            gdy = gy - y
            ddx = dfx - x
            ddy = dfy - y
            dg = math.sqrt(gdx**2 + gdy**2)
            dd = math.sqrt(ddx**2 + ddy**2)
            phi = math.atan2(gdy, gdx)
            h = math.atan2(OPEN_HALF_WIDTH, dg)
            lo_g, hi_g = phi - h, phi + h
            phi = math.atan2(ddy, ddx)
            h = math.atan2(OPEN_HALF_WIDTH, dd)
            lo_d, hi_d = phi - h, phi + h
            dgx = PITCH_HALF_LENGTH - x
            goal_open = _largest_gap2(
                math.atan2(-GOAL_HALF_WIDTH - y, dgx),
                math.atan2(GOAL_HALF_WIDTH - y, dgx),
                lo_g if dg < 1e9 else _INF,
                hi_g if dg < 1e9 else _INF,
                lo_d if dd < 1e9 else _INF,
                hi_d if dd < 1e9 else _INF,
            )
            v = (dg if dg <= dd else dd) * _D_SCALE - 1.0  # min(dg, dd) picks dg on a tie
            closest = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
            geo.append((dg, dd, lo_g, hi_g, lo_d, hi_d, 2.0 * goal_open / _PI - 1.0, closest))
        # the teammate distance is the same from both ends ((-a)^2 = a^2)
        tdx = x1 - x0
        tdy = y1 - y0
        max_d = math.sqrt(tdx * tdx + tdy * tdy)
        ck = _CLIENT_KICKABLE2
        last_ok = self.last_ok
        stamina = self.stamina
        body = self.body
        out: list[float] = []
        for i, x, y, nxi, nyi, nxj, nyj, unum_j, mate_dx, mate_dy in (
            (0, x0, y0, nx0, ny0, nx1, ny1, _UNUMS_F[1], tdx, tdy),
            (1, x1, y1, nx1, ny1, nx0, ny0, _UNUMS_F[0], x0 - x1, y0 - y1),
        ):
            dg, dd, lo_g, hi_g, lo_d, hi_d, open_i, closest_i = geo[i]
            dgx = PITCH_HALF_LENGTH - x
            tm_ang = math.atan2(mate_dy, mate_dx)
            if dg < max_d or dd < max_d:
                pass_open = _largest_gap2(
                    tm_ang - _PI / 4,
                    tm_ang + _PI / 4,
                    lo_g if dg < max_d else _INF,
                    hi_g if dg < max_d else _INF,
                    lo_d if dd < max_d else _INF,
                    hi_d if dd < max_d else _INF,
                )
            else:  # both cuts (inf, inf): the whole interval
                pass_open = (tm_ang + _PI / 4) - (tm_ang - _PI / 4)
            if pass_open > _PI / 2:
                pass_open = _PI / 2
            first, second = (opp_g, opp_d) if dg <= dd else (opp_d, opp_g)
            v = math.sqrt(dgx * dgx + y * y) * _D_SCALE - 1.0
            geo_j = geo[1 - i]
            out += (
                nxi,
                nyi,
                body[i] / _PI,
                nbx,
                nby,
                1.0 if (bx - x) ** 2 + (by - y) ** 2 < ck else -1.0,
                -1.0 if v < -1.0 else (1.0 if v > 1.0 else v),
                math.atan2(-y, dgx) / _PI,
                open_i,
                closest_i,
                geo_j[6],
                geo_j[7],
                2.0 * pass_open / _PI - 1.0,
                nxj,
                nyj,
                unum_j,
                *first,
                *second,
                1.0 if last_ok[i] else -1.0,
                2.0 * stamina[i] / STAMINA_MAX - 1.0,
            )
        return out


def _unpickle_sim(state: dict[str, Any]) -> HfoSim:
    """An :class:`HfoSim` from the ``__getstate__`` dict of another (pickle, deepcopy)."""
    sim = HfoSim(
        episode_limit=state["episode_limit"],
        untouched_limit=state["untouched_limit"],
        shoot_fallback=state["shoot_fallback"],
        dribble_preprocess_wins=state["dribble_preprocess_wins"],
        noise=state["noise"],
        rng=state["rng"],
    )
    sim.__setstate__(state)
    return sim
