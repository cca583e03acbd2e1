"""Reflection: a student rejects advice that cannot apply in its environment (DESIGN.md §5.6).

A teacher trained in a *source* env explains its advice with the features it knows. When the
student learns in a *target* env, two kinds of features differ:

- F_S − F_T, features that exist only in the source: an explanation that tests one describes a
  situation the target never has;
- F_T − F_S, features that exist only in the target: while one is active in the agent's local
  view, the teacher never saw such a state, so its advice says nothing about it.

:class:`FeatureShift` derives both sets from the two envs (each env declares the features it can
set, ``env.feature_set``, and its agents' local view, ``env.local_features(agent, obs)``; an env
without them has every named feature and sees all of them locally). :class:`Reflection` applies the
rule to one agent's state and the tested features of an explanation. USAR 4-room no-rubble →
rubble: F_S − F_T is empty and F_T − F_S holds the four "rubble seen" features, so advice is
rejected exactly while rubble lies in the agent's room (the original's shipped rule, spec
usar_original.md §6.2).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eaa_cli.errors import ConfigError

__all__ = [
    "FeatureShift",
    "Rejection",
    "Reflection",
    "env_feature_set",
    "env_local_features",
    "check_compatible",
]

SOURCE_ONLY = "source_only_feature"
"""Rejection reason: the explanation tests a feature the target env does not have."""
TARGET_ONLY = "target_only_feature_active"
"""Rejection reason: a feature only the target env has is active in the agent's local view."""


def env_feature_set(env: Any) -> frozenset[str]:
    """The feature names ``env`` can set (``env.feature_set``, else all ``env.feature_names``)."""
    names = getattr(env, "feature_set", None)
    return frozenset(env.feature_names if names is None else names)


def env_local_features(
    env: Any, agent_idx: int, obs_row: NDArray[np.number[Any]]
) -> tuple[int, ...]:
    """Indices of the features in one agent's local view (``env.local_features``, else all)."""
    local = getattr(env, "local_features", None)
    if local is None:
        return tuple(range(len(env.feature_names)))
    return tuple(local(agent_idx, obs_row))


def check_compatible(source_env: Any, target_env: Any, *, source: str, target: str) -> None:
    """Raise ConfigError unless both envs have the same agents, action and observation sizes."""
    checks = (
        ("actions", source_env.n_actions, target_env.n_actions),
        ("observation size", source_env.obs_dim, target_env.obs_dim),
        ("agents", len(source_env.possible_agents), len(target_env.possible_agents)),
    )
    for what, a, b in checks:
        if a != b:
            raise ConfigError(
                f"target env {target} has {b} {what} but the teacher's env {source} has {a}; "
                f"pick a target env of the same family (e.g. a variant of {source})"
            )


@dataclass(frozen=True)
class FeatureShift:
    """The features that differ between a source and a target env (by name)."""

    source: str
    """source env id"""
    target: str
    """target env id"""
    source_only: frozenset[str]
    """F_S − F_T: features only the source env can set"""
    target_only: frozenset[str]
    """F_T − F_S: features only the target env can set"""

    @classmethod
    def between(
        cls, source_env: Any, target_env: Any, *, source: str = "", target: str = ""
    ) -> FeatureShift:
        """The shift from ``source_env`` to ``target_env`` (built envs, e.g. ``envs.make``)."""
        f_s, f_t = env_feature_set(source_env), env_feature_set(target_env)
        return cls(source=source, target=target, source_only=f_s - f_t, target_only=f_t - f_s)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values (sorted name lists)."""
        return {
            "source": self.source,
            "target": self.target,
            "source_only": sorted(self.source_only),
            "target_only": sorted(self.target_only),
        }


@dataclass(frozen=True)
class Rejection:
    """Why one piece of advice (or one stored branch) was rejected."""

    reason: str
    """:data:`SOURCE_ONLY` or :data:`TARGET_ONLY`"""
    features: tuple[str, ...]
    """the offending feature names, sorted"""


class Reflection:
    """The rejection rule of DESIGN.md §5.6 for a student in the target env.

    Parameters
    ----------
    shift : the source → target feature shift
    target_env : the target env (its feature names and its agents' local views;
        ``local_features(agent_idx, obs_row)`` must depend on its arguments alone)

    A verdict depends only on its inputs, so it is computed once per distinct (tested features)
    and (agent, observation row) and then looked up.
    """

    def __init__(self, shift: FeatureShift, target_env: Any) -> None:
        self.shift = shift
        self.env = target_env
        names = tuple(target_env.feature_names)
        self._target_only_idx = frozenset(i for i, n in enumerate(names) if n in shift.target_only)
        self._names = names
        # verdicts are pure functions of their inputs, and a student meets few distinct ones
        self._source_verdicts: dict[tuple[str, ...], Rejection | None] = {}
        self._target_verdicts: dict[tuple[int, str, bytes], Rejection | None] = {}

    def check(
        self, agent_idx: int, obs_row: NDArray[np.number[Any]], tested_features: Iterable[str] = ()
    ) -> Rejection | None:
        """None if advice may be taken here, else the :class:`Rejection`.

        Parameters
        ----------
        agent_idx : the agent (its local view decides the second clause)
        obs_row : the agent's observation
        tested_features : names of the features the explanation (decision path) tests
        """
        if self.shift.source_only:
            tested = tuple(tested_features)
            verdict = self._source_verdicts.get(tested, _UNSEEN)
            if verdict is _UNSEEN:
                bad = sorted({f for f in tested if f in self.shift.source_only})
                verdict = Rejection(SOURCE_ONLY, tuple(bad)) if bad else None
                _remember(self._source_verdicts, tested, verdict)
            if verdict is not None:
                return verdict
        if not self._target_only_idx:
            return None
        row = np.asarray(obs_row).reshape(-1)
        key = (int(agent_idx), row.dtype.str, row.tobytes())
        known = self._target_verdicts.get(key, _UNSEEN)
        if known is not _UNSEEN:
            return known
        active = [
            self._names[i]
            for i in env_local_features(self.env, agent_idx, row)
            if i in self._target_only_idx and row[i] != 0
        ]
        verdict = Rejection(TARGET_ONLY, tuple(sorted(active))) if active else None
        _remember(self._target_verdicts, key, verdict)
        return verdict


_UNSEEN: Any = object()
"""What a verdict cache gives for a key it does not hold (None is a verdict: accepted)."""

_MAX_VERDICTS = 65_536
"""Verdicts one :class:`Reflection` keeps (real-valued observations would grow it without end)."""


def _remember(cache: dict[Any, Rejection | None], key: Any, verdict: Rejection | None) -> None:
    if len(cache) >= _MAX_VERDICTS:
        cache.clear()
    cache[key] = verdict
