"""The environment registry: env ids -> (env class, config class, default settings).

Gymnasium-style ``register`` / ``make``: every env id a user can type resolves here.
``make(id, **overrides)`` builds the registered config with ``overrides`` applied to its fields
(validated by the config's ``__post_init__``) and passes it to the env's entry point;
``make_vec(id, n, **overrides)`` builds the env family's vectorised core (n games stepped at once
with numpy), for the envs that have one. Entry
points are ``"module:attr"`` strings, imported on first use, so this module imports no env code
and new env families (pacman, hfo) only add ``register(...)`` lines.

Entry-point contract: ``config_entry_point`` is a dataclass whose fields are the user-settable
options; ``entry_point(config, *, render_mode=None)`` returns the env.

Examples
--------
>>> from eaa_cli.envs import make
>>> env = make("usar-4room", n_rubble=0)
>>> env.config.n_rubble, env.obs_dim
(0, 16)
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from eaa_cli.errors import ConfigError
from eaa_cli.registry import Registry

__all__ = ["EnvSpec", "ENVS", "register", "make", "make_vec", "spec", "list_envs"]


@dataclass(frozen=True, kw_only=True)
class EnvSpec:
    """One registered env id: where its env and config live and the defaults it sets."""

    id: str
    """the name users type, e.g. "usar-4room" (family prefix, then the variant)"""
    entry_point: str | Callable[..., Any]
    """env class or factory, or a ``"module:attr"`` string for it; called as
    ``entry_point(config, render_mode=...)``"""
    config_entry_point: str | type
    """config dataclass, or a ``"module:attr"`` string for it; its fields are the valid overrides"""
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    """config field values this id sets (on top of the config's own defaults)"""
    description: str = ""
    """one line for listings (``eaa envs``)"""
    family: str = ""
    """env family, e.g. usar, pacman or hfo"""
    vector_entry_point: str | Callable[..., Any] | None = None
    """vectorised core, or a ``"module:attr"`` string for it; called as
    ``vector_entry_point(config, n_games)``; None = the env has none"""
    learner: str = ""
    """the learner its teachers and students use ("coma", "ppo", "sarsa"); "" = its family's
    (usar → coma, pacman → ppo, hfo → sarsa). An env of a new family names one here."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "kwargs", MappingProxyType(dict(self.kwargs)))

    @property
    def config_cls(self) -> type:
        """The config dataclass (imported on first use)."""
        cls: type = _load(self.config_entry_point)
        return cls

    @property
    def env_factory(self) -> Callable[..., Any]:
        """The env class or factory (imported on first use)."""
        factory: Callable[..., Any] = _load(self.entry_point)
        return factory

    @property
    def option_names(self) -> tuple[str, ...]:
        """Names of the config fields that ``make`` accepts as overrides."""
        return tuple(f.name for f in dataclasses.fields(self.config_cls))


ENVS: Registry[EnvSpec] = Registry("env id", plugins="eaa.envs")
"""All registered env ids, in registration order."""


def _load(target: str | Any) -> Any:
    if not isinstance(target, str):
        return target
    module_name, _, attr = target.partition(":")
    return getattr(importlib.import_module(module_name), attr)


def register(env_spec: EnvSpec) -> EnvSpec:
    """Add an env id (a duplicate id is a programming error and raises ``ValueError``)."""
    return ENVS.register(env_spec.id, env_spec)


def spec(env_id: str) -> EnvSpec:
    """The spec of ``env_id``.

    Raises
    ------
    UnknownNameError
        ``env_id`` is not registered (the message suggests the closest id).
    """
    return ENVS.get(env_id)


def list_envs() -> list[EnvSpec]:
    """Every registered spec, in registration order."""
    return [env_spec for _, env_spec in ENVS.items()]


def _config(env_spec: EnvSpec, overrides: dict[str, Any]) -> Any:
    valid = env_spec.option_names
    for name in overrides:
        if name not in valid:
            close = difflib.get_close_matches(name, valid, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"unknown option {name!r} for env {env_spec.id!r}.{hint} Valid: {', '.join(valid)}"
            )
    try:
        return env_spec.config_cls(**{**env_spec.kwargs, **overrides})
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:  # a plug-in's config that validates with ValueError
        raise ConfigError(f"env {env_spec.id!r}: {exc}") from None


def make_vec(env_id: str, n_games: int, **overrides: Any) -> Any:
    """Build ``n_games`` games of ``env_id`` stepped at once (its vectorised core).

    Raises
    ------
    UnknownNameError
        ``env_id`` is not registered.
    ConfigError
        the env has no vectorised core, or an override is invalid.
    """
    env_spec = spec(env_id)
    if env_spec.vector_entry_point is None:
        with_vec = [s.id for _, s in ENVS.items() if s.vector_entry_point is not None]
        raise ConfigError(
            f"env {env_id!r} has no vectorised core; envs that have one: "
            f"{', '.join(with_vec) or 'none'}"
        )
    return _load(env_spec.vector_entry_point)(_config(env_spec, overrides), n_games)


def make(env_id: str, *, render_mode: str | None = None, **overrides: Any) -> Any:
    """Build the env registered as ``env_id``, with config fields updated by ``overrides``.

    Raises
    ------
    UnknownNameError
        ``env_id`` is not registered.
    ConfigError
        an override names no config field, or a value is out of range.
    """
    env_spec = spec(env_id)
    return env_spec.env_factory(_config(env_spec, overrides), render_mode=render_mode)


# --- registrations ------------------------------------------------------------------------------

_USAR_ENV = "eaa_cli.envs.usar:UsarEnv"
_USAR_CONFIG = "eaa_cli.envs.usar:UsarConfig"

# The paper's USAR environments (DESIGN.md §6): id, config fields, one-line description.
_USAR_IDS = (
    (
        "usar-4room",
        {"layout": "4room", "n_victims": 1, "n_rubble": None, "episode_limit": 15},
        "USAR 2x2 rooms, medic + engineer, rubble in all 4 rooms, 1 buried victim",
    ),
    (
        "usar-4room-norubble",
        {"layout": "4room", "n_victims": 1, "n_rubble": 0, "episode_limit": 15},
        "USAR 2x2 rooms, no rubble, 1 victim (transfer source)",
    ),
    (
        "usar-4room-rubble3",
        {"layout": "4room", "n_victims": 1, "n_rubble": 3, "episode_limit": 15},
        "USAR 2x2 rooms, rubble in 3 rooms, 1 buried victim (transfer target)",
    ),
    (
        "usar-14room",
        {"layout": "14room", "n_victims": 2, "n_rubble": None, "episode_limit": 50},
        "USAR 12 rooms + 2 hallways, rubble in all 12 rooms, 2 buried victims",
    ),
)
for _id, _kwargs, _description in _USAR_IDS:
    register(
        EnvSpec(
            id=_id,
            entry_point=_USAR_ENV,
            config_entry_point=_USAR_CONFIG,
            kwargs=_kwargs,
            description=_description,
            family="usar",
        )
    )

# The paper's Pacman task (DESIGN.md §6, spec/pacman_hfo_original.md §1).
register(
    EnvSpec(
        id="pacman-classic",
        entry_point="eaa_cli.envs.pacman:PacmanEnv",
        config_entry_point="eaa_cli.envs.pacman:PacmanConfig",
        vector_entry_point="eaa_cli.envs.pacman:PacmanVec",
        kwargs={},
        description="Pacman on originalClassic, 4 directional ghosts, 13 binary features",
        family="pacman",
    )
)

# The paper's HFO 2v2 task (DESIGN.md §6, spec/hfo_simulator.md): the built-in simulator, or a
# running HFO server with backend="server" (eaa_cli.envs.hfo.server).
register(
    EnvSpec(
        id="hfo-2v2",
        entry_point="eaa_cli.envs.hfo:HfoEnv",
        config_entry_point="eaa_cli.envs.hfo:HfoConfig",
        kwargs={},
        description="Half Field Offense, 2 learning attackers vs goalie + defender "
        "(simulator or real server)",
        family="hfo",
    )
)
