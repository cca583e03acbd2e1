"""HFO 2v2: Half Field Offense, 2 learning attackers vs goalie + defender (PettingZoo ParallelEnv).

| | |
|---|---|
| Id | `hfo-2v2` |
| Import | `from eaa_cli.envs import make; env = make("hfo-2v2")` |
| Backend | `"sim"`: built-in simulator (`hfo.sim`); `"server"`: a running HFO (`hfo.server`) |
| Parallel API | yes (`HfoEnv`); fast array path `reset_arrays` / `step_arrays` |
| Agents | `agents = ["offense_7", "offense_11"]` (index 0 = unum 7, 1 = unum 11) |
| Action space | `Discrete(5)`: 0 SHOOT, 1 DRIBBLE, 2 PASS, 3 MOVE, 4 NOOP |
| Action mask | `obs[agent]["action_mask"]`: kickable -> {SHOOT, DRIBBLE, PASS}, else {MOVE} |
| Observation | `obs[agent]["observation"]`, HFO's 24 high-level features, float32 |
| State | `state()`, both agents' features, (48,) float32 |
| Step | one rcssserver cycle (100 ms) for both agents |
| Step limit | 1000 cycles per trial (`episode_limit`, OUT_OF_TIME) |

## Description

The HFO task of "Explainable Action Advising for Multi-Agent Reinforcement Learning" (Guo et al.,
ICRA 2023): Half Field Offense (Hausknecht et al., 2016) with 2 learning attackers (unums 7 and
11) against agent2d's goalie (unum 1) and one field defender (unum 2), launched as
`bin/HFO --offense-agents=2 --defense-npcs=2 --defense-team=base --fullstate` (spec
`spec/pacman_hfo_original.md` §2, cited S§x). The real game needs the RoboCup server, so this
env simulates it (`spec/hfo_simulator.md`, cited §x) behind the contract a real-server adapter
shares (§8.2): the same observation layout and normalisation, action ids, status codes, reset
distribution, referee tests and their order, time limits, reward and decision epochs.

**What is exact.** The observation (layout, HFO's normalisation, the open-angle algorithm), the
action ids, the status codes, the reset distribution, the referee (its tests, their order and
the one-cycle-late out-of-bounds call), the frame and untouched limits, the reward, the decision
epochs and the post-terminal NOOP steps. The cycle physics is rcssserver's with its default
constants (§2): kick rate and kick noise, dash and turn with inertia, speed and acceleration caps,
polar ball/player noise, decay, the update order, ball-player collisions, goalie catch and tackle.

**What is approximated** (§0, §8.1): agent2d's planners become rules with the same inputs,
outputs and timing: MOVE (Bhv_BasicMove: intercept or formation position; a reach-cycle
estimate stands in for the intercept table), SHOOT (ShootGenerator: 25 targets x first speeds,
interception test, score; SmartKick), PASS (Force_Pass: direct and two rotated routes at an
arrival speed of about 1.5 m/cycle), DRIBBLE (the short-dribble chain action of length 1: 16
directions x 3 dash counts, opponent reach test, agent2d's field value, else hold the ball), the
goalie (catch, chase, tackle, basic position) and the defender (hold, tackle, intercept,
formation). Formations are linear fits to agent2d's Delaunay file (the defender's follows the
spec's sample points). Not reproduced: stamina effects (stamina is still reported in feature
23; effort stays 1), heterogeneous types, player-player and goal-post collisions, foul calls,
the attackers' tackle in MOVE (rare, optional in §4.2), say / hear / view, client timing (a late
command missing a cycle), and the defender's own chain play (it holds the ball, which the
referee calls a capture two cycles later). Goal rates and learning
speed therefore differ from the real server; compare advice methods within one backend only.

**Decision epochs.** As in HFO's SARSA drivers (S§2.5-2.6), an agent decides only when it can
kick (feature 5 = +1, ball within 1.030 m); otherwise its driver sends MOVE. The array API says
this with the action mask: a kickable agent's mask allows exactly SHOOT, DRIBBLE and PASS; any
other agent's mask allows only MOVE, so a learner or teacher sees one legal action and a training
loop can skip that agent's step (the cycles between decisions are invisible to SARSA; γ = 1 over
a semi-MDP). An action outside the mask is still executed as HFO would: SHOOT, DRIBBLE or PASS
without the ball issues no command (feature 22 = -1), MOVE runs Bhv_BasicMove, NOOP does
nothing. Multi-kick SmartKicks return after their preparatory kick, and the agent must choose the
same action again at its next kickable cycle, as in real HFO (§4.6).

## Action Space

| action | name | HFO id | meaning |
|---|---|---|---|
| 0 | SHOOT | 9 | best shot course on the goal (ShootGenerator + SmartKick) |
| 1 | DRIBBLE | 11 | short dribble (kick ahead and chase) or hold the ball |
| 2 | PASS | 10 | pass to the teammate (the unum in feature 15 is the implied parameter) |
| 3 | MOVE | 8 | without the ball: intercept it or go to the formation position |
| 4 | NOOP | 13 | no body command |

## Observation Space

HFO's high-level feature set for T = 1 teammate and O = 2 opponents (S§2.4, §3). n(v; lo, hi) =
2(v - lo)/(hi - lo) - 1, clamped to [-1, 1]; x in [-5.25, 57.75], y in [-37.4, 37.4], distances in
[0, 85.9] (√(52.5² + 68²)), angles in [-π, π], open angles in [0, π], stamina in [0, 8000].
Angles are global (atan2 in the offense frame), not body-relative.

| index | feature | value |
|---|---|---|
| 0, 1 | self x, self y | n(x), n(y) |
| 2 | self body angle | θ / π |
| 3, 4 | ball x, ball y | n(x), n(y) |
| 5 | able to kick | +1 if the ball is within 1.030 m, else -1 |
| 6 | goal-centre distance | n(‖(52.5, 0) - p‖; 0, 85.9) |
| 7 | goal-centre angle | atan2(-y, 52.5 - x) / π |
| 8 | goal opening angle | n(largest gap between the posts left by the opponents; 0, π) |
| 9 | closest-opponent distance | n(·; 0, 85.9) |
| 10 | teammate goal opening angle | as 8, from the teammate |
| 11 | teammate closest-opponent distance | as 9, from the teammate |
| 12 | pass opening angle to the teammate | n(·; 0, π) over teammate bearing ± π/4 (≤ 0) |
| 13, 14, 15 | teammate x, y, unum | n(x), n(y), raw 7 or 11 |
| 16-21 | opponents (x, y, unum) by distance from self | n(x), n(y), raw 1 (goalie) or 2 |
| 22 | last action status | +1 if the previous action issued its command, else -1 |
| 23 | stamina | n(stamina; 0, 8000) |

Open angles use HFO's `calcLargestOpenAngle`: every opponent at distance d and bearing φ splits
the open intervals overlapping [φ - h, φ + h], h = atan2(0.5425, d); no angle wrapping. The
pass angle counts only opponents nearer than the teammate. The SARSA learners keep raw indices
6-13 (S§2.4; index 13 is the teammate's x). Names: `env.feature_names`.

## Rewards

One team reward per cycle, the same for both agents: +1 GOAL, -1 CAPTURED_BY_DEFENSE, -1
OUT_OF_BOUNDS, 0 otherwise (OUT_OF_TIME included), as the SARSA agents' `getReward` (S§2.3).

## Starting State

HFO's reset (S§2.3): ball x ~ U[0, 10.5], y ~ U[-27.2, 27.2]; the 10 attacker offsets are
shuffled and attacker k (unum 7 first) takes offset (ox, oy)_k: x = ball x + 10.5·(U + ox),
y = ball y + 10.5·(U + oy), clipped to x in [-0.1, 52.5], |y| <= 27.2; the goalie at (52.5, 0);
the defender at x ~ U[42, 52.5], y ~ U[-27.2, 27.2]. Velocities are zero, stamina is full, body
angles keep their previous values (a seeded reset restarts the "server": bodies 0 for the
offense, π for the defense). Then, as HFO's `step()` takes 3 NOOP steps after a terminal cycle
and the server resets one frame after it, `post_terminal_noops - 1` = 2 cycles are simulated
with both learners on NOOP while the NPCs play: the first observation is 2 cycles into the trial
and the frame clock is already at 2.

## Episode End

The referee tests, after movement, in this order (§6):

1. *Termination*, GOAL (status 1): the ball crossed x = 52.585 with |y| <= 7.07 at the crossing.
2. *Termination*, OUT_OF_BOUNDS (3): the **previous** ball position had x < 0, x > 52.5 or
   |y| > 34 (so the call comes one cycle late).
3. *Termination*, CAPTURED_BY_DEFENSE (2): the defense's possession counter reached 2 (+1 per
   cycle with a defender within 1.085 m of the ball; reset by a cycle with only attackers in
   range), or immediately when the goalie is the player found in range.
4. OUT_OF_TIME (4): *termination* when the ball has been untouched (nobody within 1.085 m) for
   more than `untouched_limit` (100) cycles; *truncation* when more than `episode_limit` (1000)
   cycles have passed since the reset. The SARSA agents do not bootstrap on either (R = 0).

`info["status"]` carries the HfoStatus code (`HfoStatus`), `info["cycle"]` the frame clock.

## Arguments

```python
make("hfo-2v2", backend="sim", n_offense=2, n_defense=2, episode_limit=1000,
     untouched_limit=100, post_terminal_noops=3, shoot_fallback="stale",
     dribble_preprocess_wins=False, noise=True)
```

| parameter | type | default | description |
|---|---|---|---|
| backend | "sim" or "server" | "sim" | the simulator, or a running HFO server (`HfoServerEnv`) |
| n_offense | int | 2 | learning attackers; only 2 is supported |
| n_defense | int | 2 | goalie + field defender; only 2 is supported |
| episode_limit | int | 1000 | frames per trial (`--frames-per-trial`) |
| untouched_limit | int | 100 | untouched-ball cycles allowed (`--untouched-time`) |
| post_terminal_noops | int | 3 | NOOP steps HFO takes after a terminal (first one = reset frame) |
| shoot_fallback | "stale" or "best_ignoring_interception" | "stale" | SHOOT with no safe course |
| dribble_preprocess_wins | bool | False | agent2d preprocessing replaces the dribble |
| noise | bool | True | rcssserver's ball/player/kick/turn/tackle noise |

`backend="server"` returns an `eaa_cli.envs.hfo.server.HfoServerEnv` (same interface, fields
`port=6000, server_addr="localhost", team_name="base_left", config_dir=None,
transport="process", timeout_s=30.0`; the simulator-only fields keep their defaults there); its
module docstring is the manual.

`render_mode="ansi"` makes `render()` return a text picture. `snapshot()` returns the state as an
`HfoState`; `set_state(state)` installs one (tests, demos); `render_png(env_or_frames, path)` and
`render_gif(frames, path)` draw the half field with matplotlib.

The simulator core is `hfo.sim.HfoSim`, or its mypyc-compiled build when `make install` made one
and it matches the source (`eaa_cli.envs.hfo.native`; `EAA_HFO_SIM=auto|python|compiled`); both
play the same game bit for bit. `env.sim_core` says which one runs.

## Differences from the original code

- A simulator instead of rcssserver + agent2d (above); §8.1 of the spec lists what changes.
- One process steps both learners in lock step; real HFO runs each agent in its own process.
- Seeded: one `np.random.Generator` (re-created by `reset(seed=...)`) drives the reset and all
  noise; the server's seed was the clock.
- The defender's formation follows the spec's sample points (ball (0,0) -> (15.5, 5.4), ...),
  which its printed linear fit misses by up to 3.6 m.

## Version History

* v0: initial release (spec/hfo_simulator.md).
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Sequence
from dataclasses import fields
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from eaa_cli.envs.hfo.interface import (
    JOINT_MASKS,
    REWARDS,
    TERMINAL_STATUSES,
    HfoConfig,
    HfoInterface,
)
from eaa_cli.envs.hfo.native import (
    SimCore,
    select_sim_core,
)
from eaa_cli.envs.hfo.server import HfoServerEnv
from eaa_cli.envs.hfo.sim import HfoSim
from eaa_cli.envs.hfo.sim_geometry import (
    N_ACTIONS,
    N_FEATURES,
    NOOP,
    HfoStatus,
)
from eaa_cli.envs.hfo.sim_physics import HfoState
from eaa_cli.errors import (
    ConfigError,
    is_int,
    is_real,
)

__all__ = ["HfoEnv"]

logger = logging.getLogger(__name__)

_PACK_OBS = struct.Struct(f"{2 * N_FEATURES}f").pack
"""Both learners' features as float32 bytes (rounded as a float32 array would be)."""
_OBS_SHAPE = (2, N_FEATURES)
_F32 = np.dtype(np.float32)
_OUT_OF_TIME = int(HfoStatus.OUT_OF_TIME)
_IN_GAME = int(HfoStatus.IN_GAME)


class HfoEnv(HfoInterface):
    """HFO 2v2 offense as a PettingZoo ``ParallelEnv`` (see the module docstring).

    The PettingZoo methods ``reset`` / ``step`` wrap the array fast path ``reset_arrays`` /
    ``step_arrays``, which training loops should call directly. One step is one server cycle.

    Examples
    --------
    >>> env = HfoEnv(HfoConfig())
    >>> obs, masks = env.reset_arrays(seed=0)
    >>> obs.shape, masks.shape, env.state().shape
    ((2, 24), (2, 5), (48,))
    """

    replayable = True
    """reset with a seed and given the same actions, the simulator makes the same cycles (its draws
    come from the reset's seed); a real server (``HfoServerEnv``) does not promise it"""

    def __new__(cls, config: HfoConfig | None = None, *, render_mode: str | None = None) -> Any:
        """``HfoEnv(config)`` with ``config.backend == "server"`` builds an ``HfoServerEnv``.

        The registry's entry point (``eaa_cli.envs.hfo:HfoEnv``) and every ``HfoEnv(config)``
        call thus reach the real-server adapter unchanged; that class shares this one's
        interface (``HfoInterface``) but is not a subclass, so Python does not run
        ``HfoEnv.__init__`` on it.
        """
        if cls is HfoEnv and isinstance(config, HfoConfig) and config.backend == "server":
            return HfoServerEnv(config, render_mode=render_mode)
        return super().__new__(cls)

    def __init__(self, config: HfoConfig | None = None, *, render_mode: str | None = None) -> None:
        config = HfoConfig() if config is None else config
        if not isinstance(config, HfoConfig):
            raise ConfigError(f"'config' must be an HfoConfig; got {type(config).__name__}.")
        self._init_interface(config, render_mode)
        self._core = select_sim_core()
        self._sim: HfoSim = self._core.sim_class(
            episode_limit=config.episode_limit,
            untouched_limit=config.untouched_limit,
            shoot_fallback=config.shoot_fallback,
            dribble_preprocess_wins=config.dribble_preprocess_wins,
            noise=config.noise,
            rng=self.np_random,
        )
        self._obs: bytes = bytes(4 * 2 * N_FEATURES)  # the last features, packed as float32

    # ------------------------------------------------------------------------------------------
    # descriptive attributes
    # ------------------------------------------------------------------------------------------

    def _use_rng(self, rng: np.random.Generator) -> None:
        self._sim.set_rng(rng)

    @property
    def sim_core(self) -> SimCore:
        """Which simulator core runs (compiled or pure Python) and why (``hfo.native``)."""
        return self._core

    @property
    def status(self) -> HfoStatus:
        """Status of the last simulated cycle."""
        return HfoStatus(self._sim.status)

    @property
    def cycle(self) -> int:
        """Cycles since the current trial was placed (the frames-per-trial clock)."""
        return self._sim.t

    # ------------------------------------------------------------------------------------------
    # fast array path (the one core; the PettingZoo methods wrap it)
    # ------------------------------------------------------------------------------------------

    def reset_arrays(self, seed: int | None = None) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        """Start a trial; re-seed ``np_random`` (and restart the "server") when ``seed`` is given.

        Returns
        -------
        obs : (2, 24) float32 features, row 0 = offense_7, row 1 = offense_11 (a fresh array)
        masks : (2, 5) int8 action masks (a fresh array)
        """
        sim = self._sim
        if seed is not None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
            sim.fresh_server()
        while True:
            sim.place()
            sim.last_ok = [False, False]
            for _ in range(self.config.warmup_cycles):  # HFO's post-terminal NOOP steps
                if sim.cycle(NOOP, NOOP) != _IN_GAME:
                    break  # e.g. a ball placed at x = 0 pushed out by a collision
            else:
                return self._start_episode()
            logger.debug("trial ended during the reset NOOPs (%s); placing again", sim.status)

    def set_state(self, state: HfoState) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        """Continue from ``state`` instead of a random placement (tests, demos).

        Nothing is drawn from ``np_random`` and no NOOP cycles are run; the referee counters,
        the clock and the last-action statuses come from ``state``.

        Returns
        -------
        obs, masks : as ``reset_arrays``

        Raises
        ------
        ConfigError
            a field has the wrong number of entries or a non-finite value.
        """
        if not isinstance(state, HfoState):
            raise ConfigError(f"'state' must be an HfoState; got {type(state).__name__}.")
        pairs = {"ball": 1, "ball_vel": 1, "players": 4, "player_vels": 4}
        for name, count in pairs.items():
            value = getattr(state, name)
            rows = [value] if count == 1 else list(value)
            if len(rows) != count or not all(
                len(row) == 2 and all(is_real(v) for v in row) for row in rows
            ):
                what = "an (x, y) pair" if count == 1 else f"{count} finite (x, y) pairs"
                raise ConfigError(f"'{name}' must be {what}; got {value!r}.")
        for name in ("bodies", "stamina"):
            value = getattr(state, name)
            if len(value) != 4 or not all(is_real(v) for v in value):
                raise ConfigError(f"'{name}' must hold 4 finite numbers; got {value!r}.")
        for name in ("cycle", "untouched", "take_time"):
            value = getattr(state, name)
            if not (is_int(value) and value >= 0):
                raise ConfigError(f"'{name}' must be an int >= 0; got {value!r}.")
        if len(state.tackle_frozen) != 4 or not all(
            is_int(v) and v >= 0 for v in state.tackle_frozen
        ):
            raise ConfigError(
                f"'tackle_frozen' must hold 4 ints >= 0; got {state.tackle_frozen!r}."
            )
        if len(state.last_action_ok) != 2:
            raise ConfigError(f"'last_action_ok' must hold 2 bools; got {state.last_action_ok!r}.")
        self._sim.install(state)
        return self._start_episode()

    def snapshot(self) -> HfoState:
        """The current simulator state (positions, velocities, bodies, counters) as a frame."""
        assert self._has_reset, "Call reset_arrays/reset before snapshot()."
        state = self._sim.snapshot()
        if type(state) is not HfoState:  # the compiled core's twin of the dataclass
            state = HfoState(**{f.name: getattr(state, f.name) for f in fields(HfoState)})
        return state

    def _start_episode(self) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        self._needs_reset = False
        self._has_reset = True
        self.agents = list(self.possible_agents)
        return self._observe()

    def _observe(self) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        sim = self._sim
        packed = _PACK_OBS(*sim.features())
        self._obs = packed
        obs = np.ndarray(_OBS_SHAPE, _F32, packed).copy()
        return obs, JOINT_MASKS[sim.kickable_pair()].copy()

    def step_arrays(
        self, actions: Sequence[int] | NDArray[np.integer]
    ) -> tuple[NDArray[np.float32], NDArray[np.int8], float, bool, bool, dict[str, int]]:
        """Simulate one cycle with the joint action ``(offense_7 action, offense_11 action)``.

        Returns
        -------
        obs : (2, 24) float32 features after the cycle (a fresh array)
        masks : (2, 5) int8 masks for the next cycle (a fresh array)
        reward : team reward, +1 GOAL, -1 CAPTURED_BY_DEFENSE or OUT_OF_BOUNDS, else 0
        terminated : GOAL, CAPTURED_BY_DEFENSE, OUT_OF_BOUNDS, or OUT_OF_TIME by the untouched
            limit
        truncated : OUT_OF_TIME by the frame limit
        info : ``{"status": HfoStatus value, "cycle": frames since the reset}``
        """
        assert not self._needs_reset, (
            "Call reset_arrays/reset before step_arrays (the episode ended)."
        )
        a0 = int(actions[0])
        a1 = int(actions[1])
        assert 0 <= a0 < N_ACTIONS, f"offense_7 action {a0!r} invalid (0..{N_ACTIONS - 1})"
        assert 0 <= a1 < N_ACTIONS, f"offense_11 action {a1!r} invalid (0..{N_ACTIONS - 1})"
        sim = self._sim
        status = sim.cycle(a0, a1)
        terminated = status in TERMINAL_STATUSES
        truncated = False
        if status == _OUT_OF_TIME:
            truncated = sim.t > self.config.episode_limit
            terminated = not truncated
        if terminated or truncated:
            self._needs_reset = True
            self.agents = []
        obs, masks = self._observe()
        return (
            obs,
            masks,
            REWARDS[status],
            terminated,
            truncated,
            {"status": status, "cycle": sim.t},
        )

    def state(self) -> NDArray[np.float32]:
        """The global state, (48,) float32: offense_7's features, then offense_11's."""
        assert self._has_reset, "Call reset_arrays/reset before state()."
        return np.frombuffer(self._obs, np.float32).copy()

    def close(self) -> None:
        """Nothing to release."""
