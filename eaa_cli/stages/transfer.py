"""Stage ``transfer``: a student learns in a target env, with a teacher from a source env or none.

Paper §V-C and Figs. 6–7 (spec/usar_original.md §6, DESIGN.md §5.6). The source is the env the
teacher (or the pretrained student) was trained in; the target is ``target_env``, which must have
the same agents, actions and observation size. Methods (:data:`TRANSFER_METHODS`):

- ``eaa``: EAA advised by the source teacher, in ``teacher_mode`` ``nn+tree`` (its network picks
  the action, the tree explains; the original's ``1-dt+nn``) or ``tree`` (the tree is the whole
  teacher, I(s) from the student's own logits; ``3-dt``: no network is ever queried). The student
  reflects (:mod:`eaa_cli.advising.reflection`): advice is refused when its explanation tests a
  feature only the source has, or when a feature only the target has is active in the agent's
  local view; a refusal spends no budget and logs a ``/reject`` event. ``always_accept`` is the
  ablation (no reflection).
- ``aa``: plain action advising with the same reflection (its second clause: there is no path).
- ``scratch``: the student alone in the target env from random weights.
- ``nn-transfer``: the source teacher's network, evaluated in the target and never trained.
- ``nn-pretrain``: the student starts from the source teacher's weights (fresh optimisers, a fresh
  ε schedule) and trains in the target with no advice.
- ``continue``: no teacher in the target (Fig. 7). A student trained with EAA in the source
  (``from_run``, an ``eaa advise`` run) continues in the target with its weights, ε schedule and
  internal models. With ``reflect`` it distrusts the internal-model branches that reflection
  rejects during its first ``explore_episodes`` target episodes and acts at random there instead
  ("EAA Explore"), and afterwards does not follow them; without ``reflect`` it follows every
  branch of its tree (the original's ``2-no_advice_target``). Either way it follows its tree with
  probability γ^j in target episode j (:data:`CONTINUE_DECAY`; the original: γ = 1), and learns
  with the original COMA update (:data:`CONTINUE_COMA`).

Writes a ``run`` artefact (stage ``transfer``) with the same files, curves and events as
``advise``; its config records the source and target envs and the feature shift, and its
metrics add ``n_reject``. Inputs: ``[teacher, tree]`` (or ``[teacher]``), or ``[run]`` for
``continue``.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import torch

from eaa_cli.advising.reflection import FeatureShift, check_compatible
from eaa_cli.advising.student import METHODS, Method
from eaa_cli.defaults import CONTINUE_DECAY, TRANSFER_EPISODES, family_key
from eaa_cli.envs import make, spec
from eaa_cli.errors import ConfigError, is_int
from eaa_cli.learners.coma import ComaConfig, id_document
from eaa_cli.seeding import single_threaded
from eaa_cli.stages.advise import (
    MODEL_FILE,
    STUDENT_FILE,
    STUDENT_INFO_FILE,
    TRANSFER_COMA,
    AdviseConfig,
    AdviseProgress,
    RunPlan,
    check_inputs,
    run_student,
)
from eaa_cli.stages.distill import load_tree
from eaa_cli.stages.teachers import load_teacher
from eaa_cli.store import ArtifactStore, Manifest
from eaa_cli.trees.memory import InternalModel

__all__ = [
    "TransferConfig",
    "TRANSFER_METHODS",
    "CONTINUE_COMA",
    "CONTINUE_DECAY",
    "transfer_coma",
    "transfer",
    "transfer_store_config",
]

logger = logging.getLogger(__name__)

TRANSFER_METHODS: tuple[str, ...] = (
    "eaa",
    "aa",
    "scratch",
    "nn-transfer",
    "nn-pretrain",
    "continue",
)
"""What ``eaa transfer --method`` accepts (see the module docstring)."""

CONTINUE_COMA = ComaConfig()
"""The COMA update of a student with no teacher in the target (``continue``): the original's.
Its only guided steps are reuse of its own internal model, whose branches can be wrong in the
target; imitating them taught the network the source's habits where the target needs new skills
(docs/learning-from-advice.md, "No teacher")."""

_ADVISE_METHOD = {
    "eaa": "eaa",
    "aa": "aa",
    "scratch": "none",
    "nn-transfer": "none",
    "nn-pretrain": "none",
    "continue": "none",
}
_CONTINUE = Method("continue", uses_teacher=False, uses_memory=True)


def transfer_coma(method: str) -> ComaConfig:
    """The COMA student a transfer ``method`` trains by default: :data:`CONTINUE_COMA` for
    continue, ``advise.TRANSFER_COMA`` for the others."""
    return CONTINUE_COMA if method == "continue" else TRANSFER_COMA


@dataclass(frozen=True, kw_only=True)
class TransferConfig:
    """Everything that determines a transfer run besides its inputs (and so its artefact id)."""

    target_env: str
    """registered env id the student learns in (`eaa envs list`), e.g. usar-4room-rubble3"""
    target_overrides: dict[str, Any] = field(default_factory=dict)
    """config overrides of the target env"""
    method: str = "eaa"
    """eaa, aa, scratch, nn-transfer, nn-pretrain or continue (module docstring)"""
    heuristic: str = "mistake"
    """advising heuristic of eaa / aa: early, alternative, importance or mistake"""
    teacher_mode: Literal["nn+tree", "tree"] = "nn+tree"
    """eaa / aa: nn+tree (the network advises, the tree explains; 1-dt+nn) or tree (the tree is
    the whole teacher; 3-dt)"""
    always_accept: bool = False
    """eaa / aa: take every piece of advice (the ablation; no reflection)"""
    reflect: bool = False
    """continue: distrust internal-model branches that reflection rejects (EAA Explore)"""
    reflect_reuse: bool = True
    """eaa / continue with reflect: reflection also covers the internal model, so a stored branch
    it rejects is not followed and the student's own policy acts there; False = the original,
    which followed its internal tree wherever it decided"""
    explore_episodes: int = 500
    """continue with reflect: target episodes during which rejected branches are explored
    (original: 500)"""
    episodes: int | None = None
    """target training episodes; None = 30,000 (the paper's,
    :data:`eaa_cli.defaults.TRANSFER_EPISODES`)"""
    budget: int | None = None
    """eaa / aa: advised (agent, step) pairs; None = the target family's (eaa_cli.defaults)"""
    threshold: float | None = None
    """importance threshold of importance / mistake; None = per env family"""
    alternative_every: int | None = None
    """alternative heuristic period; None = per env family"""
    eval_every: int | None = None
    """training episodes between evaluations; None = max(1, episodes // 200)"""
    eval_episodes: int = 20
    """greedy episodes per evaluation point"""
    legacy_eval: bool = False
    """eaa / aa: also evaluate with the original's protocol (internal model, else the teacher's
    free advice, rejected as in training, while budget remains, else an action sampled at ε = 0)"""
    reuse_decay: float | None = None
    """reuse decay γ (paper Alg. 1: reuse the internal model w.p. γ^j in target episode j; the
    deployed student follows it with the same probability); None = per method: continue
    :data:`CONTINUE_DECAY`, the others 1.0 (never decay)"""
    seed: int = 0
    """the one seed every random draw derives from"""
    coma: ComaConfig | None = None
    """the student's COMA hyperparameters; None = per method: continue :data:`CONTINUE_COMA`,
    the others ``advise.TRANSFER_COMA`` (the original's values plus the imitation term on guided
    steps; scratch and NN students have none)"""

    def __post_init__(self) -> None:
        if self.method not in TRANSFER_METHODS:
            raise ConfigError(
                f"'method' must be one of {', '.join(TRANSFER_METHODS)}; got {self.method!r}."
            )
        # per-method defaults, filled in so that the stored config (and the id) is explicit
        if self.reuse_decay is None:
            decay = CONTINUE_DECAY if self.method == "continue" else 1.0
            object.__setattr__(self, "reuse_decay", decay)
        if self.coma is None:
            object.__setattr__(self, "coma", transfer_coma(self.method))
        spec(self.target_env)  # UnknownNameError with "did you mean"
        if self.teacher_mode not in ("nn+tree", "tree"):
            raise ConfigError(
                f"'teacher_mode' must be one of nn+tree, tree; got {self.teacher_mode!r}."
            )
        if not is_int(self.explore_episodes) or self.explore_episodes < 0:
            raise ConfigError(
                f"'explore_episodes' must be an int >= 0; got {self.explore_episodes!r}."
            )
        for name in ("always_accept", "reflect", "reflect_reuse", "legacy_eval"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"'{name}' must be a bool; got {getattr(self, name)!r}.")
        if self.reflect and self.method != "continue":
            raise ConfigError(
                f"'reflect' is for method 'continue' (a student with no teacher); method "
                f"{self.method!r} reflects unless --always-accept"
            )
        if self.always_accept and not self.uses_teacher:
            raise ConfigError(
                f"'always_accept' needs advice (method eaa or aa); got method {self.method!r}"
            )
        if self.legacy_eval and not self.uses_teacher:
            raise ConfigError(
                f"'legacy_eval' evaluates with the teacher's advice (method eaa or aa); got method "
                f"{self.method!r}"
            )
        self.advise_config()  # validates the shared fields

    def advise_config(self) -> AdviseConfig:
        """The advised-run settings this transfer run shares with ``advise``."""
        assert self.reuse_decay is not None and self.coma is not None  # set in __post_init__
        return AdviseConfig(
            heuristic=self.heuristic,
            method=_ADVISE_METHOD[self.method],
            episodes=self.episodes or TRANSFER_EPISODES,
            budget=self.budget,
            threshold=self.threshold,
            alternative_every=self.alternative_every,
            eval_every=self.eval_every,
            eval_episodes=self.eval_episodes,
            legacy_eval=self.legacy_eval,
            teacher_mode="tree" if self.teacher_mode == "tree" else "network",
            reuse_decay=self.reuse_decay,
            seed=self.seed,
            coma=self.coma,
        )

    @property
    def advise_method(self) -> Method:
        """The advising method the target student runs (``none`` for the methods without a
        teacher)."""
        return METHODS.get(_ADVISE_METHOD[self.method])

    @property
    def uses_teacher(self) -> bool:
        """True for the methods a source teacher advises (eaa, aa)."""
        return self.advise_method.uses_teacher

    @property
    def uses_tree(self) -> bool:
        """True for the methods that need the source teacher's tree (eaa)."""
        return self.advise_method.uses_tree


def transfer_store_config(
    config: TransferConfig,
    source_env: str,
    source_overrides: Mapping[str, Any],
    *,
    source: Any | None = None,
    target: Any | None = None,
) -> dict[str, Any]:
    """The config document a transfer run stores in its manifest (and hashes into its id).

    ``source_env`` and ``source_overrides`` are the env the teacher was trained in (for
    ``continue``: the env of the source run's teacher). ``source`` and ``target`` are those envs
    already built (``envs.make``); None builds them. :func:`transfer` and the sweep both call this,
    so a sweep cell's predicted id is the id the stage builds.
    """
    if source is None:
        source = make(source_env, **source_overrides)
    if target is None:
        target = make(config.target_env, **config.target_overrides)
    shift = FeatureShift.between(source, target, source=source_env, target=config.target_env)
    settings = config.advise_config().settings(family_key(config.target_env, target))
    doc = id_document(asdict(config))
    if not config.legacy_eval:
        doc.pop("legacy_eval")  # the default, absent from the ids of runs before it existed
    doc.update(
        source_env=source_env,
        source_overrides=dict(source_overrides),
        feature_shift=shift.to_dict(),
        settings=asdict(settings),
    )
    return doc


@single_threaded()
def transfer(
    config: TransferConfig,
    store: ArtifactStore,
    *,
    teacher: str | None = None,
    tree: str | None = None,
    from_run: str | None = None,
    name: str | None = None,
    force: bool = False,
    command: list[str] | None = None,
    progress: Callable[[AdviseProgress], None] | None = None,
) -> Manifest:
    """Run the transfer of ``config`` and return the ``run`` artefact's manifest.

    ``teacher`` (and ``tree`` for eaa, or for a tree-only teacher) name the source teacher; method
    ``continue`` takes ``from_run`` instead. A finished artefact with the same id is returned as is
    unless ``force``.

    Raises
    ------
    ConfigError : a needed input is missing, or the target env's agents, actions or observation
        size differ from the source env's.
    ArtifactNotFoundError, WrongArtifactKindError, CorruptArtifactError : a bad input artefact.
    """
    started = time.perf_counter()
    plan_kw: dict[str, Any] = {}
    source_run: Manifest | None = None
    if config.method == "continue":
        if from_run is None:
            raise ConfigError(
                "method 'continue' needs the source student: pass --from-run RUN (an `eaa "
                "advise --method eaa` run in the source env)"
            )
        if teacher is not None or tree is not None:
            raise ConfigError(
                "method 'continue' takes --from-run only (the run names its teacher and tree)"
            )
        source_run = store.resolve(from_run, kind="run")
        info = json.loads(store.file(source_run, STUDENT_INFO_FILE).read_text())
        source_method = info.get("method")
        if (
            source_method not in METHODS
            or not METHODS.get(source_method).uses_memory
            or not info.get("tree")
        ):
            raise ConfigError(
                f"run {source_run.id} is a {info.get('method')!r} run; --from-run needs an EAA "
                f"run (it continues with its internal models)"
            )
        teacher, tree = info["teacher"], info["tree"]
        models_doc = json.loads(store.file(source_run, MODEL_FILE).read_text())
        plan_kw.update(
            init_policy=torch.load(
                store.file(source_run, STUDENT_FILE), weights_only=True, map_location="cpu"
            ),
            init_models=[InternalModel.from_dict(m) for m in models_doc["models"]],
            init_episodes=int(source_run.metrics["episodes"]),
            method=_CONTINUE,
            distrust_until=config.explore_episodes if config.reflect else 0,
        )
    elif from_run is not None:
        raise ConfigError(f"--from-run is for method 'continue'; got method {config.method!r}")
    if teacher is None:
        raise ConfigError(f"method {config.method!r} needs the source teacher; pass --teacher")
    if config.method == "scratch" and tree is not None:
        raise ConfigError("method 'scratch' uses no tree; drop --tree")
    loaded = load_teacher(store, teacher)
    loaded_tree = load_tree(store, tree) if tree is not None else None
    advise_config = config.advise_config()
    if config.method != "continue":
        check_inputs(advise_config, loaded, loaded_tree)
    if config.teacher_mode == "tree" and config.method == "aa" and loaded_tree is None:
        raise ConfigError("teacher_mode 'tree' needs a tree; pass --tree")
    source_env = loaded.make_env()
    target_env = make(config.target_env, **config.target_overrides)
    check_compatible(source_env, target_env, source=loaded.env_id, target=config.target_env)
    if spec(config.target_env).family != spec(loaded.env_id).family:
        raise ConfigError(
            f"target env {config.target_env} is not of the teacher's env family "
            f"({spec(loaded.env_id).family}); pick a variant of {loaded.env_id}"
        )
    shift = FeatureShift.between(
        source_env, target_env, source=loaded.env_id, target=config.target_env
    )
    reflects = (config.uses_teacher and not config.always_accept) or config.reflect
    if config.method in ("nn-transfer", "nn-pretrain"):
        if not hasattr(loaded.learner, "policy_state_dict"):
            raise ConfigError(
                f"--method {config.method} starts the student from the teacher's network, but "
                f"teacher {loaded.manifest.id} is an imported policy "
                f"({type(loaded.learner).__name__}) with no weights of an eaa learner; pick "
                "another method or a teacher trained with `eaa train-teacher`"
            )
        plan_kw["init_policy"] = loaded.learner.policy_state_dict()
    plan = RunPlan(
        stage="transfer",
        env_id=config.target_env,
        env_overrides=dict(config.target_overrides),
        shift=shift if reflects else None,
        reflect_reuse=reflects and config.reflect_reuse,
        train=config.method != "nn-transfer",
        **plan_kw,
    )
    family = family_key(config.target_env, target_env)
    settings = advise_config.settings(family)
    inputs = (
        [source_run.id]
        if source_run is not None
        else [loaded.manifest.id] + ([loaded_tree.manifest.id] if loaded_tree else [])
    )
    doc = transfer_store_config(
        config, loaded.env_id, loaded.env_overrides, source=source_env, target=target_env
    )
    with store.build(
        kind="run",
        stage="transfer",
        config=doc,
        inputs=inputs,
        seed=config.seed,
        command=command or [],
        name=name,
        force=force,
    ) as build:
        if build.reused:
            logger.info("run %s already built; reusing it", build.id)
        else:
            build.metrics = run_student(
                advise_config,
                settings,
                loaded,
                loaded_tree,
                target_env,
                build,
                store,
                progress,
                plan,
            )
            build.metrics["transfer_method"] = config.method
            build.wall_time_s = time.perf_counter() - started
    return store.finish(build, name)
