"""``eaa train-ltt``: train a Learn to Teach teacher (and the bar ``advise --method ltt`` shows).

Reads a teacher artefact; writes an ``ltt`` artefact through :mod:`eaa_cli.stages.train_ltt`.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Annotated, Any

import typer

from eaa_cli.cli.common import (
    AddressOpt,
    ExecutorOpt,
    ForceOpt,
    JsonOpt,
    NameOpt,
    ResumeOpt,
    SeedOpt,
    SlurmClusterOpt,
    SlurmFolderOpt,
    SlurmOptionOpt,
    SweepExecutor,
    family_defaults_help,
    open_store,
    progress_bar,
    render_manifest_summary,
    slurm_config,
)
from eaa_cli.cli.config import ConfigFileOpt, SetOpt, with_overrides

if TYPE_CHECKING:  # the stage (and torch) load on first use, not with `eaa --help`
    from eaa_cli.stages.executors import ExecutorName, SlurmConfig
    from eaa_cli.stages.train_ltt import LttConfig, LttProgress
    from eaa_cli.store import ArtifactStore, Manifest

__all__ = ["trained_ltt", "train_ltt_cmd"]


def trained_ltt(
    config: LttConfig,
    teacher: str,
    store: ArtifactStore,
    as_json: bool,
    *,
    executor: ExecutorName = "local",
    jobs: int | None = None,
    address: str | None = None,
    slurm: SlurmConfig | None = None,
    name: str | None = None,
    force: bool = False,
    resume: bool = False,
) -> Manifest:
    """Train (or find in the store) the LtT teacher of ``config`` under a progress bar."""
    from eaa_cli.stages.train_ltt import train_ltt

    with progress_bar(
        "[bold]train-ltt[/bold] sessions",
        "iteration {task.fields[it]}  G {task.fields[g]}  mean G {task.fields[mean]}",
        as_json,
    ) as bar:
        task = bar.add_task("ltt", total=None, it="-", g="-", mean="-")

        def on_progress(p: LttProgress) -> None:
            fields: dict[str, Any] = {"it": f"{p.iteration + 1}/{p.n_iterations}"}
            if p.session_return is not None:
                fields["g"] = f"{p.session_return:.3f}"
            if p.mean_return is not None:
                fields["mean"] = f"{p.mean_return:.3f}"
            bar.update(task, completed=p.sessions_done, total=p.n_sessions, **fields)

        return train_ltt(
            config,
            teacher,
            store,
            executor=executor,
            jobs=jobs,
            address=address,
            slurm=slurm,
            name=name,
            force=force,
            resume=resume,
            command=["eaa", *sys.argv[1:]],
            progress=on_progress,
        )


def train_ltt_cmd(
    ctx: typer.Context,
    teacher: Annotated[str, typer.Option("--teacher", help="Teacher artefact id or name.")],
    iterations: Annotated[
        int | None,
        typer.Option(
            "--iterations",
            min=1,
            help=f"PGPE iterations J (default {family_defaults_help(lambda d: d.ltt_iterations)}).",
        ),
    ] = None,
    perturbations: Annotated[
        int, typer.Option("--perturbations", min=1, help="Perturbations m (2m sessions each).")
    ] = 4,
    session_episodes: Annotated[
        int | None,
        typer.Option(
            "--session-episodes",
            min=1,
            help="Training episodes E between checkpoints (default "
            f"{family_defaults_help(lambda d: d.ltt_session_episodes)}).",
            show_default=False,
        ),
    ] = None,
    checkpoints: Annotated[
        int | None,
        typer.Option(
            "--checkpoints",
            min=1,
            help="Checkpoints H per session (default "
            f"{family_defaults_help(lambda d: d.ltt_checkpoints)}).",
            show_default=False,
        ),
    ] = None,
    eval_episodes: Annotated[
        int, typer.Option("--eval-episodes", min=1, help="Evaluation episodes K_e per checkpoint.")
    ] = 20,
    budget: Annotated[
        int | None,
        typer.Option(
            "--budget",
            min=0,
            help="Advice budget B0 per session (default "
            f"{family_defaults_help(lambda d: d.budget)}).",
            show_default=False,
        ),
    ] = None,
    executor: ExecutorOpt = SweepExecutor.local,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs",
            min=1,
            help="Sessions at once (default: all cores, at most 2m; Ray: the cluster's CPUs; "
            "SLURM: 64 jobs).",
            show_default=False,
        ),
    ] = None,
    address: AddressOpt = None,
    slurm_cluster: SlurmClusterOpt = None,
    slurm_options: SlurmOptionOpt = None,
    slurm_folder: SlurmFolderOpt = None,
    seed: SeedOpt = 0,
    name: NameOpt = None,
    sets: SetOpt = None,
    config_file: ConfigFileOpt = None,
    force: ForceOpt = False,
    resume: ResumeOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Train a Learn to Teach teacher: a learned advise/don't-advise policy (LtT-PGPE).

    Each of the J iterations runs 2m student training sessions in parallel and updates θ; the
    result (θ̄, I_ref, R_ref, the session log) advises with `eaa advise --method ltt --ltt ID`.
    Finished sessions are kept until the artefact commits: --resume reruns only the rest.

    Examples: eaa train-ltt --teacher teacher-4room --jobs 2 --name ltt-4room ;
    eaa train-ltt --teacher teacher-4room --iterations 1 --perturbations 1 --checkpoints 20 ;
    eaa train-ltt --teacher teacher-14room --executor ray --address auto ;
    eaa train-ltt --teacher teacher-14room --executor slurm --slurm-option partition=cpu
    """
    from eaa_cli.stages.train_ltt import LttConfig

    slurm = slurm_config(executor, slurm_cluster, slurm_folder, slurm_options)

    config = LttConfig(
        iterations=iterations,
        perturbations=perturbations,
        session_episodes=session_episodes,
        checkpoints=checkpoints,
        eval_episodes=eval_episodes,
        budget=budget,
        seed=seed,
    )
    config = with_overrides(config, sets, config_file, "train-ltt")
    store = open_store(ctx)
    manifest = trained_ltt(
        config,
        teacher,
        store,
        as_json,
        executor=executor.value,
        jobs=jobs,
        address=address,
        slurm=slurm,
        name=name,
        force=force,
        resume=resume,
    )
    render_manifest_summary(manifest, store, as_json, title="ltt")
