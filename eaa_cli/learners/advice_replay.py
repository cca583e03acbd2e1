"""Advice replay: the advised training episodes a COMA student keeps imitating.

With ``ComaConfig.advice_replay = N`` a :class:`~eaa_cli.learners.coma.ComaLearner` keeps the last
N training episodes that held fresh teacher advice, and after each update's own gradients it also
takes an imitation gradient on the advised steps of one of them, oldest first and in turn. The
demonstrations then keep training the network after the budget is spent, as DQfD keeps its
demonstration data for the whole run (Hester et al., "Deep Q-learning from Demonstrations", AAAI
2018). This module is the buffer; the gradient is the learner's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

__all__ = ["Demonstration", "AdviceReplay"]

_FIELDS = ("obs", "actions", "masks", "advised")


@dataclass(frozen=True)
class Demonstration:
    """One advised training episode of T steps."""

    obs: NDArray[np.float32]
    """(T, n_agents, obs_dim) observations before each step"""
    actions: NDArray[np.int64]
    """(T, n_agents) executed actions"""
    masks: NDArray[np.int8]
    """(T, n_agents, n_actions) availability"""
    advised: NDArray[np.bool_]
    """(T, n_agents) True where the executed action was fresh teacher advice"""


class AdviceReplay:
    """A first-in first-out buffer of at most ``capacity`` demonstrations, read in turn.

    Examples
    --------
    >>> import numpy as np
    >>> replay = AdviceReplay(2)
    >>> for k in range(3):
    ...     replay.add(np.zeros((1, 2, 4)), np.zeros((1, 2)), np.ones((1, 2, 3)),
    ...                np.array([[True, k == 2]]))
    >>> [int(replay.next().advised.sum()) for _ in range(3)]  # the oldest was dropped
    [1, 2, 1]
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self._episodes: list[Demonstration] = []
        self._cursor = 0  # the episode next() returns

    def __len__(self) -> int:
        return len(self._episodes)

    @property
    def episodes(self) -> tuple[Demonstration, ...]:
        """The kept episodes, oldest first."""
        return tuple(self._episodes)

    def add(
        self,
        obs: NDArray[np.number[Any]],
        actions: NDArray[np.integer[Any]],
        masks: NDArray[np.integer[Any]],
        advised: NDArray[np.bool_],
    ) -> None:
        """Keep a copy of an episode (its first T observations and masks, T = ``len(actions)``);
        the oldest one goes when the buffer is full."""
        n_steps = len(actions)
        self._episodes.append(
            Demonstration(
                obs=np.array(obs[:n_steps], dtype=np.float32),
                actions=np.array(actions, dtype=np.int64),
                masks=np.array(masks[:n_steps], dtype=np.int8),
                advised=np.array(advised, dtype=np.bool_),
            )
        )
        if len(self._episodes) > self.capacity:
            self._episodes.pop(0)
            self._cursor = max(self._cursor - 1, 0)

    def next(self) -> Demonstration | None:
        """The next episode in turn (None while the buffer is empty)."""
        if not self._episodes:
            return None
        demo = self._episodes[self._cursor % len(self._episodes)]
        self._cursor = (self._cursor + 1) % len(self._episodes)
        return demo

    def state_dict(self) -> dict[str, Any]:
        """Tensors and ints only (``torch.load(..., weights_only=True)`` reads it back)."""
        return {
            "episodes": [
                {k: torch.from_numpy(getattr(d, k).copy()) for k in _FIELDS} for d in self._episodes
            ],
            "cursor": self._cursor,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`."""
        self._episodes = [
            Demonstration(**{k: d[k].numpy().copy() for k in _FIELDS}) for d in state["episodes"]
        ]
        self._cursor = int(state["cursor"])
