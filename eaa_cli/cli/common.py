"""What the ``eaa`` commands share: the consoles, option types declared once, and output helpers.

Reads: the ``--store`` root (:func:`open_store`). Writes: stdout (tables, JSON) and stderr
(progress bars, errors) only.
"""

from __future__ import annotations

import datetime
import json
import sys
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Column, Table

from eaa_cli.defaults import FAMILY_DEFAULTS, FamilyDefaults
from eaa_cli.errors import ConfigError
from eaa_cli.store.manifest import UTC_FORMAT

if TYPE_CHECKING:  # the store loads on first use, not with `eaa --help`
    from eaa_cli.stages.executors import SlurmConfig
    from eaa_cli.store import ArtifactStore, Manifest

__all__ = [
    "console",
    "err_console",
    "JsonOpt",
    "SeedOpt",
    "NameOpt",
    "ForceOpt",
    "ResumeOpt",
    "RefArg",
    "SweepExecutor",
    "ExecutorOpt",
    "AddressOpt",
    "SlurmClusterChoice",
    "SlurmClusterOpt",
    "SlurmFolderOpt",
    "SlurmOptionOpt",
    "slurm_config",
    "usage_error",
    "ScaleOpt",
    "family_defaults_help",
    "open_store",
    "print_json",
    "progress_bar",
    "manifest_dict",
    "manifest_env",
    "render_manifest_summary",
]

console = Console()
err_console = Console(stderr=True)

# --- shared option types (declared once) ----------------------------------------------------------
JsonOpt = Annotated[
    bool, typer.Option("--json", metavar="", help="Print one JSON document on stdout.")
]
SeedOpt = Annotated[int, typer.Option("--seed", min=0, help="Seed every random draw derives from.")]
NameOpt = Annotated[
    str | None,
    typer.Option("--name", help="Alias for the new artefact (usable instead of its id)."),
]
ForceOpt = Annotated[
    bool, typer.Option("--force", metavar="", help="Rebuild even if the artefact exists.")
]
ResumeOpt = Annotated[
    bool,
    typer.Option("--resume", metavar="", help="Continue an interrupted run from its checkpoint."),
]
RefArg = Annotated[str, typer.Argument(help="Artefact id, unique id prefix, or alias name.")]


class SweepExecutor(str, Enum):
    """Where a sweep's cells run (``eaa_cli.sweep.run_plan``)."""

    local = "local"
    ray = "ray"
    slurm = "slurm"


ExecutorOpt = Annotated[
    SweepExecutor,
    typer.Option(
        "--executor", help="local process pool, Ray core tasks, or SLURM jobs (submitit)."
    ),
]
AddressOpt = Annotated[
    str | None,
    typer.Option(
        "--address",
        help="Ray cluster address, e.g. auto or ray://host:10001 (default: a local instance).",
    ),
]


class SlurmClusterChoice(str, Enum):
    """Where ``--executor slurm`` runs its jobs (``eaa_cli.stages.executors.SlurmConfig``)."""

    slurm = "slurm"
    local = "local"
    debug = "debug"


SlurmClusterOpt = Annotated[
    SlurmClusterChoice | None,
    typer.Option(
        "--slurm-cluster",
        help="With --executor slurm: slurm (sbatch on this cluster; the default), local "
        "(submitit subprocesses on this machine, no SLURM needed) or debug (in this process).",
        show_default=False,
    ),
]
SlurmOptionOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--slurm-option",
        metavar="KEY=VALUE",
        help="sbatch parameter for every job, in submitit's names (repeatable), e.g. "
        "partition=cpu, time=120 (minutes), mem=4G, account=myproj, qos=normal.",
    ),
]
SlurmFolderOpt = Annotated[
    Path | None,
    typer.Option(
        "--slurm-folder",
        help="Folder for the jobs' scripts, pickles and logs, on a filesystem the nodes mount "
        "(default: ./eaa-slurm-logs).",
        show_default=False,
    ),
]


def usage_error(message: str) -> NoReturn:
    """Print ``error: message`` on stderr and exit with code 2 (a usage error, found before any
    work)."""
    err_console.print(f"error: {message}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code=2)


def slurm_config(
    executor: SweepExecutor,
    cluster: SlurmClusterChoice | None,
    folder: Path | None,
    options: list[str] | None,
) -> SlurmConfig | None:
    """The settings of ``--executor slurm`` (None for other executors), checked before any
    work: a bad ``--slurm-option``, no ``sbatch``, or a SLURM option with another executor is a
    usage error (one line, exit 2); a missing submitit is a user error (exit 1)."""
    from eaa_cli.stages.executors import SlurmConfig, check_slurm, parse_slurm_options

    if executor != SweepExecutor.slurm:
        given = [
            flag
            for flag, value in (
                ("--slurm-cluster", cluster),
                ("--slurm-folder", folder),
                ("--slurm-option", options),
            )
            if value
        ]
        if given:
            usage_error(
                f"{given[0]} applies to --executor slurm only; pass --executor slurm or drop it"
            )
        return None
    try:
        config = SlurmConfig(
            cluster=(cluster or SlurmClusterChoice.slurm).value,
            folder=SlurmConfig.folder if folder is None else str(folder),
            options=parse_slurm_options(options or []),
        )
        check_slurm(config)
    except ConfigError as exc:
        usage_error(str(exc))
    return config


ScaleOpt = Annotated[
    str, typer.Option("--scale", help="Scale profile: paper or quick (pipelines/scales.toml).")
]


def open_store(ctx: typer.Context, *, existing: bool = False) -> ArtifactStore:
    """The store of ``--store``; ``existing``: a command that only reads refuses a missing root
    (a mistyped path), before any work."""
    from eaa_cli.store import ArtifactStore

    store = ArtifactStore(ctx.obj["store"])
    if existing and not store.root.is_dir():
        raise ConfigError(
            f"no artefact store at {ctx.obj['store']}; check --store (or EAA_STORE), or build an "
            "artefact into it first"
        )
    return store


def family_defaults_help(
    value: Callable[[FamilyDefaults], int | float | tuple[float, float]],
    keys: tuple[str, ...] = ("4room", "14room"),
) -> str:
    """An option's per-family defaults as its help quotes them ("4-room 10000, 14-room 30000"),
    read from :mod:`eaa_cli.defaults`; a pair prints as "a / b", or "a" when both are equal."""

    def number(x: int | float) -> str:
        return str(x) if isinstance(x, int) else f"{x:g}"

    def text(v: int | float | tuple[float, float]) -> str:
        if isinstance(v, tuple):
            return number(v[0]) if v[0] == v[1] else " / ".join(number(x) for x in v)
        return number(v)

    return ", ".join(f"{FAMILY_DEFAULTS[k].label} {text(value(FAMILY_DEFAULTS[k]))}" for k in keys)


def print_json(obj: Any) -> None:
    """Print ``obj`` as one indented JSON document on stdout (what ``--json`` shows)."""
    sys.stdout.write(json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")


def progress_bar(title: str, fields: str, as_json: bool, *, transient: bool = True) -> Progress:
    """A progress bar that keeps count, elapsed and remaining time at 80 columns: the title and
    the fields shrink (with an ellipsis) before the numbers do; hidden off a terminal."""
    text = {"no_wrap": True, "overflow": "ellipsis"}
    fixed = {"no_wrap": True, "overflow": "crop"}
    return Progress(
        TextColumn(title, table_column=Column(max_width=22, **text)),  # type: ignore[arg-type]
        BarColumn(bar_width=8),
        MofNCompleteColumn(table_column=Column(min_width=11, **fixed)),  # type: ignore[arg-type]
        TextColumn(fields, table_column=Column(max_width=16, **text)),  # type: ignore[arg-type]
        TimeElapsedColumn(table_column=Column(min_width=7, **fixed)),  # type: ignore[arg-type]
        TextColumn("<", table_column=Column(min_width=1)),
        TimeRemainingColumn(table_column=Column(min_width=7, **fixed)),  # type: ignore[arg-type]
        console=err_console,
        transient=transient,
        disable=as_json or not err_console.is_terminal,
    )


def manifest_dict(manifest: Manifest) -> dict[str, Any]:
    """The manifest as JSON data, with its alias names."""
    return {**json.loads(manifest.to_json()), "names": list(manifest.names)}


def manifest_env(manifest: Manifest) -> str:
    """The env an artefact acts in: ``env``, or ``source → target`` for a transfer run."""
    config = manifest.config
    if "target_env" in config:
        return f"{config.get('source_env', '?')} → {config['target_env']}"
    return str(config.get("env", ""))


_REUSED_AFTER_S = 30.0
"""an artefact committed longer ago than this was not built by the command that shows it"""


def _age_s(created_utc: str) -> float:
    """Seconds since a manifest's ``created_utc`` (0 if it cannot be read)."""
    try:
        created = datetime.datetime.strptime(created_utc, UTC_FORMAT)
    except ValueError:
        return 0.0
    now = datetime.datetime.now(datetime.UTC).replace(tzinfo=None)
    return (now - created).total_seconds()


def render_manifest_summary(
    manifest: Manifest, store: ArtifactStore, as_json: bool, *, title: str
) -> None:
    """Show a new artefact: its manifest as JSON, or a table of id, names, env and metrics.

    An artefact the stage found already built (committed more than a few seconds ago) is shown as
    reused, with its original build time and duration, so an old wall time never passes for now.
    """
    if as_json:
        print_json(manifest_dict(manifest))
        return
    reused = _age_s(manifest.created_utc) > _REUSED_AFTER_S
    table = Table(title=f"{title} {manifest.id}" + (" (reused)" if reused else ""))
    table.add_column("field")
    table.add_column("value")
    table.add_row("id", manifest.id)
    manifest = store.resolve(manifest.id)  # re-read so aliases set by the stage show
    if manifest.names:
        table.add_row("names", ", ".join(sorted(manifest.names)))
    table.add_row("stage", manifest.stage)
    table.add_row("env", manifest_env(manifest) or "-")
    for key, value in manifest.metrics.items():
        table.add_row(key, f"{value:.3f}" if isinstance(value, float) else str(value))
    if manifest.wall_time_s is not None:
        took = f"{manifest.wall_time_s:.1f} s"
        table.add_row(
            "wall time", f"{took}, built {manifest.created_utc} (reused now)" if reused else took
        )
    if manifest.cpu_time_s is not None:
        table.add_row("CPU time", f"{manifest.cpu_time_s:.1f} s")
    table.add_row("path", str(store.path(manifest)))
    console.print(table)
    console.print(manifest.id)
