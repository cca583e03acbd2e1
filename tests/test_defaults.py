"""The per-env-family defaults table (eaa_cli.defaults): its values, its lookup, and that the CLI
help and the docs quote it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from eaa_cli.cli import app
from eaa_cli.defaults import (
    CONTINUE_DECAY,
    FAMILY_DEFAULTS,
    TRANSFER_EPISODES,
    ZHU_REUSE,
    FamilyDefaults,
    defaults_for,
    family_defaults,
    family_key,
)
from eaa_cli.envs import list_envs, make

ROOT = Path(__file__).resolve().parents[1]
WIDE = {"COLUMNS": "250", "TERMINAL_WIDTH": "250"}  # rich must not wrap the help column


def test_table_holds_the_specs_values() -> None:
    """The numbers the per-stage dicts held before the table (ids hash them: they never move)."""
    rows = {
        k: (
            d.budget,
            d.budget_per_agent,
            d.importance_threshold,
            d.mistake_threshold,
            d.alternative_every,
            d.episodes,
            (d.ltt_iterations, d.ltt_session_episodes, d.ltt_checkpoints),
        )
        for k, d in FAMILY_DEFAULTS.items()
    }
    assert rows == {
        "4room": (10000, False, 1.5, 3.0, 4, 5000, (6, 10, 200)),
        "14room": (30000, False, 2.0, 2.0, 4, 16000, (3, 40, 250)),
        "pacman": (10, False, 0.4, 0.3, 5, 10000, (6, 10, 200)),
        "hfo": (300, True, 0.7, 0.3, 5, 2000, (6, 10, 200)),
    }
    reuse = {k: d.reuse for k, d in FAMILY_DEFAULTS.items()}
    usar = (0.2, 100, 0.98, 0.001, None)
    assert {
        k: (
            r.ask_probability,
            r.reuse_budget,
            r.decay_rate,
            r.qchange_threshold,
            r.reuse_after_budget,
        )
        for k, r in reuse.items()
    } == {"4room": usar, "14room": usar, "pacman": (0.9, 20, 0.97, 0.001, False), "hfo": usar}
    assert (ZHU_REUSE.ask_probability, ZHU_REUSE.reuse_budget, ZHU_REUSE.decay_rate) == (1, 3, 0.65)
    assert (TRANSFER_EPISODES, CONTINUE_DECAY) == (30000, 0.9995)


def test_threshold_per_heuristic() -> None:
    assert family_defaults("4room").threshold("importance") == 1.5
    assert family_defaults("4room").threshold("mistake") == 3.0
    assert family_defaults("14room").threshold("importance") == 2.0
    assert family_defaults("4room").threshold("early") is None
    assert family_defaults("pacman").threshold("alternative") is None


@pytest.mark.parametrize("env_spec", list_envs(), ids=lambda s: s.id)
def test_every_env_id_has_a_row(env_spec) -> None:
    key = family_key(env_spec.id)
    assert key in FAMILY_DEFAULTS
    assert defaults_for(env_spec.id) is FAMILY_DEFAULTS[key]
    if env_spec.family == "usar":
        assert key == env_spec.kwargs["layout"]
        assert family_key(env_spec.id, make(env_spec.id)) == key
    else:
        assert key == env_spec.family


def test_a_built_env_counts_its_overrides_and_unknown_keys_take_4room() -> None:
    assert family_key("usar-4room", make("usar-4room", layout="14room", n_victims=2)) == "14room"
    assert family_defaults("toy") is FAMILY_DEFAULTS["4room"]


# --- the CLI help quotes the table ----------------------------------------------------------------

# option -> the table field its help quotes per family ("4-room 10000, 14-room 30000")
QUOTED = {
    ("advise", "--budget"): lambda d: (d.budget,),
    ("advise", "--episodes"): lambda d: (d.episodes,),
    ("advise", "--threshold"): lambda d: (d.importance_threshold, d.mistake_threshold),
    ("train-ltt", "--iterations"): lambda d: (d.ltt_iterations,),
    ("train-ltt", "--session-episodes"): lambda d: (d.ltt_session_episodes,),
    ("train-ltt", "--checkpoints"): lambda d: (d.ltt_checkpoints,),
    ("train-ltt", "--budget"): lambda d: (d.budget,),
}
LABELS = {d.label: d for d in FAMILY_DEFAULTS.values()}
# "4-room 1.5 / 3", "14-room 2", "Pac-Man 10", "HFO 300"
QUOTE = re.compile(
    r"(" + "|".join(re.escape(x) for x in LABELS) + r") (\d+(?:\.\d+)?(?: / \d+(?:\.\d+)?)?)"
)


def _rendered_help(command: str) -> str:
    result = CliRunner().invoke(app, [command, "--help"], env=WIDE)
    assert result.exit_code == 0, result.output
    return " ".join(result.output.replace("│", " ").split())


def _option_helps(command: str) -> dict[str, str]:
    click_command = typer.main.get_command(app).commands[command]
    return {p.opts[0]: p.help or "" for p in click_command.params if getattr(p, "opts", None)}


def _quoted(d: FamilyDefaults, field) -> set[float]:
    values = field(d)
    return {float(v) for v in values}


@pytest.mark.parametrize("command", ["advise", "transfer", "train-ltt"])
def test_help_defaults_come_from_the_table(command: str) -> None:
    rendered = _rendered_help(command)
    quoting = set()
    for option, text in _option_helps(command).items():
        quotes = QUOTE.findall(text)
        if not quotes:
            continue
        quoting.add((command, option))
        assert (command, option) in QUOTED, f"{command} {option} quotes {quotes}: add it to QUOTED"
        for label, numbers in quotes:
            values = {float(x) for x in numbers.split(" / ")}
            expected = _quoted(LABELS[label], QUOTED[command, option])
            assert values == expected, f"{command} {option}: {label} {numbers}, table {expected}"
        assert " ".join(text.split()) in rendered, f"{command} --help does not show {option}"
    assert quoting == {k for k in QUOTED if k[0] == command}
    if command == "transfer":
        helps = _option_helps(command)
        assert f"(default {TRANSFER_EPISODES})" in helps["--episodes"]
        assert f"continue {CONTINUE_DECAY}," in helps["--decay"]


# --- the docs table ----------------------------------------------------------------------------


def test_docs_table_is_the_table() -> None:
    """docs/defaults.md lists every row with the table's numbers."""
    text = (ROOT / "docs" / "defaults.md").read_text()
    for d in FAMILY_DEFAULTS.values():
        row = next((line for line in text.splitlines() if line.startswith(f"| `{d.key}` |")), None)
        assert row is not None, f"docs/defaults.md has no row for {d.key}"
        cells = [c.strip().replace(",", "") for c in row.strip("|").split("|")]
        r = d.reuse
        assert cells[1:] == [
            f"{d.budget}" + (" per agent" if d.budget_per_agent else ""),
            f"{d.importance_threshold:g} / {d.mistake_threshold:g}",
            f"{d.alternative_every}",
            f"{d.episodes}",
            f"{r.ask_probability:g} / {r.reuse_budget} / {r.decay_rate:g}"
            + ("" if r.reuse_after_budget is None else " (no reuse after budget)"),
            f"{d.ltt_iterations} / {d.ltt_session_episodes} / {d.ltt_checkpoints}",
        ], row
