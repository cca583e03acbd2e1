"""``eaa sweep``: plan, price and build the cells of figure pipelines, with a progress bar.

Reads pipeline files and the store; writes artefacts through :func:`eaa_cli.sweep.run_plan`.
"""

from __future__ import annotations

import sys
from dataclasses import asdict
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.table import Table

from eaa_cli.cli.common import (
    AddressOpt,
    ExecutorOpt,
    JsonOpt,
    ScaleOpt,
    SlurmClusterOpt,
    SlurmFolderOpt,
    SlurmOptionOpt,
    SweepExecutor,
    console,
    err_console,
    open_store,
    print_json,
    progress_bar,
    slurm_config,
)
from eaa_cli.stages.executors import usable_cpus

if TYPE_CHECKING:
    from eaa_cli.pipelines import Plan
    from eaa_cli.sweep import Estimate, SweepProgress

__all__ = ["sweep_cmd"]


def _hms(seconds: float) -> str:
    if seconds < 10:
        return f"{seconds:.1f} s"
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _estimate_line(est: Estimate, scale: str) -> str:
    return (
        f"{scale} scale: {_cells(est.n_cells)} to build, {_hms(est.cell_s)} of single-core time "
        f"÷ {est.jobs} jobs ≈ {_hms(est.wall_s)} (longest dependency chain "
        f"{_hms(est.critical_path_s)}; {est.n_from_store} of {est.n_cells} priced from comparable "
        f"finished cells, the rest from measured rates); from an empty store "
        f"{_hms(est.all_cell_s)} ÷ {est.jobs} ≈ {_hms(est.all_wall_s)}"
    )


def _cells(n: int) -> str:
    return f"{n} cell" if n == 1 else f"{n} cells"


def _plan_dict(the_plan: Plan, est: Estimate) -> dict[str, Any]:
    cells = [
        {
            "name": pc.cell.name,
            "kind": pc.cell.kind,
            "stage": pc.cell.stage,
            "status": pc.status,
            "id": pc.id,
            "reason": pc.reason,
            "estimate_s": pc.estimate_s,
            "figures": pc.figures,
        }
        for pc in the_plan.cells.values()
    ]
    return {
        "scale": the_plan.scale,
        "counts": the_plan.counts(),
        "estimate": asdict(est),
        "cells": cells,
    }


def _render_plan(the_plan: Plan, est: Estimate) -> None:
    """The plan as a table on a terminal; in a pipe one tab-separated line per cell (cell,
    status, id, estimate), so that columns survive ``| cut``, ``| grep`` and narrow widths."""
    if not console.is_terminal:
        _print_plan_lines(the_plan)
    else:
        _print_plan_table(the_plan)
    counts = the_plan.counts()
    console.print(
        f"{counts['finished']} finished, {counts['todo']} to do, {counts['missing']} missing, "
        f"{counts['invalid']} invalid, {counts['blocked']} blocked",
        highlight=False,
    )
    missing: dict[str, int] = {}
    for pc in the_plan.by_status("missing"):
        missing[pc.reason or "?"] = missing.get(pc.reason or "?", 0) + 1
    for reason, n in missing.items():
        console.print(f"missing: {_cells(n)} ({reason})", highlight=False)
    console.print(f"estimate: {_estimate_line(est, the_plan.scale)}", highlight=False)


def _plan_rows(the_plan: Plan) -> list[tuple[str, str, str, str]]:
    """(cell, status, id, estimate or reason) of every cell to build or refused."""
    rows = []
    for pc in the_plan.cells.values():
        if pc.status == "todo":
            source = "" if pc.estimate_source == "store" else " (rate table)"
            rows.append(
                (pc.cell.name, "to do", pc.id or "-", f"{_hms(pc.estimate_s or 0)}{source}")
            )
        elif pc.status in ("invalid", "blocked"):
            rows.append((pc.cell.name, pc.status, "-", pc.reason or ""))
    return rows


def _print_plan_lines(the_plan: Plan) -> None:
    for row in _plan_rows(the_plan):
        console.file.write("\t".join(row) + "\n")  # rich would expand the tabs


def _print_plan_table(the_plan: Plan) -> None:
    table = Table(title=f"sweep plan ({the_plan.scale} scale)")
    table.add_column("cell", no_wrap=True)
    table.add_column("status")
    table.add_column("id", no_wrap=True, min_width=12)
    table.add_column("estimate")
    for name, status, cell_id, what in _plan_rows(the_plan):
        table.add_row(name, status if status == "to do" else f"[red]{status}[/red]", cell_id, what)
    if table.row_count:
        console.print(table)


def sweep_cmd(
    ctx: typer.Context,
    pipelines: Annotated[
        list[str], typer.Argument(help="Figure ids (fig4 ... fig7) or pipeline .toml files.")
    ],
    scale: ScaleOpt = "paper",
    executor: ExecutorOpt = SweepExecutor.local,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs",
            min=1,
            help="Cells at once (default: all cores; Ray: the cluster's CPUs; SLURM: 64 jobs).",
            show_default=False,
        ),
    ] = None,
    address: AddressOpt = None,
    slurm_cluster: SlurmClusterOpt = None,
    slurm_options: SlurmOptionOpt = None,
    slurm_folder: SlurmFolderOpt = None,
    dry_run: Annotated[
        bool,
        typer.Option(
            "--dry-run", metavar="", help="Print the plan and its time estimate; build nothing."
        ),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Build every missing cell of one or more figure pipelines (teachers → trees → runs).

    Finished cells are reused; a failed cell is reported and the rest go on (exit code 1 if any
    failed). Cells whose env, method or stage does not exist yet are listed as missing.

    Examples: eaa sweep fig4 --scale quick --jobs 2 ; eaa sweep fig4 fig5 --dry-run ;
    eaa --store /shared/artifacts sweep fig4 --executor slurm --slurm-option partition=cpu
    (or --executor ray --address auto) ;
    eaa sweep fig4 --scale quick --executor slurm --slurm-cluster local --jobs 2
    """
    from eaa_cli.pipelines import plan, resolve_pipeline
    from eaa_cli.sweep import estimate, run_plan

    slurm = slurm_config(executor, slurm_cluster, slurm_folder, slurm_options)
    store = open_store(ctx)
    paths = [resolve_pipeline(p) for p in pipelines]
    the_plan = plan(paths, scale, store)
    n_jobs = jobs or (slurm.default_jobs if slurm is not None else usable_cpus())
    est = estimate(the_plan, store, jobs=n_jobs)
    if dry_run:
        paper = None
        if scale != "paper":
            paper_plan = plan(paths, "paper", store)
            paper = estimate(paper_plan, store, jobs=n_jobs)
        if as_json:
            doc = _plan_dict(the_plan, est)
            doc["paper_estimate"] = asdict(paper) if paper is not None else doc["estimate"]
            print_json(doc)
            return
        _render_plan(the_plan, est)
        if paper is not None:
            console.print(f"estimate: {_estimate_line(paper, 'paper')}", highlight=False)
        return
    for pc in the_plan.by_status("invalid") + the_plan.by_status("blocked"):
        err_console.print(f"{pc.status}: {pc.reason}", markup=False, highlight=False)
    progress = progress_bar(
        f"[bold]sweep[/bold] {' '.join(pipelines)} ({scale})",
        "running {task.fields[running]}  failed {task.fields[failed]}",
        as_json,
    )
    with progress as bar:
        task = bar.add_task("sweep", total=est.n_cells, running=0, failed=0)

        def on_progress(p: SweepProgress) -> None:
            bar.update(task, completed=p.done, running=len(p.running), failed=p.failed)
            o = p.ended
            if o is None or as_json:
                return
            if o.status == "built":
                line = f"built    {o.name}  {o.id}  {_hms(o.wall_time_s or 0)}"
                if o.cpu_time_s is not None:
                    line += f" (CPU {_hms(o.cpu_time_s)})"
            else:
                line = f"{o.status.upper():8s} {o.name}: {o.error}"
            (console if o.status == "built" else err_console).print(
                line, markup=False, highlight=False, soft_wrap=True
            )

        report = run_plan(
            the_plan,
            store,
            executor=executor.value,
            jobs=jobs,
            address=address,
            slurm=slurm,
            progress=on_progress,
            command=["eaa", *sys.argv[1:]],
        )
    counts = the_plan.counts()
    summary = {
        "built": report.count("built"),
        "reused": counts["finished"],
        "failed": report.count("failed"),
        "skipped": report.count("skipped"),
        "missing": counts["missing"],
        "invalid": counts["invalid"] + counts["blocked"],
        "wall_time_s": report.wall_time_s,
        "executor": report.executor,
        "jobs": report.jobs,
    }
    if as_json:
        print_json(
            {
                **summary,
                "outcomes": [asdict(o) for o in report.outcomes.values()],
                "missing_cells": [
                    {"name": pc.cell.name, "reason": pc.reason}
                    for pc in the_plan.by_status("missing")
                ],
            }
        )
    else:
        title = f"sweep {' '.join(pipelines)} ({scale} scale)"
        table = Table(title=title, min_width=len(title))  # a long path stays on one line
        table.add_column("cells")
        table.add_column("count")
        for key in ("built", "reused", "failed", "skipped", "missing", "invalid"):
            table.add_row(key, str(summary[key]))
        table.add_row("wall time", _hms(report.wall_time_s))
        console.print(table)
        reasons: dict[str, int] = {}
        for pc in the_plan.by_status("missing"):
            reasons[pc.reason or "?"] = reasons.get(pc.reason or "?", 0) + 1
        for reason, n in reasons.items():
            console.print(f"missing: {_cells(n)} ({reason})", highlight=False)
    if not report.ok:
        raise typer.Exit(code=1)
