"""The advised-student stages: ``advise`` and ``transfer``, with the options they share.

Each command builds its stage's config, calls the stage (:mod:`eaa_cli.stages.advise`,
:mod:`eaa_cli.stages.transfer`) under a progress bar and renders the new run's manifest. Reads
and writes the artefact store of ``--store``.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from enum import Enum
from typing import TYPE_CHECKING, Annotated, Any

import typer

from eaa_cli.cli.common import (
    ForceOpt,
    JsonOpt,
    NameOpt,
    SeedOpt,
    family_defaults_help,
    open_store,
    progress_bar,
    render_manifest_summary,
)
from eaa_cli.cli.config import ConfigFileOpt, SetOpt, with_overrides
from eaa_cli.cli.ltt import trained_ltt
from eaa_cli.defaults import CONTINUE_DECAY, TRANSFER_EPISODES

if TYPE_CHECKING:
    from eaa_cli.stages.advise import AdviseProgress
    from eaa_cli.store import Manifest

__all__ = [
    "HeuristicName",
    "GuidedAdvantage",
    "ImitationOf",
    "ImitationUntil",
    "AdviseMethod",
    "ReuseVariant",
    "DecayPer",
    "TrainOn",
    "TeacherMode",
    "TransferMethod",
    "TransferTeacherMode",
    "advise_cmd",
    "transfer_cmd",
]


# --- advise ---------------------------------------------------------------------------------------
class HeuristicName(str, Enum):
    """Advising heuristics (``eaa_cli.advising.heuristics.HEURISTICS``)."""

    early = "early"
    alternative = "alternative"
    importance = "importance"
    mistake = "mistake"


HeuristicOpt = Annotated[
    HeuristicName, typer.Option("--heuristic", help="When the teacher advises.")
]
TreeOpt = Annotated[
    str | None, typer.Option("--tree", help="Tree distilled from the teacher (needed for eaa).")
]
EvalEveryOpt = Annotated[
    int | None,
    typer.Option(
        "--eval-every",
        min=1,
        help="Episodes between evaluations (default episodes // 200).",
        show_default=False,
    ),
]
EvalEpisodesOpt = Annotated[
    int, typer.Option("--eval-episodes", min=1, help="Greedy episodes per evaluation.")
]


class GuidedAdvantage(str, Enum):
    """The policy-gradient weight of a COMA student's advised and reused steps."""

    counterfactual = "counterfactual"
    nonnegative = "nonnegative"


class ImitationOf(str, Enum):
    """Which guided steps a COMA student's imitation term covers."""

    advice_reuse = "advice+reuse"
    advice = "advice"


class ImitationUntil(str, Enum):
    """Where a COMA student's imitation term stops."""

    always = "always"
    greedy = "greedy"


_PER_STAGE = " (Default: the stage's student, advise ADVISED_COMA, transfer per method.)"
LegacyEvalOpt = Annotated[
    bool,
    typer.Option(
        "--legacy-eval", metavar="", help="Also evaluate with the original's mixed protocol."
    ),
]
ImitationOpt = Annotated[
    float | None,
    typer.Option(
        "--imitation",
        min=0.0,
        help="COMA students (USAR): weight of the imitation term on advised and reused steps "
        "(0 = the original update)." + _PER_STAGE,
        show_default=False,
    ),
]
ImitationOfOpt = Annotated[
    ImitationOf | None,
    typer.Option(
        "--imitation-of",
        help="COMA students: imitate advice and internal-model reuse, or fresh advice only."
        + _PER_STAGE,
        show_default=False,
    ),
]
ImitationUntilOpt = Annotated[
    ImitationUntil | None,
    typer.Option(
        "--imitation-until",
        help="COMA students: imitate on every guided step (always), or only where the "
        "network's greedy action is not yet the guided one (greedy)." + _PER_STAGE,
        show_default=False,
    ),
]
AdviceReplayOpt = Annotated[
    int | None,
    typer.Option(
        "--advice-replay",
        min=0,
        metavar="EPISODES",
        help="COMA students: keep the last N episodes with advice and imitate their advised "
        "steps again after every update, also once the budget is spent (0 = off; default: "
        "advise 1000, transfer 0).",
        show_default=False,
    ),
]
GuidedAdvantageOpt = Annotated[
    GuidedAdvantage | None,
    typer.Option(
        "--guided-advantage",
        help="COMA students: advantage of advised and reused steps, as for any step "
        "(counterfactual) or clipped at 0 (nonnegative)." + _PER_STAGE,
        show_default=False,
    ),
]


def _student_coma(
    base: Any,
    imitation: float | None,
    of: ImitationOf | None,
    until: ImitationUntil | None,
    advantage: GuidedAdvantage | None,
    replay: int | None = None,
) -> Any:
    """``base`` (the stage's default ComaConfig) with the options of learning from advice that
    were given applied."""
    given = {
        "guided_imitation": imitation,
        "guided_imitation_of": None if of is None else of.value,
        "guided_imitation_until": None if until is None else until.value,
        "guided_advantage": None if advantage is None else advantage.value,
        "advice_replay": replay,
    }
    return dataclasses.replace(base, **{k: v for k, v in given.items() if v is not None})


class AdviseMethod(str, Enum):
    """Advising methods (``eaa_cli.advising.student.METHODS``)."""

    eaa = "eaa"
    aa = "aa"
    none = "none"
    qchange = "qchange"
    decay_reuse = "decay-reuse"
    reuse_budget = "reuse-budget"
    random = "random"
    ltt = "ltt"


class ReuseVariant(str, Enum):
    """Parameters and rules of the memory-based methods (``eaa_cli.advising.reuse``)."""

    eaa = "eaa"
    zhu = "zhu"


class DecayPer(str, Enum):
    """What the reuse decay γ counts."""

    episode = "episode"
    follow = "follow"


class TrainOn(str, Enum):
    """What an advised PPO student (Pacman) trains on (``PPOConfig.train_on``)."""

    executed_behaviour = "executed-behaviour"
    executed = "executed"
    sampled = "sampled"


class TeacherMode(str, Enum):
    """Who advises: the teacher network, or its distilled tree alone."""

    network = "network"
    tree = "tree"


def advise_cmd(
    ctx: typer.Context,
    teacher: Annotated[str, typer.Option("--teacher", help="Teacher artefact id or name.")],
    tree: TreeOpt = None,
    heuristic: HeuristicOpt = HeuristicName.mistake,
    method: Annotated[
        AdviseMethod,
        typer.Option(
            "--method",
            help=(
                "eaa: with explanations; aa: advice only; none; qchange, decay-reuse, "
                "reuse-budget: advice memory (Zhu et al.); random: uniform actions; ltt: "
                "Learn to Teach (a learned teacher policy, --ltt)."
            ),
        ),
    ] = AdviseMethod.eaa,
    ltt: Annotated[
        str | None,
        typer.Option(
            "--ltt",
            help=(
                "--method ltt: the LtT teacher (eaa train-ltt); default: train (or reuse) the "
                "default one for this teacher."
            ),
            show_default=False,
        ),
    ] = None,
    reuse_variant: Annotated[
        ReuseVariant,
        typer.Option("--reuse-variant", help="Memory methods: the EAA code's rules, or Zhu's."),
    ] = ReuseVariant.eaa,
    budget: Annotated[
        int | None,
        typer.Option(
            "--budget",
            help="Advised (agent, step) pairs (default "
            f"{family_defaults_help(lambda d: d.budget)}).",
            show_default=False,
        ),
    ] = None,
    episodes: Annotated[
        int | None,
        typer.Option(
            "--episodes",
            min=1,
            help=f"Training episodes (default {family_defaults_help(lambda d: d.episodes)}).",
            show_default=False,
        ),
    ] = None,
    seed: SeedOpt = 0,
    decay: Annotated[
        float,
        typer.Option("--decay", min=0.0, max=1.0, help="Reuse decay γ (reuse w.p. γ^episode)."),
    ] = 1.0,
    decay_per: Annotated[
        DecayPer,
        typer.Option(
            "--decay-per",
            help="What γ counts: training episodes (paper) or each agent's follows of its "
            "internal model (the original HFO code: --decay 0.997 --decay-per follow).",
        ),
    ] = DecayPer.episode,
    threshold: Annotated[
        float | None,
        typer.Option(
            "--threshold",
            help="Importance threshold (default "
            f"{family_defaults_help(lambda d: (d.importance_threshold, d.mistake_threshold))}).",
            show_default=False,
        ),
    ] = None,
    eval_every: EvalEveryOpt = None,
    eval_episodes: EvalEpisodesOpt = 20,
    teacher_mode: Annotated[
        TeacherMode, typer.Option("--teacher-mode", help="network, or the tree alone.")
    ] = TeacherMode.network,
    legacy_eval: LegacyEvalOpt = False,
    train_on: Annotated[
        TrainOn,
        typer.Option(
            "--train-on",
            help="PPO students (Pacman): the executed action with the probability of whoever "
            "chose it; with the student's own probability (diverges under EAA); or the "
            "student's own sample (the original's buffer).",
        ),
    ] = TrainOn.executed_behaviour,
    allow_foreign_tree: Annotated[
        bool,
        typer.Option(
            "--allow-foreign-tree", metavar="", help="Accept a tree distilled from another teacher."
        ),
    ] = False,
    imitation: ImitationOpt = None,
    imitation_of: ImitationOfOpt = None,
    imitation_until: ImitationUntilOpt = None,
    guided_advantage: GuidedAdvantageOpt = None,
    advice_replay: AdviceReplayOpt = None,
    name: NameOpt = None,
    sets: SetOpt = None,
    config_file: ConfigFileOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Train a student with an advising teacher (EAA or plain AA) and store the run.

    Examples: eaa advise --teacher teacher-4room --tree tree-4room --heuristic mistake ;
    eaa advise --teacher teacher-4room --tree tree-4room --heuristic early --method aa --seed 1 ;
    eaa advise --teacher teacher-4room --tree tree-4room --episodes 500 --budget 2000 --name demo ;
    eaa advise --teacher teacher-4room --method ltt --ltt ltt-4room --seed 0
    """
    from eaa_cli.stages.advise import ADVISED_COMA, ADVISED_PPO, AdviseConfig, advise

    config = AdviseConfig(
        ppo=dataclasses.replace(ADVISED_PPO, train_on=train_on.value),
        coma=_student_coma(
            ADVISED_COMA,
            imitation,
            imitation_of,
            imitation_until,
            guided_advantage,
            advice_replay,
        ),
        heuristic=heuristic.value,
        method=method.value,
        episodes=episodes,
        budget=budget,
        threshold=threshold,
        reuse_decay=decay,
        reuse_decay_per=decay_per.value,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
        teacher_mode=teacher_mode.value,
        legacy_eval=legacy_eval,
        allow_foreign_tree=allow_foreign_tree,
        reuse_variant=reuse_variant.value,
        seed=seed,
    )
    config = with_overrides(config, sets, config_file, "advise")
    store = open_store(ctx)
    if method is AdviseMethod.ltt and ltt is None:  # the default LtT teacher of this teacher
        from eaa_cli.stages.train_ltt import LttConfig

        ltt = trained_ltt(LttConfig(), teacher, store, as_json).id
    manifest = _advised_run(
        f"[bold]advise[/bold] {method.value}-{heuristic.value}",
        episodes,
        as_json,
        lambda progress: advise(
            config,
            teacher,
            tree,
            store,
            ltt=ltt,
            name=name,
            force=force,
            command=["eaa", *sys.argv[1:]],
            progress=progress,
        ),
    )
    render_manifest_summary(manifest, store, as_json, title="run")


def _advised_run(
    title: str,
    episodes: int | None,
    as_json: bool,
    build: Callable[[Callable[[AdviseProgress], None]], Manifest],
) -> Manifest:
    """Run an advised-student stage (``advise``, ``transfer``) under a progress bar:
    ``build(progress)`` runs the stage with the bar's callback and returns its manifest."""
    with progress_bar(
        title,
        "return {task.fields[ret]:.2f}  budget {task.fields[budget]}  "
        "model {task.fields[size]}  eval {task.fields[ev]}",
        as_json,
    ) as bar:
        task = bar.add_task("run", total=episodes, ret=0.0, budget="-", size=0, ev="-")

        def on_progress(p: AdviseProgress) -> None:
            fields: dict[str, Any] = {
                "ret": p.recent_return,
                "budget": p.budget_left,
                "size": p.internal_model_size,
            }
            if p.eval_return is not None:
                fields["ev"] = f"{p.eval_return:.2f}"
            bar.update(task, completed=p.episode, total=p.n_episodes, **fields)

        return build(on_progress)


class TransferMethod(str, Enum):
    """Transfer methods (``eaa_cli.stages.transfer.TRANSFER_METHODS``)."""

    eaa = "eaa"
    aa = "aa"
    scratch = "scratch"
    nn_transfer = "nn-transfer"
    nn_pretrain = "nn-pretrain"
    continue_ = "continue"


class TransferTeacherMode(str, Enum):
    """Who advises in a transfer run: the network with its tree, or the tree alone."""

    nn_tree = "nn+tree"
    tree = "tree"


def transfer_cmd(
    ctx: typer.Context,
    target_env: Annotated[
        str, typer.Option("--target-env", help="Env the student learns in (eaa envs list).")
    ],
    teacher: Annotated[
        str | None,
        typer.Option("--teacher", help="Source teacher artefact id or name (not for continue)."),
    ] = None,
    tree: TreeOpt = None,
    from_run: Annotated[
        str | None,
        typer.Option("--from-run", help="continue: the EAA run (in the source env) to go on from."),
    ] = None,
    method: Annotated[
        TransferMethod,
        typer.Option(
            "--method",
            help="eaa, aa, scratch, nn-transfer, nn-pretrain, or continue (no teacher).",
        ),
    ] = TransferMethod.eaa,
    heuristic: HeuristicOpt = HeuristicName.mistake,
    teacher_mode: Annotated[
        TransferTeacherMode,
        typer.Option("--teacher-mode", help="nn+tree (network advises, tree explains) or tree."),
    ] = TransferTeacherMode.nn_tree,
    always_accept: Annotated[
        bool,
        typer.Option(
            "--always-accept", metavar="", help="Take every advice (no reflection; ablation)."
        ),
    ] = False,
    legacy_eval: LegacyEvalOpt = False,
    reflect: Annotated[
        bool,
        typer.Option(
            "--reflect", metavar="", help="continue: explore where reflection rejects the tree."
        ),
    ] = False,
    reflect_reuse: Annotated[
        bool,
        typer.Option(
            "--reflect-reuse/--no-reflect-reuse",
            metavar="",
            help="Reflection also covers the internal model (off = the original).",
        ),
    ] = True,
    explore_episodes: Annotated[
        int,
        typer.Option("--explore-episodes", min=0, help="continue --reflect: exploring episodes."),
    ] = 500,
    episodes: Annotated[
        int | None,
        typer.Option(
            "--episodes",
            min=1,
            help=f"Target training episodes (default {TRANSFER_EPISODES}).",
            show_default=False,
        ),
    ] = None,
    budget: Annotated[
        int | None,
        typer.Option(
            "--budget", help="Advised pairs (default per env family).", show_default=False
        ),
    ] = None,
    eval_every: EvalEveryOpt = None,
    eval_episodes: EvalEpisodesOpt = 20,
    seed: SeedOpt = 0,
    decay: Annotated[
        float | None,
        typer.Option(
            "--decay",
            min=0.0,
            max=1.0,
            help="Reuse decay γ: follow the internal model w.p. γ^episode, in training and "
            f"when deployed [default: continue {CONTINUE_DECAY}, the other methods 1 (never "
            "decay)].",
            show_default=False,
        ),
    ] = None,
    imitation: ImitationOpt = None,
    imitation_of: ImitationOfOpt = None,
    imitation_until: ImitationUntilOpt = None,
    guided_advantage: GuidedAdvantageOpt = None,
    advice_replay: AdviceReplayOpt = None,
    name: NameOpt = None,
    sets: SetOpt = None,
    config_file: ConfigFileOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Train a student in a target env, advised by a teacher from a source env (or not).

    Examples: eaa transfer --teacher teacher-4room-norubble --tree tree-4room-norubble
    --target-env usar-4room-rubble3 --heuristic early ;
    eaa transfer --teacher teacher-4room-norubble --target-env usar-4room-rubble3 --method scratch ;
    eaa transfer --from-run src-eaa --target-env usar-4room-rubble3 --method continue --reflect
    """
    from eaa_cli.stages.transfer import TransferConfig, transfer, transfer_coma

    config = TransferConfig(
        target_env=target_env,
        method=method.value,
        heuristic=heuristic.value,
        teacher_mode=teacher_mode.value,
        always_accept=always_accept,
        legacy_eval=legacy_eval,
        reflect=reflect,
        reflect_reuse=reflect_reuse,
        explore_episodes=explore_episodes,
        episodes=episodes,
        budget=budget,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
        reuse_decay=decay,
        seed=seed,
        coma=_student_coma(
            transfer_coma(method.value),
            imitation,
            imitation_of,
            imitation_until,
            guided_advantage,
            advice_replay,
        ),
    )
    config = with_overrides(config, sets, config_file, "transfer")
    store = open_store(ctx)
    manifest = _advised_run(
        f"[bold]transfer[/bold] {method.value} → {target_env}",
        episodes,
        as_json,
        lambda progress: transfer(
            config,
            store,
            teacher=teacher,
            tree=tree,
            from_run=from_run,
            name=name,
            force=force,
            command=["eaa", *sys.argv[1:]],
            progress=progress,
        ),
    )
    render_manifest_summary(manifest, store, as_json, title="run")
