"""The teacher stages: ``train-teacher``, ``evaluate``, ``import-legacy-teacher``,
``import-teacher`` and ``distill``.

Each command builds its stage's config, calls the stage (:mod:`eaa_cli.stages`) under a progress
bar and renders the new artefact's manifest. Reads and writes the artefact store of ``--store``.
"""

from __future__ import annotations

import json
import sys
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.table import Table

from eaa_cli.cli.common import (
    ForceOpt,
    JsonOpt,
    NameOpt,
    RefArg,
    ResumeOpt,
    SeedOpt,
    console,
    err_console,
    open_store,
    print_json,
    progress_bar,
    render_manifest_summary,
)
from eaa_cli.cli.config import ConfigFileOpt, SetOpt, with_overrides
from eaa_cli.errors import ConfigError

if TYPE_CHECKING:
    from eaa_cli.stages.distill import DistillProgress
    from eaa_cli.stages.train_teacher import TrainProgress
    from eaa_cli.store import Manifest

__all__ = [
    "TreeInputs",
    "train_teacher_cmd",
    "evaluate_cmd",
    "import_legacy_cmd",
    "import_teacher_cmd",
    "distill_cmd",
]


def _env_settings(pairs: list[str]) -> dict[str, object]:
    """``["port=6000", "backend=server"]`` -> ``{"port": 6000, "backend": "server"}``."""
    settings: dict[str, object] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(
                f"--env-set must be KEY=VALUE, e.g. --env-set port=6000; got {pair!r}"
            )
        try:
            value: object = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        settings[key.strip()] = value
    return settings


def train_teacher_cmd(
    ctx: typer.Context,
    env: Annotated[
        str, typer.Option("--env", help="Registered env id (eaa envs list).")
    ] = "usar-4room",
    episodes: Annotated[
        int | None,
        typer.Option("--episodes", min=1, help="COMA / SARSA: training episodes [16000]."),
    ] = None,
    iterations: Annotated[
        int | None,
        typer.Option("--iterations", min=1, help="PPO: iterations of 5,000 steps [150]."),
    ] = None,
    learner: Annotated[
        str | None,
        typer.Option(
            "--learner", help="coma, ppo or sarsa [the env's: USAR coma, Pacman ppo, HFO sarsa]"
        ),
    ] = None,
    seed: SeedOpt = 0,
    name: NameOpt = None,
    eval_every: Annotated[
        int | None,
        typer.Option(
            "--eval-every", min=1, help="Episodes (COMA) / iterations (PPO) between evaluations."
        ),
    ] = None,
    eval_episodes: Annotated[
        int, typer.Option("--eval-episodes", min=1, help="Episodes per evaluation.")
    ] = 50,
    resume: ResumeOpt = False,
    checkpoint_every: Annotated[
        int,
        typer.Option(
            "--checkpoint-every", min=1, help="Episodes (COMA) / iterations (PPO) per checkpoint."
        ),
    ] = 500,
    env_set: Annotated[
        list[str] | None,
        typer.Option(
            "--env-set",
            help="KEY=VALUE env setting (repeatable; VALUE is JSON or a string), e.g. "
            "--env-set backend=server --env-set port=6000 for a running HFO server.",
        ),
    ] = None,
    sets: SetOpt = None,
    config_file: ConfigFileOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Train a teacher from scratch (COMA for USAR, PPO for Pacman, SARSA for HFO) and store it.

    Examples: eaa train-teacher --env usar-4room --episodes 16000 --name teacher-4room ;
    eaa train-teacher --env usar-14room --episodes 40000 --eval-every 1000 --resume ;
    eaa train-teacher --env pacman-classic --iterations 150 --name teacher-pacman ;
    eaa train-teacher --env hfo-2v2 --env-set backend=server --env-set port=6000
    """
    from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher

    lengths: dict[str, Any] = {"episodes": episodes, "iterations": iterations}
    config = TrainTeacherConfig(
        env=env,
        learner=learner,
        seed=seed,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
        env_overrides=_env_settings(env_set or []),
        **{k: v for k, v in lengths.items() if v is not None},
    )
    config = with_overrides(config, sets, config_file, "train-teacher")
    unit = "iterations" if config.learner == "ppo" else "episodes"
    other = "episodes" if unit == "iterations" else "iterations"
    if lengths[other] is not None:
        raise ConfigError(
            f"--{other} does not apply to the {config.learner} learner; pass --{unit} instead"
        )
    store = open_store(ctx)
    with progress_bar(
        "[bold]train-teacher[/bold] {task.fields[env]}",
        "{task.fields[eps]}recent {task.fields[recent]:.2f}  eval {task.fields[ev]}",
        as_json,
    ) as bar:
        task = bar.add_task("train", total=config.length, env=env, eps="", recent=0.0, ev="-")

        def on_progress(p: TrainProgress) -> None:
            fields: dict[str, Any] = {"recent": p.recent_return}
            if p.epsilon is not None:
                fields["eps"] = f"ε {p.epsilon:.3f}  "
            if p.eval_return is not None:
                fields["ev"] = f"{p.eval_return:.2f}"
            bar.update(task, completed=p.episode, **fields)

        manifest = train_teacher(
            config,
            store,
            name=name,
            force=force,
            resume=resume,
            checkpoint_every=checkpoint_every,
            command=["eaa", *sys.argv[1:]],
            progress=on_progress,
        )
    render_manifest_summary(manifest, store, as_json, title="teacher")


# --- evaluate -------------------------------------------------------------------------------------
def evaluate_cmd(
    ctx: typer.Context,
    ref: RefArg,
    env: Annotated[
        str | None, typer.Option("--env", help="Env to act in (default: the artefact's own).")
    ] = None,
    episodes: Annotated[int, typer.Option("--episodes", min=1, help="Greedy episodes.")] = 100,
    seed: SeedOpt = 0,
    as_json: JsonOpt = False,
) -> None:
    """Run a stored teacher (or student) greedily and print mean/std return.

    Example: eaa evaluate demo-teacher --env usar-4room --episodes 300
    """
    from eaa_cli.stages.evaluate import evaluate_artifact

    report = evaluate_artifact(
        open_store(ctx, existing=True), ref, env=env, n_episodes=episodes, seed=seed
    )
    if as_json:
        print_json(report.to_dict())
        return
    table = Table(title=f"greedy evaluation of {report.kind} {report.artifact_id}")
    for col in ("env", "episodes", "mean", "std", "min", "max"):
        table.add_column(col)
    table.add_row(
        report.env,
        str(report.n_episodes),
        f"{report.mean_return:.3f}",
        f"{report.std_return:.3f}",
        f"{report.min_return:.1f}",
        f"{report.max_return:.1f}",
    )
    console.print(table)


# --- import-legacy-teacher ------------------------------------------------------------------------
def import_legacy_cmd(
    ctx: typer.Context,
    path: Annotated[
        Path,
        typer.Argument(
            exists=True,
            file_okay=False,
            help="Directory with rnn_params.pkl and critic_params.pkl.",
        ),
    ],
    env: Annotated[str, typer.Option("--env", help="Env the weights act in.")] = (
        "usar-4room-norubble"
    ),
    name: NameOpt = None,
    eval_episodes: Annotated[int, typer.Option("--eval-episodes", min=1)] = 300,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Store the original authors' COMA weights as a teacher artefact.

    Example, beside a clone of the authors' repository: eaa import-legacy-teacher
    explainable_action_advising/USAR/model/coma/teacher/Simple_4_Room/no_rubble
    --env usar-4room-norubble --name legacy-norubble
    """
    from eaa_cli.stages.import_legacy import ImportLegacyConfig, import_legacy_teacher

    config = ImportLegacyConfig(path=path, env=env, eval_episodes=eval_episodes)
    store = open_store(ctx)
    manifest = import_legacy_teacher(
        config, store, name=name, force=force, command=["eaa", *sys.argv[1:]]
    )
    render_manifest_summary(manifest, store, as_json, title="legacy teacher")


# --- import-teacher -------------------------------------------------------------------------------
def import_teacher_cmd(
    ctx: typer.Context,
    policy: Annotated[
        Path,
        typer.Argument(
            exists=True,
            dir_okay=False,
            help="A torch.export program (torch.export.save), e.g. policy.pt2.",
        ),
    ],
    env: Annotated[str, typer.Option("--env", help="Env the policy acts in.")],
    name: NameOpt = None,
    eval_episodes: Annotated[int, typer.Option("--eval-episodes", min=1)] = 300,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the evaluation.")] = 0,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Store a policy trained anywhere as a teacher artefact (distil, evaluate, advise with it).

    The program maps (n_agents, obs_dim) float32 observations to (n_agents, n_actions) logits.
    Example: eaa import-teacher policy.pt2 --env usar-4room --name my-teacher
    """
    from eaa_cli.stages.import_teacher import ImportTeacherConfig, import_teacher

    config = ImportTeacherConfig(policy=policy, env=env, eval_episodes=eval_episodes, seed=seed)
    store = open_store(ctx)
    manifest = import_teacher(config, store, name=name, force=force, command=["eaa", *sys.argv[1:]])
    render_manifest_summary(manifest, store, as_json, title="imported teacher")


# --- distill --------------------------------------------------------------------------------------
class TreeInputs(str, Enum):
    """What the distilled trees read (``eaa_cli.trees.paths.INPUT_MODES``)."""

    obs = "obs"
    obs_last_action = "obs+last_action"
    obs_last_action_step = "obs+last_action+step"


def distill_cmd(
    ctx: typer.Context,
    teacher: Annotated[str, typer.Option("--teacher", help="Teacher artefact id or name.")],
    iterations: Annotated[
        int, typer.Option("--iterations", min=1, help="VIPER iterations (original: 15).")
    ] = 15,
    samples: Annotated[
        int | None,
        typer.Option(
            "--samples",
            min=1,
            help="Rows resampled per agent and iteration (default 10000; --legacy: original's).",
            show_default=False,
        ),
    ] = None,
    max_depth: Annotated[
        int | None,
        typer.Option(
            "--max-depth", min=1, help="Tree depth limit (default: unlimited).", show_default=False
        ),
    ] = None,
    inputs: Annotated[
        TreeInputs | None,
        typer.Option(
            "--inputs",
            help="What the trees read (COMA teacher: obs+last_action+step; PPO, --legacy: obs).",
            show_default=False,
        ),
    ] = None,
    rollouts: Annotated[
        int, typer.Option("--rollouts", min=1, help="Tree-policy episodes per iteration.")
    ] = 100,
    eval_episodes: Annotated[
        int,
        typer.Option(
            "--eval-episodes", min=1, help="Greedy episodes for tree and teacher returns."
        ),
    ] = 300,
    legacy: Annotated[
        bool,
        typer.Option(
            "--legacy",
            metavar="",
            help="The original's VIPER: no relabelling, best-of-5 refit, dummy rows.",
        ),
    ] = False,
    seed: SeedOpt = 0,
    name: NameOpt = None,
    sets: SetOpt = None,
    config_file: ConfigFileOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Distil a stored teacher into one decision tree per agent with VIPER (a tree artefact).

    Examples: eaa distill --teacher teacher-4room --name tree-4room ;
    eaa distill --teacher legacy-norubble --iterations 10 --max-depth 8 ;
    eaa distill --teacher teacher-4room --legacy --name tree-4room-legacy
    """
    from eaa_cli.stages.distill import DistillConfig, distill

    config = DistillConfig(
        iterations=iterations,
        samples=samples,
        max_depth=max_depth,
        inputs=None if inputs is None else inputs.value,
        rollouts=rollouts,
        eval_episodes=eval_episodes,
        legacy=legacy,
        seed=seed,
    )
    config = with_overrides(config, sets, config_file, "distill")
    store = open_store(ctx)
    with progress_bar(
        "[bold]distill[/bold] {task.fields[teacher]}",
        "rows {task.fields[rows]}  fidelity {task.fields[fid]}  return {task.fields[ret]}",
        as_json,
    ) as bar:
        task = bar.add_task("distill", total=iterations, teacher=teacher, rows=0, fid="-", ret="-")

        def on_progress(p: DistillProgress) -> None:
            fields: dict[str, Any] = {"rows": p.n_rows}
            if p.fidelity is not None:
                fields.update(fid=f"{p.fidelity:.3f}", ret=f"{p.tree_return:.2f}")
                if not as_json:
                    err_console.print(
                        f"iteration {p.iteration}/{p.n_iterations}: fidelity {p.fidelity:.3f}, "
                        f"tree return {p.tree_return:.2f}, {p.n_rows} rows",
                        highlight=False,
                    )
            bar.update(task, completed=p.iteration, **fields)

        manifest = distill(
            config,
            teacher,
            store,
            name=name,
            force=force,
            command=["eaa", *sys.argv[1:]],
            progress=on_progress,
        )
    render_manifest_summary(manifest, store, as_json, title="tree")
    if not as_json:
        _render_tree_sizes(manifest)


def _render_tree_sizes(manifest: Manifest) -> None:
    m = manifest.metrics
    agents = [k.removeprefix("nodes_") for k in m if k.startswith("nodes_")]
    table = Table(title="trees per agent")
    for col in ("agent", "nodes", "depth", "leaves", "fidelity"):
        table.add_column(col)
    for agent in agents:
        table.add_row(
            agent,
            str(m[f"nodes_{agent}"]),
            str(m[f"depth_{agent}"]),
            str(m[f"leaves_{agent}"]),
            f"{m[f'fidelity_{agent}']:.3f}",
        )
    console.print(table)
