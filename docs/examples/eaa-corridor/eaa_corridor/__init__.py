"""An example env plug-in for eaa: a corridor whose goal end is shown by a sign."""

from __future__ import annotations

from eaa_corridor.env import CorridorConfig, CorridorEnv

__all__ = ["CorridorConfig", "CorridorEnv", "register_envs"]


def register_envs() -> None:
    """The ``eaa.envs`` entry point: register the corridor's ids (called once by eaa)."""
    from eaa_cli.envs import EnvSpec, register

    register(
        EnvSpec(
            id="corridor-v0",
            entry_point="eaa_corridor.env:CorridorEnv",
            config_entry_point="eaa_corridor.env:CorridorConfig",
            description="walk to the end of a corridor that a sign points at",
            family="corridor",
            learner="coma",
        )
    )
    register(
        EnvSpec(
            id="corridor-long-v0",
            entry_point="eaa_corridor.env:CorridorEnv",
            config_entry_point="eaa_corridor.env:CorridorConfig",
            kwargs={"length": 11, "episode_limit": 30},
            description="the same corridor, 11 cells long",
            family="corridor",
            learner="coma",
        )
    )
