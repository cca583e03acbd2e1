"""A corridor of ``length`` cells; the walker starts in the middle and must reach the end the sign
points at (+10, the episode ends). Stepping into the wall is masked.

What eaa asks of an env, all here: a PettingZoo ``ParallelEnv`` whose observations are
``{"observation", "action_mask"}`` dicts; the array path ``reset_arrays(seed) -> (obs, masks)``
and ``step_arrays(actions) -> (obs, masks, reward, terminated, truncated, info)`` with one row per
agent; ``state()`` for the centralised critic; ``config.episode_limit``; ``obs_dim``,
``state_dim``, ``n_actions``; ``feature_names`` and ``action_names`` (the explanations print
them); ``feature_set`` and ``local_features`` (reflection checks advice against them).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

AGENTS = ("walker",)
ACTIONS = ("left", "right", "stay")


@dataclass(frozen=True)
class CorridorConfig:
    """The options ``eaa_cli.envs.make("corridor-v0", **options)`` accepts."""

    length: int = 7
    """cells in the corridor (odd, >= 3)"""
    episode_limit: int = 20
    """steps before the episode is truncated"""

    def __post_init__(self) -> None:
        if self.length < 3 or self.length % 2 == 0:
            raise ValueError(f"'length' must be odd and >= 3; got {self.length}")
        if self.episode_limit < 1:
            raise ValueError(f"'episode_limit' must be >= 1; got {self.episode_limit}")


class CorridorEnv(ParallelEnv):  # type: ignore[misc]
    """One walker, a corridor, a sign; PettingZoo parallel API plus eaa's array path."""

    metadata = {"name": "corridor_v0", "render_modes": ["ansi"], "is_parallelizable": True}

    def __init__(self, config: CorridorConfig | None = None, *, render_mode: str | None = None):
        self.config = config or CorridorConfig()
        self.render_mode = render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        n = self.config.length
        self.obs_dim = n + 2  # walker here (one flag per cell), goal left, goal right
        self.state_dim = self.obs_dim
        self.n_actions = len(ACTIONS)
        self._obs_space = spaces.Dict(
            {
                "observation": spaces.Box(0.0, 1.0, (self.obs_dim,), np.float32),
                "action_mask": spaces.Box(0, 1, (self.n_actions,), np.int8),
            }
        )
        self._act_space = spaces.Discrete(self.n_actions)
        self.state_space = spaces.Box(0.0, 1.0, (self.state_dim,), np.float32)
        self._np_random, _ = seeding.np_random()
        self._pos = n // 2
        self._goal = 0
        self._t = 0

    # --- what eaa reads ----------------------------------------------------------------------
    @property
    def feature_names(self) -> tuple[str, ...]:
        cells = tuple(f"cell {i}: walker here" for i in range(self.config.length))
        return cells + ("sign: goal left", "sign: goal right")

    @property
    def action_names(self) -> tuple[str, ...]:
        return ACTIONS

    @property
    def feature_set(self) -> frozenset[str]:
        """Every feature can be set in this env (a variant without the sign would drop two)."""
        return frozenset(self.feature_names)

    def local_features(self, agent_idx: int, obs_row: Any) -> tuple[int, ...]:
        """The walker sees the whole corridor: every feature is in its view."""
        return tuple(range(self.obs_dim))

    def state(self) -> np.ndarray:
        return self._observe()[0]

    def reset_arrays(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        self._pos = self.config.length // 2
        self._goal = 0 if self._np_random.random() < 0.5 else self.config.length - 1
        self._t = 0
        self.agents = list(self.possible_agents)
        return self._observe(), self._masks()

    def step_arrays(self, actions: Any) -> tuple[np.ndarray, np.ndarray, float, bool, bool, dict]:
        move = (-1, 1, 0)[int(actions[0])]
        self._pos = int(np.clip(self._pos + move, 0, self.config.length - 1))
        self._t += 1
        terminated = self._pos == self._goal
        truncated = not terminated and self._t >= self.config.episode_limit
        if terminated or truncated:
            self.agents = []
        return self._observe(), self._masks(), 10.0 if terminated else 0.0, terminated, truncated, {}

    def _observe(self) -> np.ndarray:
        obs = np.zeros((1, self.obs_dim), np.float32)
        obs[0, self._pos] = 1.0
        obs[0, self.config.length + (self._goal != 0)] = 1.0
        return obs

    def _masks(self) -> np.ndarray:
        return np.array(
            [[self._pos > 0, self._pos < self.config.length - 1, True]], dtype=np.int8
        )

    # --- PettingZoo API (wrappers over the array path) ---------------------------------------
    def observation_space(self, agent: str) -> spaces.Dict:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, masks = self.reset_arrays(seed)
        return self._dicts(obs, masks), {a: {} for a in self.agents}

    def step(self, actions: dict[str, int]):
        agents = list(self.agents)
        obs, masks, reward, term, trunc, _ = self.step_arrays([actions[a] for a in agents])
        out = self._dicts(obs, masks, agents)
        return (
            out,
            {a: reward for a in agents},
            {a: term for a in agents},
            {a: trunc for a in agents},
            {a: {} for a in agents},
        )

    def _dicts(self, obs: np.ndarray, masks: np.ndarray, agents: list[str] | None = None):
        agents = self.possible_agents if agents is None else agents
        return {
            a: {"observation": obs[i], "action_mask": masks[i]} for i, a in enumerate(agents)
        }

    def render(self) -> str | None:
        row = ["."] * self.config.length
        row[self._goal] = "G"
        row[self._pos] = "W"
        return "".join(row)

    def close(self) -> None:
        pass
