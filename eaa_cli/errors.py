"""User-facing error types.

Every error a user can cause (a bad option, an unknown name, a missing or corrupt artefact) raises
a subclass of :class:`EaaError`. Its message is one line that names the offending value and the next
step. The CLI turns these into ``error: <message>`` on stderr and exit code 1; anything else is a
bug and keeps its traceback.
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import TYPE_CHECKING, Any, TypeGuard

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "EaaError",
    "ConfigError",
    "UnknownNameError",
    "ArtifactNotFoundError",
    "WrongArtifactKindError",
    "CorruptArtifactError",
    "DependencyMissingError",
    "NotFittedError",
    "is_int",
    "is_real",
    "check_int",
    "first_line",
]


class EaaError(Exception):
    """Base class of every error caused by user input; its message is the whole story."""


class ConfigError(EaaError, ValueError):
    """A configuration value is out of range or inconsistent."""


class UnknownNameError(EaaError, KeyError):
    """A registry lookup (env, learner, heuristic, figure...) missed."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ArtifactNotFoundError(EaaError, LookupError):
    """No artefact (or alias) matches the given reference."""


class WrongArtifactKindError(EaaError, TypeError):
    """An artefact exists but is of another kind than the command needs."""


class CorruptArtifactError(EaaError):
    """A stored payload does not match the sha256 recorded in its manifest (or cannot be read)."""


class DependencyMissingError(EaaError, ImportError):
    """An optional dependency (Ray, hfo_py...) is needed but not installed."""


class NotFittedError(EaaError, AttributeError):
    """A fitted object (tree, internal model) was queried before ``fit``."""


def is_int(value: object) -> TypeGuard[int | np.integer[Any]]:
    """True for Python and numpy integers, False for bools (which are ints to Python)."""
    return isinstance(value, Integral) and not isinstance(value, bool)


def is_real(value: object) -> bool:
    """True for finite Python and numpy real numbers (ints included), False for bools."""
    return isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)


def check_int(name: str, value: object, *, minimum: int = 1, optional: bool = False) -> None:
    """Raise ConfigError "'name' must be an int >= minimum; got value." unless ``value`` fits."""
    if optional and value is None:
        return
    if not is_int(value) or value < minimum:
        none = " or None" if optional else ""
        raise ConfigError(f"'{name}' must be an int >= {minimum}{none}; got {value!r}.")


def first_line(exc: BaseException) -> str:
    """The first non-empty line of an exception's message, or its type name when it has none
    (a third-party error quoted inside a one-line error)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
