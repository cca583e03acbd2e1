"""The HFO 2v2 half-field simulator core: rcssserver cycle physics, macro-actions, NPCs, referee.

Pure Python floats for the 5 moving objects (faster than numpy at this size) and small numpy
grids for the candidate searches of SHOOT, PASS and DRIBBLE. It reads nothing and writes nothing;
`eaa_cli.envs.hfo.HfoEnv` wraps it as a PettingZoo env and documents the rules (the manual is that
module's docstring). Spec: `spec/hfo_simulator.md` (cited as §x) and `spec/pacman_hfo_original.md`
§2 (cited as S§x).

Objects: the ball and 4 players, player index 0 = offense unum 7, 1 = offense unum 11, 2 = goalie
(unum 1), 3 = field defender (unum 2). Coordinates are the offense frame (§1): x toward the
attacked goal at x = 52.5, origin at the centre spot, angles atan2(dy, dx) in radians.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Literal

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

SHOOT, DRIBBLE, PASS, MOVE, NOOP = 0, 1, 2, 3, 4
"""Action ids: 0-2 are the SARSA learner's choices in S§2.5's order (SHOOT, DRIBBLE, PASS to the
teammate, whose unum is raw feature 15); 3 MOVE is what the driver sends when not kickable; 4 NOOP
is what HFO's `step()` sends after a terminal cycle."""
N_ACTIONS = 5
ACTION_NAMES: tuple[str, ...] = ("SHOOT", "DRIBBLE", "PASS", "MOVE", "NOOP")
HFO_ACTION_IDS: tuple[int, ...] = (9, 11, 10, 8, 13)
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


UNUMS: tuple[int, int, int, int] = (7, 11, 1, 2)
"""Uniform numbers by player index: offense 7, offense 11, goalie 1, field defender 2 (S§2.2)."""
_GOALIE, _DEFENDER = 2, 3

# ----------------------------------------------------------------------------------------------
# rcssserver default constants (§2 table; [SP] serverparam.cpp)
# ----------------------------------------------------------------------------------------------

PITCH_HALF_LENGTH = 52.5
PITCH_HALF_WIDTH = 34.0
GOAL_HALF_WIDTH = 7.01  # goal_width 14.02 / 2
GOAL_POST_RADIUS = 0.06
PENALTY_AREA_X = 36.0  # 52.5 - penalty_area_length 16.5
PENALTY_AREA_HALF_WIDTH = 20.16  # penalty_area_width 40.32 / 2

BALL_SIZE = 0.085
BALL_DECAY = 0.94
BALL_RAND = 0.05
BALL_SPEED_MAX = 3.0
BALL_ACCEL_MAX = 2.7
PLAYER_SIZE = 0.3
PLAYER_DECAY = 0.4
PLAYER_RAND = 0.1
PLAYER_SPEED_MAX = 1.05
PLAYER_ACCEL_MAX = 1.0
INERTIA_MOMENT = 5.0
DASH_POWER_RATE = 0.006
MAX_POWER = 100.0
KICK_POWER_RATE = 0.027
KICKABLE_MARGIN = 0.7
KICK_RAND = 0.1
KICKABLE_AREA = PLAYER_SIZE + KICKABLE_MARGIN + BALL_SIZE  # 1.085: kicks and the referee
CLIENT_KICKABLE = KICKABLE_AREA - 0.055  # 1.030: librcsc's isKickable under fullstate (§3, [SO])
CATCHABLE_AREA_LENGTH = 1.2
CATCH_BAN_CYCLES = 5
TACKLE_DIST = 2.0
TACKLE_WIDTH = 1.25
TACKLE_EXPONENT = 6.0
FOUL_EXPONENT = 10.0
TACKLE_POWER_RATE = 0.027
TACKLE_CYCLES = 10
TACKLE_RAND_FACTOR = 2.0
STAMINA_MAX = 8000.0
STAMINA_INC_MAX = 45.0
COLLISION_BALL = PLAYER_SIZE + BALL_SIZE  # 0.385

GOAL_TEST_X = PITCH_HALF_LENGTH + BALL_SIZE  # 52.585 [REF crossGoalLine]
GOAL_TEST_HALF_WIDTH = GOAL_HALF_WIDTH + GOAL_POST_RADIUS  # 7.07

# feature normalisation (§1, [FE normalize])
X_MIN, X_MAX = -0.1 * PITCH_HALF_LENGTH, 1.1 * PITCH_HALF_LENGTH  # [-5.25, 57.75]
Y_MAX = 1.1 * PITCH_HALF_WIDTH  # 37.4
MAX_R = math.sqrt(PITCH_HALF_LENGTH**2 + (2 * PITCH_HALF_WIDTH) ** 2)  # 85.9069
OPEN_HALF_WIDTH = 0.5 * KICKABLE_AREA  # 0.5425, blocker half-width [FE calcLargestOpenAngle]

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_DEG = math.pi / 180.0
_COS_12 = math.cos(12.0 * math.pi / 180.0)
_NEVER = 1000  # reach cycle for "cannot reach within the horizon"
_HORIZON = 50  # reach-cycle search horizon (§4.1)

# ----------------------------------------------------------------------------------------------
# Feature names (S§2.4 table, T = 1, O = 2)
# ----------------------------------------------------------------------------------------------

N_FEATURES = 24
FEATURE_NAMES: tuple[str, ...] = (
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


_DASH_D: tuple[float, ...] = dash_distances(61)
_DASH_D_NP = np.array(_DASH_D)
# ball travel after t cycles per unit first speed, and player drift per unit velocity
_FB: tuple[float, ...] = tuple((1.0 - BALL_DECAY**t) / (1.0 - BALL_DECAY) for t in range(61))
_FP: tuple[float, ...] = tuple((1.0 - PLAYER_DECAY**t) / (1.0 - PLAYER_DECAY) for t in range(61))
_FB_NP = np.array(_FB)
_FP_NP = np.array(_FP)
_FP_INF = 1.0 / (1.0 - PLAYER_DECAY)
_LOG_DECAY = math.log(BALL_DECAY)

# reset distribution (S§2.3, [REF resetField])
_OFFSETS: tuple[tuple[float, float], ...] = (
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
_TRAP_AHEAD = PLAYER_SIZE + 0.2 * KICKABLE_MARGIN + BALL_SIZE  # 0.525
_DR_AHEAD = _DASH_D_NP[_DR_ND] + _TRAP_AHEAD
_BALL_DECAY_POW = BALL_DECAY ** np.arange(61)
_COS_100 = math.cos(100.0 * math.pi / 180.0)
_CAN_SHOOT_Y = np.linspace(-GOAL_HALF_WIDTH + 0.5, GOAL_HALF_WIDTH - 0.5, 14)
_SHOOT_SPEED_STEPS = 0.3 * np.arange(6)
_PREP_SPEED = 2.5  # best first speed reachable after a preparatory kick (§4.6) [INF]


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


def _open_angle2(
    sx: float,
    sy: float,
    bot: float,
    top: float,
    ax: float,
    ay: float,
    ad: float,
    bx: float,
    by: float,
    bd: float,
    max_d: float,
) -> float:
    """:func:`_open_angle` for exactly two opponents at known distances ``ad``, ``bd``."""
    return _largest_gap(sx, sy, bot, top, ((ax, ay, ad), (bx, by, bd)), max_d)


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
        self.status = int(HfoStatus.IN_GAME)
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
        self._ubuf: list[float] = []
        self._ui = 0

    def _u(self) -> float:
        i = self._ui
        if i >= len(self._ubuf):
            self._ubuf = self.rng.random(4096).tolist()
            i = 0
        self._ui = i + 1
        return self._ubuf[i]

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
        u = rng.random(9)
        bx = u[0] * 0.2 * PITCH_HALF_LENGTH  # U[0, 10.5]
        by = (2.0 * u[1] - 1.0) * 0.8 * PITCH_HALF_WIDTH  # U[-27.2, 27.2]
        order = rng.permutation(len(_OFFSETS))
        self.bx, self.by, self.bvx, self.bvy = float(bx), float(by), 0.0, 0.0
        for k in range(2):  # attacker k (connection order: unum 7 first) takes offset k
            ox, oy = _OFFSETS[int(order[k])]
            x = bx + 10.5 * (u[2 + 2 * k] + ox)
            y = by + 10.5 * (u[3 + 2 * k] + oy)
            self.px[k] = float(min(max(x, -0.1), PITCH_HALF_LENGTH))
            self.py[k] = float(min(max(y, -0.8 * PITCH_HALF_WIDTH), 0.8 * PITCH_HALF_WIDTH))
        self.px[_GOALIE], self.py[_GOALIE] = PITCH_HALF_LENGTH, 0.0
        self.px[_DEFENDER] = float(42.0 + u[6] * 10.5)  # U[42, 52.5]
        self.py[_DEFENDER] = float((2.0 * u[7] - 1.0) * 0.8 * PITCH_HALF_WIDTH)
        for i in range(4):
            self.pvx[i] = self.pvy[i] = 0.0
            self.stamina[i] = STAMINA_MAX
            self.frozen[i] = 0
        self.t = 0
        self.untouched = 0
        self.take_time = 0
        self.since_catch = 1000
        self.status = int(HfoStatus.IN_GAME)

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

    def install(self, state: HfoState) -> None:
        """Copy ``state`` into the simulator (validated by the caller)."""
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
        self.status = int(HfoStatus.IN_GAME)

    def kickable(self, i: int) -> bool:
        """Feature 5 of learner ``i``: the ball within 1.030 m (client-side kickable)."""
        dx = self.bx - self.px[i]
        dy = self.by - self.py[i]
        return dx * dx + dy * dy < CLIENT_KICKABLE * CLIENT_KICKABLE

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
        cmd0 = self._learner_cmd(0, action0)
        cmd1 = self._learner_cmd(1, action1)
        cmd_g = _NO_CMD if self.frozen[_GOALIE] else self._goalie_cmd()
        cmd_d = _NO_CMD if self.frozen[_DEFENDER] else self._defender_cmd()
        prev_bx, prev_by = self.bx, self.by

        # --- body commands (kicks first, then the tackle, then the catch, which wins)
        bax = bay = 0.0
        dash = [0.0, 0.0, 0.0, 0.0]
        for i, cmd in ((0, cmd0), (1, cmd1), (_GOALIE, cmd_g), (_DEFENDER, cmd_d)):
            kind = cmd[0]
            if kind == _C_DASH:
                dash[i] = cmd[1]
            elif kind == _C_TURN:
                self._exec_turn(i, cmd[1])
            elif kind == _C_KICK:
                ax, ay = self._exec_kick(i, cmd[1], cmd[2])
                bax += ax
                bay += ay
            elif kind == _C_TACKLE:
                ax, ay = self._exec_tackle(i, cmd[1], cmd[2])
                bax += ax
                bay += ay
        caught = cmd_g[0] == _C_CATCH and self._exec_catch()
        if caught:
            bax = bay = 0.0

        # --- movement
        self._move_ball(bax, bay)
        for i in range(4):
            self._move_player(i, dash[i])

        # --- collisions (ball-player only; §2 makes player-player optional)
        self._collide()

        # --- referee, then stamina
        self.t += 1
        status = self._referee(prev_bx, prev_by)
        for i in range(4):
            s = self.stamina[i] - dash[i] + STAMINA_INC_MAX
            self.stamina[i] = STAMINA_MAX if s > STAMINA_MAX else (0.0 if s < 0.0 else s)
            if self.frozen[i]:
                self.frozen[i] -= 1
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
        moment = max(-_PI, min(_PI, moment))
        if moment == 0.0:
            return
        speed = math.sqrt(self.pvx[i] ** 2 + self.pvy[i] ** 2)
        noise = 1.0 + (2.0 * self._u() - 1.0) * PLAYER_RAND if self.noise else 1.0
        self.body[i] = _norm_angle(self.body[i] + moment * noise / (1.0 + INERTIA_MOMENT * speed))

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
            r = self._u() * BALL_RAND * math.sqrt(vx * vx + vy * vy)
            th = (2.0 * self._u() - 1.0) * _PI
            vx += r * math.cos(th)
            vy += r * math.sin(th)
        self.bx += vx
        self.by += vy
        self.bvx = vx * BALL_DECAY
        self.bvy = vy * BALL_DECAY

    def _move_player(self, i: int, power: float) -> None:
        vx, vy = self.pvx[i], self.pvy[i]
        if power > 0.0:
            a = DASH_POWER_RATE * power  # effort 1 (stamina ignored, §2)
            b = self.body[i]
            vx += a * math.cos(b)
            vy += a * math.sin(b)
            s = math.sqrt(vx * vx + vy * vy)
            if s > PLAYER_SPEED_MAX:
                vx *= PLAYER_SPEED_MAX / s
                vy *= PLAYER_SPEED_MAX / s
        if self.noise and (vx or vy):
            r = self._u() * PLAYER_RAND * math.sqrt(vx * vx + vy * vy)
            th = (2.0 * self._u() - 1.0) * _PI
            vx += r * math.cos(th)
            vy += r * math.sin(th)
        self.px[i] += vx
        self.py[i] += vy
        self.pvx[i] = vx * PLAYER_DECAY
        self.pvy[i] = vy * PLAYER_DECAY

    def _collide(self) -> None:
        """Ball and player closer than 0.385: both pushed to touching distance about their
        midpoint, both velocities times -0.1 [STD collisions]."""
        bx, by = self.bx, self.by
        for i in range(4):
            dx = bx - self.px[i]
            dy = by - self.py[i]
            d2 = dx * dx + dy * dy
            if d2 >= COLLISION_BALL * COLLISION_BALL:
                continue
            d = math.sqrt(d2)
            if d > 0.0:
                ux, uy = dx / d, dy / d
            else:
                ux, uy = math.cos(self.body[i]), math.sin(self.body[i])
            mx = 0.5 * (bx + self.px[i])
            my = 0.5 * (by + self.py[i])
            half = 0.5 * COLLISION_BALL
            bx, by = mx + ux * half, my + uy * half
            self.px[i], self.py[i] = mx - ux * half, my - uy * half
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
                return int(HfoStatus.GOAL)
        # 2. OUT_OF_BOUNDS on the previous ball position (fires one cycle late)
        if prev_bx < 0.0 or prev_bx > PITCH_HALF_LENGTH or abs(prev_by) > PITCH_HALF_WIDTH:
            return int(HfoStatus.OUT_OF_BOUNDS)
        # 3. CAPTURED: the defense held the ball for TURNOVER_TIME = 2 cycles
        if self.take_time >= 2:
            return int(HfoStatus.CAPTURED_BY_DEFENSE)
        # 4. OUT_OF_TIME
        if self.untouched > self.untouched_limit or self.t > self.episode_limit:
            return int(HfoStatus.OUT_OF_TIME)
        # 5. counters: scan offense 7, 11, then goalie, defender
        self.untouched += 1
        offense_poss = False
        r2 = KICKABLE_AREA * KICKABLE_AREA
        for i in range(4):
            dx = bx - self.px[i]
            dy = by - self.py[i]
            if dx * dx + dy * dy < r2:
                self.untouched = 0
                if i < 2:
                    offense_poss = True
                else:
                    offense_poss = False
                    self.take_time += 1
                    if i == _GOALIE:
                        return int(HfoStatus.CAPTURED_BY_DEFENSE)
                    break
        if offense_poss:
            self.take_time = 0
        return int(HfoStatus.IN_GAME)

    # ------------------------------------------------------------------------------------------
    # client side: shared world model of this cycle
    # ------------------------------------------------------------------------------------------

    def _prepare(self) -> None:
        bx, by = self.bx, self.by
        lim = CLIENT_KICKABLE * CLIENT_KICKABLE
        for i in range(4):
            dx = bx - self.px[i]
            dy = by - self.py[i]
            d2 = dx * dx + dy * dy
            self._dball[i] = math.sqrt(d2)
            self._kick[i] = d2 < lim
        for i in range(4):
            self._reach_cycle(i)

    def _reach_cycle(self, i: int) -> None:
        """Reach-cycle estimate of player i (§4.1); stores the cycle and the intercept point.

        The first t in [0, 50] at which the distance from the player's drift point to the
        ball, minus the control radius, is covered by t - n_turn full dashes from rest. The
        heading test compares cosines (no trigonometry in the loop) and runs only when t full
        dashes would suffice.
        """
        x, y = self.px[i], self.py[i]
        vx, vy = self.pvx[i], self.pvy[i]
        bx, by, bvx, bvy = self.bx, self.by, self.bvx, self.bvy
        sqrt = math.sqrt
        dash_d = _DASH_D
        f_ball = _FB
        f_player = _FP
        goalie = i == _GOALIE
        c_field = KICKABLE_AREA - 0.15
        c_max = CATCHABLE_AREA_LENGTH if goalie else c_field
        speed = sqrt(vx * vx + vy * vy)
        bspeed = sqrt(bvx * bvx + bvy * bvy)
        ddx = bx - x
        ddy = by - y
        # lower bound: D(t) + ball travel(t) must cover d0 - control - own drift
        need0 = sqrt(ddx * ddx + ddy * ddy) - c_max - speed * _FP_INF
        lo = 0
        if need0 > 0.0:
            if dash_d[_HORIZON] + bspeed * f_ball[_HORIZON] < need0:
                self._never(i)
                return
            hi = _HORIZON
            while lo < hi:
                mid = (lo + hi) >> 1
                if dash_d[mid] + bspeed * f_ball[mid] >= need0:
                    hi = mid
                else:
                    lo = mid + 1
        body = self.body[i]
        cb = math.cos(body)
        sb = math.sin(body)
        max_turn = _PI / (1.0 + INERTIA_MOMENT * speed)
        cos_max_turn = math.cos(max_turn)
        for t in range(lo, _HORIZON + 1):
            fb = f_ball[t]
            fp = f_player[t]
            tx = bx + bvx * fb
            ty = by + bvy * fb
            dx = tx - x - vx * fp
            dy = ty - y - vy * fp
            d2 = dx * dx + dy * dy
            c = c_field
            if goalie and tx >= PENALTY_AREA_X and abs(ty) <= PENALTY_AREA_HALF_WIDTH:
                c = CATCHABLE_AREA_LENGTH
            if d2 <= c * c:
                break
            dist = sqrt(d2)
            need = dist - c
            if dash_d[t] < need:
                continue
            cos_err = (dx * cb + dy * sb) / dist
            r = c / dist
            cos_tol = sqrt(1.0 - r * r)  # cos(max(12 deg, asin(c / dist)))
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
            self._never(i)
            return
        self._reach[i] = t
        self._reach_x[i] = tx
        self._reach_y[i] = ty

    def _never(self, i: int) -> None:
        self._reach[i] = _NEVER
        self._reach_x[i] = self.bx + self.bvx * _FB[_HORIZON]
        self._reach_y[i] = self.by + self.bvy * _FB[_HORIZON]

    def _ball_at(self, t: int) -> tuple[float, float]:
        t = min(max(t, 0), _HORIZON)
        return self.bx + self.bvx * _FB[t], self.by + self.bvy * _FB[t]

    def _offside_line(self) -> float:
        """max(ball x, the second-last defender's x) (§4.2)."""
        second_last = min(self.px[_GOALIE], self.px[_DEFENDER])
        return max(self.bx, second_last)

    # --- basic body behaviours (return command tuples) -----------------------------------------

    def _turn_to(self, i: int, tx: float, ty: float) -> tuple[int, float, float]:
        err = _norm_angle(math.atan2(ty - self.py[i], tx - self.px[i]) - self.body[i])
        if abs(err) < _DEG:
            return _NO_CMD
        speed = math.sqrt(self.pvx[i] ** 2 + self.pvy[i] ** 2)
        return (_C_TURN, err * (1.0 + INERTIA_MOMENT * speed), 0.0)

    def _go_to(
        self, i: int, tx: float, ty: float, dist_thr: float, power: float, stop: float = 0.0
    ) -> tuple[int, float, float] | None:
        """Body_GoToPoint stand-in (§4.1): turn if the heading error is too large, else dash
        (power reduced to stop ``stop`` m short of the target); None once within dist_thr."""
        x = self.px[i] + self.pvx[i]
        y = self.py[i] + self.pvy[i]
        dx = tx - x
        dy = ty - y
        dist = math.sqrt(dx * dx + dy * dy)
        if dist - stop < dist_thr:
            return None
        err = _norm_angle(math.atan2(dy, dx) - self.body[i])
        if abs(err) > max(12.0 * _DEG, math.atan2(dist_thr, dist)):
            speed = math.sqrt(self.pvx[i] ** 2 + self.pvy[i] ** 2)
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
        opp_min = min(r[_GOALIE], r[_DEFENDER])
        if (
            self_min < _NEVER
            and not self._kick[mate]
            and (self_min <= 3 or (self_min <= r[mate] and self_min < opp_min + 3))
        ):
            return self._intercept(i)
        # --- formation: home position of the ball at the ball step, offside-clipped
        step = min(r)
        bsx, bsy = self._ball_at(step)
        if UNUMS[i] == 11:  # CenterForward
            hx = 0.644 * bsx + 13.5
            hy = 0.55 * bsy - 0.2
        else:  # unum 7, OffensiveHalf
            hx = 0.761 * bsx + 0.134 * bsy - 0.3
            hy = 0.079 * bsx + 0.442 * bsy - 12.3
        line = self._offside_line()
        hx = min(hx, max(line, bsx) - 1.0)
        hx = min(max(hx, 0.0), PITCH_HALF_LENGTH - 1.0)
        hy = min(max(hy, -PITCH_HALF_WIDTH + 1.0), PITCH_HALF_WIDTH - 1.0)
        dball = self._dball[i]
        if self._kick[mate] and dball < 20.0:
            power = 49.5
        elif self.px[i] > line:
            power = 100.0
        else:
            power = 76.5
        cmd = self._go_to(i, hx, hy, max(1.0, 0.1 * dball), power)
        return self._turn_to(i, self.bx, self.by) if cmd is None else cmd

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
        g_steps = self._steps(gdx, gdy, gd, ctrl, gd - 0.9 * (ctrl + 0.15), self.body[g])
        catch = active & np.where(in_pa, g_steps <= c, g_steps <= c - 1)
        g_may = active & in_pa & (g_steps <= c + 1)
        # field defender
        d = _DEFENDER
        dpx, dpy = self.px[d], self.py[d]
        rel_x = dpx - self.bx
        rel_y = dpy - self.by
        ahead = (rel_x * ux + rel_y * uy) >= 0.0  # within 90 deg of the course
        if defender_zone:
            ahead = ahead & (dpx >= 6.0) & (abs(dpy) <= PENALTY_AREA_HALF_WIDTH)
        ddx = bxs - (dpx + self.pvx[d] * fp)
        ddy = bys - (dpy + self.pvy[d] * fp)
        dd = np.sqrt(ddx * ddx + ddy * ddy)
        d_steps = self._steps(ddx, ddy, dd, KICKABLE_AREA, dd - 0.8 * KICKABLE_AREA, self.body[d])
        considered = active & ahead[..., None]
        inter = considered & ((d_steps <= c - 1) | (dd <= KICKABLE_AREA))
        d_may = considered & (d_steps <= c + 1)
        caught = catch.any(-1) | inter.any(-1)
        g_never = ~(catch | g_may).any(-1)
        d_never = ~(inter | d_may).any(-1)
        return valid, valid & ~caught, g_never, d_never

    @staticmethod
    def _steps(
        dx: np.ndarray,
        dy: np.ndarray,
        dist: np.ndarray,
        ctrl: np.ndarray | float,
        cover: np.ndarray,
        body: float,
    ) -> np.ndarray:
        """agent2d's n_turn + n_dash (+1 when a turn is needed) to get within reach.

        A turn is needed when the heading error exceeds max(12 deg, asin(ctrl / dist)),
        compared through cosines.
        """
        n_dash = np.searchsorted(_DASH_D_NP, cover)
        dist = dist + 1e-9
        cos_err = (dx * math.cos(body) + dy * math.sin(body)) / dist
        r = np.minimum(1.0, ctrl / dist)
        cos_tol = np.minimum(_COS_12, np.sqrt(1.0 - r * r))
        return n_dash + 2 * (cos_err < cos_tol)

    def shoot_course(self, i: int) -> tuple[float, float, float] | None:
        """ShootGenerator (§4.3): the best interception-free (target x, target y, first speed),
        or None when every course can be intercepted."""
        best = self._shoot_search(i)
        return None if best is None else best[0]

    def _shoot_search(
        self, i: int
    ) -> tuple[tuple[float, float, float] | None, tuple[float, float, float]] | None:
        bx, by, bvx, bvy = self.bx, self.by, self.bvx, self.bvy
        post = GOAL_HALF_WIDTH
        d_l = math.hypot(PITCH_HALF_LENGTH - bx, -post - by)
        d_r = math.hypot(PITCH_HALF_LENGTH - bx, post - by)
        y_l = -post + min(1.5, 0.6 + 0.042 * d_l)
        y_r = post - min(1.5, 0.6 + 0.042 * d_r)
        ty = np.linspace(y_l, y_r, 25)[:, None]
        dx = PITCH_HALF_LENGTH - bx
        dy = ty - by
        d = np.sqrt(dx * dx + dy * dy)
        ux = dx / d
        uy = dy / d
        a_max = self._max_accel(i)
        p = ux * bvx + uy * bvy
        disc = p * p - (bvx * bvx + bvy * bvy) + a_max * a_max
        s1 = np.where(disc >= 0, np.minimum(BALL_SPEED_MAX, p + np.sqrt(np.maximum(disc, 0))), 0)
        v0 = np.minimum(np.maximum(np.maximum(0.06 * (d + 5.0), s1), 1.5), BALL_SPEED_MAX)
        n_speeds = 1 + int((BALL_SPEED_MAX + 1e-9 - float(v0.min())) / 0.3)
        speeds = v0 + _SHOOT_SPEED_STEPS[:n_speeds]  # +0.3 steps up to 3.0 (§4.3 item 2)
        in_range = speeds <= BALL_SPEED_MAX + 1e-9
        speeds = np.minimum(speeds, BALL_SPEED_MAX)
        valid, safe, g_never, d_never = self._course_check(ux, uy, speeds, d, defender_zone=True)
        valid &= in_range
        safe &= in_range
        score = 1.0 + 50.0 * (speeds <= s1 + 1e-9) + 100.0 * g_never + 100.0 * d_never
        g_angle = math.atan2(self.py[_GOALIE] - by, self.px[_GOALIE] - bx)
        delta = np.abs(np.remainder(np.arctan2(uy, ux) - g_angle + _PI, _TWO_PI) - _PI) / _DEG
        sigma = np.where(g_never, 1.0, 10.0)
        score = score * (1.0 - np.exp(-(delta**2) / (2.0 * sigma**2)))
        score = score * np.where(
            d > 8.0, np.exp(-(np.maximum(0.0, np.abs(ty) - 4.0) ** 2) / (2.0 * 5.51**2)), 1.0
        )
        best_safe = None
        if safe.any():
            k = int(np.argmax(np.where(safe, score, -1.0)))
            r, m = divmod(k, speeds.shape[1])
            best_safe = (PITCH_HALF_LENGTH, float(ty[r, 0]), float(speeds[r, m]))
        k = int(np.argmax(np.where(valid, score, -1.0)))
        r, m = divmod(k, speeds.shape[1])
        best_any = (PITCH_HALF_LENGTH, float(ty[r, 0]), float(speeds[r, m]))
        return best_safe, best_any

    def _shoot(self, i: int) -> tuple[int, float, float]:
        best_safe, best_any = self._shoot_search(i)
        if best_safe is not None:
            course = best_safe
            self.stale_shot[i] = course
        elif self.shoot_fallback == "stale":
            # the empty-container dereference re-kicks the last non-empty course (§4.3 item 6)
            course = self.stale_shot[i]
        else:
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
            angs = np.array([0.0, rot, -rot]) + math.atan2(dy, dx)
            ux = np.cos(angs)[:, None]
            uy = np.sin(angs)[:, None]
            speeds = np.array([[speed], [0.94 * speed], [0.94 * speed]])
            dists = np.full((3, 1), d)
            _, safe, _, _ = self._course_check(ux, uy, speeds, dists, defender_zone=False)
            if safe.any():
                ex = self.bx + ux[:, 0] * d
                ey = self.by + uy[:, 0] * d
                opp_d = np.min(
                    [np.hypot(ex - self.px[k], ey - self.py[k]) for k in (_GOALIE, _DEFENDER)],
                    axis=0,
                )
                score = (
                    0.99 ** np.maximum(0.0, 30.0 - opp_d)
                    * 0.98 ** np.maximum(0.0, 30.0 - (ex - self.bx))
                    * 0.98 ** np.maximum(5.0, np.abs(ey - self.by))
                )
                k = int(np.argmax(np.where(safe[:, 0], score, -1.0)))
                target = (float(ux[k, 0]), float(uy[k, 0]), float(speeds[k, 0]))
        return self._smart_kick(i, target[0], target[1], target[2], 0.96)

    # --- DRIBBLE (§4.5) ------------------------------------------------------------------------

    def _field_value(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """agent2d SampleFieldEvaluator: x + max(0, 40 - goal distance) + 1e6 if can shoot."""
        gd = np.sqrt((PITCH_HALF_LENGTH - x) ** 2 + y * y)
        value = x + np.maximum(0.0, 40.0 - gd)
        near = gd <= 17.0
        if near.any():
            value[near] += 1e6 * self._can_shoot_from(x[near], y[near])
        return value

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
            margin = 20.0 * _DEG + np.arcsin(np.minimum(1.0, ctrl / np.maximum(od, 1e-9)))
            gap = np.abs(np.remainder(shot - np.arctan2(oy, ox) + _PI, _TWO_PI) - _PI)
            clear &= (od > 20.0) | (gap >= margin)
        return clear.any(1)

    def _dribble(self, i: int) -> tuple[int, float, float]:
        """Short-dribble chain action of length 1 (§4.5) over 16 directions x 3 dash counts."""
        if self.dribble_preprocess_wins:
            pre = self._dribble_preprocess(i)
            if pre is not None:
                return pre
        x, y, vx, vy, body = self.px[i], self.py[i], self.pvx[i], self.pvy[i], self.body[i]
        bx, by, bvx, bvy = self.bx, self.by, self.bvx, self.bvy
        # --- turns after the kick cycle (speed decaying), at most 2; backward dirs dropped
        s = math.sqrt(vx * vx + vy * vy) * PLAYER_DECAY
        t1 = _PI / (1.0 + INERTIA_MOMENT * s) + 1e-9
        t2 = t1 + _PI / (1.0 + INERTIA_MOMENT * s * PLAYER_DECAY)
        n_t = (_DR_ABS_REL > 1e-9).astype(np.int64) + (_DR_ABS_REL > t1) + (_DR_ABS_REL > t2)
        ang = body + _DR_REL
        ux = np.cos(ang)
        uy = np.sin(ang)
        ok = n_t < 3
        if x < 16.0:
            ok &= ux >= _COS_100
        n = np.minimum(1 + n_t + _DR_ND, 60)  # cycles until the trap
        fpn = _FP_NP[n]
        tx = x + vx * fpn + _DR_AHEAD * ux
        ty = y + vy * fpn + _DR_AHEAD * uy
        fac = (1.0 - BALL_DECAY) / (1.0 - _BALL_DECAY_POW[n])
        wx = (tx - bx) * fac
        wy = (ty - by) * fac
        a_max = self._max_accel(i)
        ok &= (np.abs(tx) <= 51.5) & (np.abs(ty) <= 33.0)
        ok &= (wx - bvx) ** 2 + (wy - bvy) ** 2 <= a_max * a_max
        ok &= wx * wx + wy * wy <= BALL_SPEED_MAX * BALL_SPEED_MAX
        cx = bx + wx - x - vx
        cy = by + wy - y - vy
        ok &= cx * cx + cy * cy >= 0.485 * 0.485  # the kicked ball must not hit the kicker
        limit = n + (tx < 30.0)
        for k in (_GOALIE, _DEFENDER):
            ox, oy = self.px[k], self.py[k]
            if (ox - x) ** 2 + (oy - y) ** 2 > 400.0 or ox < bx - 4.0 or not ok.any():
                continue
            ctrl: np.ndarray | float = KICKABLE_AREA
            if k == _GOALIE:
                ctrl = np.where(
                    (tx >= PENALTY_AREA_X) & (np.abs(ty) <= PENALTY_AREA_HALF_WIDTH),
                    CATCHABLE_AREA_LENGTH,
                    KICKABLE_AREA,
                )
            ddx = tx - ox - self.pvx[k] * fpn
            ddy = ty - oy - self.pvy[k] * fpn
            dd = np.sqrt(ddx * ddx + ddy * ddy)
            steps = self._steps(ddx, ddy, dd, ctrl, dd - 0.5 * ctrl - 0.2, self.body[k])
            ok &= steps > limit
        idx = np.flatnonzero(ok)
        if idx.size:
            value = self._field_value(tx[idx], ty[idx])
            k = int(np.argmax(value))
            if value[k] > self._field_value(np.array([bx]), np.array([by]))[0]:
                c = idx[k]
                return self._kick_to(i, float(wx[c]), float(wy[c]))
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
        d = self._dball[g]
        bx, by = self.bx, self.by
        if (
            d < CATCHABLE_AREA_LENGTH
            and _in_penalty_area(bx, by, 1.0)
            and self.since_catch > CATCH_BAN_CYCLES
        ):
            return (_C_CATCH, 0.0, 0.0)
        self_min = r[g]
        mate_min = r[_DEFENDER]
        opp_min = min(r[0], r[1])
        nbx = bx + self.bvx
        nby = by + self.bvy
        chase = False
        if self_min < _NEVER:
            if nbx > PITCH_HALF_LENGTH - 8.0 and abs(nby) < 10.01 and not self._kick[_DEFENDER]:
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
                    _in_penalty_area(ix, iy, thr)
                    and ix <= PITCH_HALF_LENGTH
                    and opp_min > self_min - 2
                ):
                    gd = math.hypot(ix - self.px[g], iy - self.py[g])
                    chase = all(
                        math.hypot(ix - self.px[k], iy - self.py[k]) > gd - 2.0 for k in (0, 1)
                    )
        if chase:
            return self._intercept(g)
        if (self._kick[0] or self._kick[1]) and self.tackle_probability(g, False) >= 0.8:
            return self._clear_tackle(g, False)
        # --- basic position
        if self._kick[0] or self._kick[1] or self._kick[_DEFENDER]:
            ball_t = 0
        else:
            ball_t = min(mate_min, opp_min)
        b_x, b_y = self._ball_at(ball_t)
        side = 1.0 if b_y >= 0.0 else -1.0
        post_y = side * GOAL_HALF_WIDTH
        if (
            abs(b_y) > 10.01
            and abs(math.atan2(PITCH_HALF_LENGTH - b_x, abs(b_y) - GOAL_HALF_WIDTH)) <= 50.0 * _DEG
        ):
            tx, ty = 51.5, post_y
        elif b_x > 44.5 and abs(b_y) > 9.01:
            tx, ty = 49.8, side * 6.91
        else:
            fx, fy = self._ball_at(min(ball_t, 5))
            denom = 59.5 - fx
            yy = fy * (59.5 - 49.8) / denom if denom > 1e-6 else fy
            tx, ty = 49.8, max(-6.51, min(6.51, yy))
        power = 100.0 if abs(tx - self.px[g]) > 3.0 else 60.0
        cmd = self._go_to(g, tx, ty, 0.5, power)
        return self._turn_to(g, self.bx, self.by) if cmd is None else cmd

    def _defender_cmd(self) -> tuple[int, float, float]:
        """RoleCenterBack (§5.2): hold its ball, tackle, intercept, else the formation."""
        j = _DEFENDER
        if self._kick[j]:
            return self._hold(j, (0, 1))
        r = self._reach
        self_min = r[j]
        mate_min = r[_GOALIE]
        opp_min = min(r[0], r[1])
        foul = not _in_penalty_area(self.bx, self.by, -0.5)
        if self._dball[j] < TACKLE_DIST and (
            self._kick[0]
            or self._kick[1]
            or self._ball_to_own_goal()
            or opp_min + 3 < min(self_min, mate_min)
        ):
            if self.tackle_probability(j, foul) >= 0.8:
                return self._clear_tackle(j, foul)
        if (
            self_min < _NEVER
            and not self._kick[_GOALIE]
            and (self_min <= 3 or (self_min <= mate_min and self_min < opp_min + 3))
        ):
            return self._intercept(j)
        bsx, bsy = self._ball_at(min(r))
        hx, hy = _defender_home(bsx, bsy)
        hx = min(hx, PITCH_HALF_LENGTH - 1.0)
        power = 100.0 if self.bx > self.px[j] else 76.5
        cmd = self._go_to(j, hx, hy, max(1.0, 0.1 * self._dball[j]), power)
        return self._turn_to(j, self.bx, self.by) if cmd is None else cmd

    # ------------------------------------------------------------------------------------------
    # features (S§2.4, §3)
    # ------------------------------------------------------------------------------------------

    def features(self) -> list[float]:
        """The two learners' 24 high-level features, concatenated (48 floats)."""
        px, py = self.px, self.py
        bx, by = self.bx, self.by
        sqrt = math.sqrt
        atan2 = math.atan2
        gx, gy = px[_GOALIE], py[_GOALIE]
        dfx, dfy = px[_DEFENDER], py[_DEFENDER]
        sx_scale = 2.0 / (X_MAX - X_MIN)
        d_scale = 2.0 / MAX_R
        nx = [_clip1((v - X_MIN) * sx_scale - 1.0) for v in px]
        ny = [_clip1(v / Y_MAX) for v in py]
        nbx = _clip1((bx - X_MIN) * sx_scale - 1.0)
        nby = _clip1(by / Y_MAX)
        # per attacker: distances to goalie / defender, goal opening, closest opponent
        d_g = [0.0, 0.0]
        d_d = [0.0, 0.0]
        goal_open = [0.0, 0.0]
        for i in (0, 1):
            x, y = px[i], py[i]
            d_g[i] = sqrt((gx - x) ** 2 + (gy - y) ** 2)
            d_d[i] = sqrt((dfx - x) ** 2 + (dfy - y) ** 2)
            goal_open[i] = _open_angle2(
                x,
                y,
                atan2(-GOAL_HALF_WIDTH - y, PITCH_HALF_LENGTH - x),
                atan2(GOAL_HALF_WIDTH - y, PITCH_HALF_LENGTH - x),
                gx,
                gy,
                d_g[i],
                dfx,
                dfy,
                d_d[i],
                1e9,
            )
        closest = [_clip1(min(d_g[i], d_d[i]) * d_scale - 1.0) for i in (0, 1)]
        open_n = [2.0 * a / _PI - 1.0 for a in goal_open]
        ck = CLIENT_KICKABLE * CLIENT_KICKABLE
        out: list[float] = []
        for i in (0, 1):
            j = 1 - i
            x, y = px[i], py[i]
            dgx = PITCH_HALF_LENGTH - x
            tdx = px[j] - x
            tdy = py[j] - y
            tm_ang = atan2(tdy, tdx)
            pass_open = _open_angle2(
                x,
                y,
                tm_ang - _PI / 4,
                tm_ang + _PI / 4,
                gx,
                gy,
                d_g[i],
                dfx,
                dfy,
                d_d[i],
                sqrt(tdx * tdx + tdy * tdy),
            )
            if pass_open > _PI / 2:
                pass_open = _PI / 2
            if d_g[i] <= d_d[i]:
                first, second = _GOALIE, _DEFENDER
            else:
                first, second = _DEFENDER, _GOALIE
            out += (
                nx[i],
                ny[i],
                self.body[i] / _PI,
                nbx,
                nby,
                1.0 if (bx - x) ** 2 + (by - y) ** 2 < ck else -1.0,
                _clip1(sqrt(dgx * dgx + y * y) * d_scale - 1.0),
                atan2(-y, dgx) / _PI,
                open_n[i],
                closest[i],
                open_n[j],
                closest[j],
                2.0 * pass_open / _PI - 1.0,
                nx[j],
                ny[j],
                float(UNUMS[j]),
                nx[first],
                ny[first],
                float(UNUMS[first]),
                nx[second],
                ny[second],
                float(UNUMS[second]),
                1.0 if self.last_ok[i] else -1.0,
                2.0 * self.stamina[i] / STAMINA_MAX - 1.0,
            )
        return out
