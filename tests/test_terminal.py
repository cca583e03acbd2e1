"""What a terminal user sees: progress at 80 columns, the plan in a pipe, reused artefacts."""

from __future__ import annotations

import io
import json
import subprocess
import sys

from rich.console import Console

from eaa_cli.cli import common


def test_progress_keeps_count_and_both_clocks_at_80_columns(monkeypatch) -> None:
    out = io.StringIO()
    console = Console(file=out, width=80, force_terminal=True, color_system=None)
    monkeypatch.setattr(common, "err_console", console)
    bar = common.progress_bar(
        "[bold]train-teacher[/bold] usar-4room-norubble with a long title",
        "recent 9.50  eval 10.00 and more fields that do not fit",
        False,
        transient=False,
    )
    with bar:
        task = bar.add_task("t", total=16000)
        bar.update(task, completed=3000)
    lines = out.getvalue().replace("\x1b[2K", "").replace("\r", "\n").splitlines()
    line = [ln for ln in lines if "3000/16000" in ln][-1]
    assert len(line) <= 80
    elapsed, _, left = line.rpartition(" < ")
    assert elapsed.endswith("0:00:00")  # the clock, whole
    assert left.strip() in ("-:--:--", "0:00:00") or left.strip().count(":") == 2  # time left


def test_dry_run_in_a_pipe_is_one_tab_separated_line_per_cell(tmp_path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "eaa_cli.cli", "--store", str(tmp_path), "sweep", "fig7"]
        + ["--scale", "quick", "--dry-run"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    rows = [ln.split("\t") for ln in done.stdout.splitlines() if "\t" in ln]
    assert rows and all(len(r) == 4 for r in rows)
    assert all(len(r[2]) == 12 and r[1] == "to do" for r in rows)  # whole ids, whole statuses


def test_a_reused_artefact_says_so_with_its_original_build_time(cli, tmp_path, monkeypatch) -> None:
    args = ["train-teacher", "--env", "usar-4room-norubble", "--episodes", "10"]
    args += ["--eval-every", "10", "--eval-episodes", "2"]
    first = cli(*args, store=tmp_path)
    assert first.exit_code == 0 and "(reused)" not in first.stdout
    monkeypatch.setattr(common, "_REUSED_AFTER_S", -1.0)  # as if it had been built long ago
    again = cli(*args, store=tmp_path)
    assert again.exit_code == 0
    assert "(reused)" in again.stdout and "reused now" in again.stdout
    built = json.loads(cli(*args, "--json", store=tmp_path).stdout)["created_utc"]
    assert built in again.stdout.replace("\n", "")


def test_boolean_flags_show_as_flags_in_every_help(cli) -> None:
    import typer.main

    from eaa_cli.cli import app

    def paths(command, prefix):
        yield prefix
        for name, sub in getattr(command, "commands", {}).items():
            yield from paths(sub, [*prefix, name])

    for path in paths(typer.main.get_command(app), []):
        done = cli(*path, "--help", env={"COLUMNS": "200"})
        assert done.exit_code == 0, path
        # ours and typer's own (--help, --install-completion, --show-completion)
        flags = [ln for ln in done.output.splitlines() if "<bool>" in ln]
        assert flags == [], (path, flags)
