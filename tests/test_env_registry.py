"""Env registry: registered ids, overrides, and the one-line errors users see."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass

import pytest

import eaa_cli.envs as envs
from eaa_cli.envs import EnvSpec, list_envs, make, make_vec, register, spec
from eaa_cli.errors import ConfigError, UnknownNameError
from eaa_cli.registry import Registry

USAR_OPTIONS = "layout, n_victims, n_rubble, legacy_moves, episode_limit"


def test_registered_ids_in_order() -> None:
    assert [s.id for s in list_envs()] == [
        "usar-4room",
        "usar-4room-norubble",
        "usar-4room-rubble3",
        "usar-14room",
        "pacman-classic",
        "hfo-2v2",
    ]
    assert [s.family for s in list_envs()] == ["usar"] * 4 + ["pacman", "hfo"]
    assert all(s.description for s in list_envs())


@pytest.mark.parametrize(
    ("env_id", "layout", "n_victims", "n_rubble", "episode_limit", "effective_rubble"),
    [
        ("usar-4room", "4room", 1, None, 15, 4),
        ("usar-4room-norubble", "4room", 1, 0, 15, 0),
        ("usar-4room-rubble3", "4room", 1, 3, 15, 3),
        ("usar-14room", "14room", 2, None, 50, 12),
    ],
)
def test_registered_configs(
    env_id: str,
    layout: str,
    n_victims: int,
    n_rubble: int | None,
    episode_limit: int,
    effective_rubble: int,
) -> None:
    env = make(env_id)
    cfg = env.config
    assert (cfg.layout, cfg.n_victims, cfg.n_rubble, cfg.episode_limit) == (
        layout,
        n_victims,
        n_rubble,
        episode_limit,
    )
    assert cfg.legacy_moves is False
    env.reset_arrays(seed=0)
    assert len(env.rubble_rooms) == effective_rubble
    assert len(env.victim_rooms) == n_victims


def test_14room_starts_in_hallway_9_with_victims_outside_the_hallways() -> None:
    env = make("usar-14room")
    env.reset_arrays(seed=1)
    assert env.agent_rooms == (9, 9)
    assert not {8, 9} & set(env.victim_rooms)


def test_overrides_update_config_fields() -> None:
    env = make("usar-14room", legacy_moves=True, episode_limit=20)
    assert env.config.legacy_moves is True and env.config.episode_limit == 20
    assert env.config.n_victims == 2  # untouched registered value
    assert make("usar-4room", n_rubble=2).config.n_rubble == 2
    assert spec("usar-4room").kwargs["n_rubble"] is None  # the spec itself is unchanged


def test_render_mode_is_passed_to_the_env() -> None:
    env = make("usar-4room-norubble", render_mode="ansi")
    env.reset(seed=0)
    assert env.render().startswith("t=0/15")


def test_unknown_id_suggests_the_closest() -> None:
    with pytest.raises(UnknownNameError) as info:
        make("usar-4rom")
    assert str(info.value) == (
        "unknown env id 'usar-4rom'. Did you mean 'usar-4room'? "
        "Valid: usar-4room, usar-4room-norubble, usar-4room-rubble3, usar-14room, pacman-classic, "
        "hfo-2v2"
    )
    with pytest.raises(UnknownNameError) as info:
        spec("pong")
    assert str(info.value) == (
        "unknown env id 'pong'. "
        "Valid: usar-4room, usar-4room-norubble, usar-4room-rubble3, usar-14room, pacman-classic, "
        "hfo-2v2"
    )


def test_unknown_override_names_the_valid_fields() -> None:
    with pytest.raises(ConfigError) as info:
        make("usar-4room", n_victim=2)
    assert str(info.value) == (
        f"unknown option 'n_victim' for env 'usar-4room'. Did you mean 'n_victims'? "
        f"Valid: {USAR_OPTIONS}"
    )
    with pytest.raises(ConfigError) as info:
        make("usar-14room", render=True)
    assert (
        str(info.value) == f"unknown option 'render' for env 'usar-14room'. Valid: {USAR_OPTIONS}"
    )


@pytest.mark.parametrize(
    ("env_id", "overrides", "message"),
    [
        ("usar-4room", {"episode_limit": 0}, "'episode_limit' must be an int >= 1; got 0."),
        ("usar-4room", {"episode_limit": 2.5}, "'episode_limit' must be an int >= 1; got 2.5."),
        (
            "usar-4room",
            {"layout": "5room"},
            "'layout' must be one of '4room', '14room'; got '5room'.",
        ),
        (
            "usar-4room",
            {"n_rubble": 5},
            "'n_rubble' must be None or an int in [0, 4] for layout '4room'; got 5.",
        ),
        (
            "usar-14room",
            {"n_rubble": -1},
            "'n_rubble' must be None or an int in [0, 12] for layout '14room'; got -1.",
        ),
        (
            "usar-4room-rubble3",
            {"n_victims": 4},
            "'n_victims' must be an int in [1, 3] for layout '4room' with n_rubble=3 "
            "(victims are buried under rubble); got 4.",
        ),
        (
            "usar-4room-norubble",
            {"n_victims": 0},
            "'n_victims' must be an int in [1, 4] for layout '4room'; got 0.",
        ),
        (
            "usar-14room",
            {"n_victims": 13},
            "'n_victims' must be an int in [1, 12] for layout '14room'; got 13.",
        ),
        (
            "usar-4room",
            {"legacy_moves": True},
            "'legacy_moves' must be False for layout '4room' (the move overshoot exists only "
            "in '14room'); got True.",
        ),
        ("usar-14room", {"legacy_moves": 1}, "'legacy_moves' must be a bool; got 1."),
    ],
)
def test_bad_values_give_one_line_config_errors(env_id: str, overrides: dict, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        make(env_id, **overrides)
    assert str(info.value) == message
    assert "\n" not in str(info.value)


def test_bad_render_mode() -> None:
    with pytest.raises(ConfigError) as info:
        make("usar-4room", render_mode="human")
    assert str(info.value) == "'render_mode' must be None or 'ansi'; got 'human'."


def test_spec_kwargs_are_read_only() -> None:
    with pytest.raises(TypeError):
        spec("usar-4room").kwargs["n_rubble"] = 0  # type: ignore[index]


@dataclass(frozen=True, kw_only=True)
class _ToyConfig:
    size: int = 3
    """toy field"""


class _ToyEnv:
    def __init__(self, config: _ToyConfig, *, render_mode: str | None = None) -> None:
        self.config = config
        self.render_mode = render_mode


def test_registry_is_generic(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(envs, "ENVS", Registry("env id"))
    register(
        EnvSpec(
            id="toy-small",
            entry_point=_ToyEnv,
            config_entry_point=_ToyConfig,
            kwargs={"size": 2},
            description="a toy",
            family="toy",
        )
    )
    env = make("toy-small", size=5, render_mode="ansi")
    assert isinstance(env, _ToyEnv) and env.config.size == 5 and env.render_mode == "ansi"
    assert make("toy-small").config.size == 2
    assert [s.id for s in list_envs()] == ["toy-small"]
    with pytest.raises(ValueError, match="already registered"):
        register(EnvSpec(id="toy-small", entry_point=_ToyEnv, config_entry_point=_ToyConfig))
    with pytest.raises(ConfigError, match="Valid: size$"):
        make("toy-small", colour="red")


def test_importing_the_registry_does_not_import_env_code() -> None:
    code = "import sys, eaa_cli.envs; print('eaa_cli.envs.usar' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_make_vec_builds_the_vectorised_core_or_says_which_envs_have_one() -> None:
    vec = make_vec("pacman-classic", 3, episode_limit=7)
    assert vec.n_games == 3 and vec.config.episode_limit == 7
    assert vec.reset(0).shape == (3, 13)
    with pytest.raises(ConfigError) as info:
        make_vec("usar-4room", 2)
    assert str(info.value) == (
        "env 'usar-4room' has no vectorised core; envs that have one: pacman-classic"
    )
