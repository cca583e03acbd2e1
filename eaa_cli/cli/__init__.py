"""The ``eaa`` command line: one thin command per stage, plus store, log and env inspection.

Each command parses its options, builds a stage config, calls one stage function and renders the
result with rich (or prints one JSON document with ``--json``). User errors
(:class:`eaa_cli.errors.EaaError`) become ``error: <message>`` on stderr and exit code 1; typer's
usage errors keep exit code 2. Set ``EAA_DEBUG=1`` to see the traceback of a user error.

This module assembles the app from one module per command family (:mod:`.teachers`,
:mod:`.students`, :mod:`.ltt`, :mod:`.sweep`, :mod:`.plot`, :mod:`.artifacts`, :mod:`.logs`,
:mod:`.trees`, :mod:`.envs`; shared options and output in :mod:`.common`) and wraps every command
in the one error boundary, :func:`_user_errors`.
"""

from __future__ import annotations

import functools
import inspect
import logging
import os
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, ParamSpec, TypeVar

import typer
from rich.logging import RichHandler
from typer.core import TyperCommand, TyperGroup

from eaa_cli import __version__
from eaa_cli.cli import (
    artifacts,
    config,
    curves,
    envs,
    logs,
    ltt,
    plot,
    students,
    sweep,
    teachers,
    trees,
)
from eaa_cli.cli.common import console, err_console, usage_error
from eaa_cli.errors import EaaError
from eaa_cli.numerics import kernel_mode
from eaa_cli.pipelines import PAPER_FIGURES

__all__ = ["app", "main"]

P = ParamSpec("P")
R = TypeVar("R")


def _user_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Turn EaaError into one line on stderr and exit code 1 (a traceback with EAA_DEBUG=1)."""

    if "resume" in inspect.signature(fn).parameters:
        interrupted_hint = "interrupted; continue with the same command and --resume"
    elif fn.__name__ == "sweep_cmd":
        interrupted_hint = (
            "interrupted; rerun the same command to continue (finished cells are kept)"
        )
    else:
        interrupted_hint = "interrupted; nothing was stored"

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return fn(*args, **kwargs)
        except EaaError as exc:
            if os.environ.get("EAA_DEBUG"):
                raise
            err_console.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(code=1) from None
        except KeyboardInterrupt:
            err_console.print(interrupted_hint)
            raise typer.Exit(code=130) from None

    return wrapper


def _version(value: bool) -> None:
    if value:
        console.print(f"eaa {__version__}")
        raise typer.Exit()


def _as_flags(params: list[Any]) -> list[Any]:
    """Boolean flags without a metavar get an empty one, so help lists them as flags (typer
    shows ``<bool>`` for its own ``--help`` and completion options otherwise)."""
    for param in params:
        if getattr(param, "is_flag", False) and param.metavar is None:
            param.metavar = ""
    return params


class FlagHelpCommand(TyperCommand):
    """A command whose boolean options, ``--help`` included, are listed as flags."""

    def get_params(self, ctx: Any) -> list[Any]:
        return _as_flags(super().get_params(ctx))


class FlagHelpGroup(TyperGroup):
    """A command group whose boolean options (``--help``, completion) are listed as flags."""

    def get_params(self, ctx: Any) -> list[Any]:
        return _as_flags(super().get_params(ctx))


app = typer.Typer(
    cls=FlagHelpGroup,
    name="eaa",
    no_args_is_help=True,
    rich_markup_mode="rich",
    pretty_exceptions_show_locals=False,
    help="Explainable Action Advising: train teachers, distill them, advise students, plot.",
)
artifacts_app = typer.Typer(
    cls=FlagHelpGroup, no_args_is_help=True, help="Inspect and manage the artefact store."
)
logs_app = typer.Typer(
    cls=FlagHelpGroup,
    no_args_is_help=True,
    help="Read the event logs (events.mcap) of stored runs.",
)
envs_app = typer.Typer(cls=FlagHelpGroup, no_args_is_help=True, help="The registered environments.")
config_app = typer.Typer(
    cls=FlagHelpGroup,
    no_args_is_help=True,
    help="Stage configs: the keys that --set and --config accept.",
)
curves_app = typer.Typer(
    cls=FlagHelpGroup,
    no_args_is_help=True,
    help="Export the evaluation curves of stored runs (CSV, TensorBoard).",
)
app.add_typer(artifacts_app, name="artifacts")
app.add_typer(logs_app, name="logs")
app.add_typer(curves_app, name="curves")
app.add_typer(config_app, name="config")
app.add_typer(envs_app, name="envs")
plot_app = typer.Typer(
    cls=FlagHelpGroup, no_args_is_help=True, help="Draw figures from stored runs."
)
app.add_typer(plot_app, name="plot")
trees_app = typer.Typer(
    cls=FlagHelpGroup, no_args_is_help=True, help="Inspect distilled decision trees."
)
app.add_typer(trees_app, name="trees")


@app.callback()
def _main(
    ctx: typer.Context,
    store: Annotated[
        Path,
        typer.Option(
            "--store", envvar="EAA_STORE", help="Artefact store directory.", show_default=True
        ),
    ] = Path("artifacts"),
    verbose: Annotated[
        bool, typer.Option("--verbose", "-v", metavar="", help="Log progress details.")
    ] = False,
    version: Annotated[
        bool,
        typer.Option(
            "--version", metavar="", callback=_version, is_eager=True, help="Show the version."
        ),
    ] = False,
) -> None:
    """Explainable Action Advising (Guo et al., ICRA 2023) as a toolkit."""
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(message)s",
        handlers=[RichHandler(console=err_console, show_path=False)],
        force=True,
    )
    try:
        kernel_mode()
    except ValueError as exc:  # checked before any work (eaa_cli pinned nothing)
        usage_error(str(exc))
    ctx.obj = {"store": store}


# --- the commands, in the order `eaa --help` lists them -------------------------------------------
_COMMANDS: list[tuple[typer.Typer, str, Callable[..., None]]] = [
    (envs_app, "list", envs.envs_list),
    (envs_app, "render", envs.envs_render),
    (app, "train-teacher", teachers.train_teacher_cmd),
    (app, "evaluate", teachers.evaluate_cmd),
    (app, "import-legacy-teacher", teachers.import_legacy_cmd),
    (app, "import-teacher", teachers.import_teacher_cmd),
    (app, "distill", teachers.distill_cmd),
    (app, "advise", students.advise_cmd),
    (app, "transfer", students.transfer_cmd),
    (trees_app, "show", trees.trees_show),
    (artifacts_app, "list", artifacts.artifacts_list),
    (artifacts_app, "show", artifacts.artifacts_show),
    (artifacts_app, "name", artifacts.artifacts_name),
    (artifacts_app, "verify", artifacts.artifacts_verify),
    (artifacts_app, "lineage", artifacts.artifacts_lineage),
    (artifacts_app, "gc", artifacts.artifacts_gc),
    (logs_app, "summary", logs.logs_summary),
    (logs_app, "show", logs.logs_show),
    (logs_app, "export", logs.logs_export),
    (curves_app, "export", curves.curves_export),
    (config_app, "show", config.config_show),
    (plot_app, "curves", plot.plot_curves_cmd),
    (app, "sweep", sweep.sweep_cmd),
    (app, "train-ltt", ltt.train_ltt_cmd),
    (plot_app, "figure", plot.plot_figure_cmd),
]
_COMMANDS += [
    (plot_app, figure, plot.figure_command(figure, description))
    for figure, description in PAPER_FIGURES.items()
]
for group, name, command in _COMMANDS:
    group.command(name, cls=FlagHelpCommand)(_user_errors(command))


def _terminate(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt  # unwinds like Ctrl-C: logs flushed, temp builds removed, exit 130


def main() -> None:
    """Console-script entry point (SIGTERM stops a command as Ctrl-C does)."""
    signal.signal(signal.SIGTERM, _terminate)
    app()
