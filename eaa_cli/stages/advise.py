"""Stage ``advise``: train a student with a teacher that advises (EAA, AA) or without (none).

Reads: a ``teacher`` artefact and (for EAA, or a tree-only teacher) a ``tree`` artefact distilled
from it, and for method ``ltt`` an ``ltt`` artefact (the Learn to Teach policy trained for that
teacher, ``stages.train_ltt``); all are hash-checked by the store before they are loaded. Writes
(kind ``run``, inputs ``[teacher id, tree id]``, with the ltt id last for method ``ltt``):

- ``curves.json``: one point per evaluation (training episode, deployed and policy greedy eval
  returns, the legacy-protocol return with ``legacy_eval``, mean training return since the last
  point, budget left, internal model size per agent, cumulative advice / explanation / reuse
  counts), plus per-training-episode arrays (return, length, budget left, advice, explanations,
  reuse);
- ``student.pt`` (the final student's actor and critic state dicts) and ``student.json``;
- ``internal_model.json``: the student's internal model per agent (``trees.memory``);
- ``teacher.json``: the teacher's description (env, agents, feature and action names), copied;
- ``events.mcap``: every ``/advice``, ``/explanation``, ``/reuse``, ``/episode`` and ``/eval`` event
  (DESIGN.md §4), at a logical clock = env steps done, flushed at every episode end.

Semantics are DESIGN.md §5 (see :mod:`eaa_cli.advising.student`); defaults are the paper's, and the
original's quirks are ``legacy_*`` switches. The student learns with its env's learner (USAR: COMA,
one update per episode; Pacman: PPO, one update per 5,000 steps). Budgets, thresholds, the
alternative period and episodes default to the env family's row of :mod:`eaa_cli.defaults`
(spec/usar_original.md §3.4, spec/pacman_hfo_original.md §1.8; e.g. 4-room budget 10,000,
thresholds importance 1.5 / mistake 3, alternative every 4th call, 5,000 episodes). Evaluation
runs every ``episodes // 200`` training
episodes (so a curve has 201 points) with 20 greedy episodes on fixed starts (the same starts at
every point and for every method with one seed). A tree must come from the same env as the
teacher; a tree distilled from another teacher is refused unless ``allow_foreign_tree``.
"""

from __future__ import annotations

import json
import logging
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import torch

from eaa_cli.advising.evaluation import (
    can_play_team_games,
    play_eval_point,
    run_eval_episode,
    teacher_eval_results,
)
from eaa_cli.advising.heuristics import HEURISTICS, Heuristic, HeuristicConfig, make_heuristic
from eaa_cli.advising.ltt import SESSION_SEED_BASE, LttHeuristic
from eaa_cli.advising.reflection import FeatureShift, Reflection
from eaa_cli.advising.reuse import REUSE_VARIANTS, ReuseMemory, default_reuse_config
from eaa_cli.advising.student import (
    METHODS,
    Method,
    Student,
    StudentConfig,
    run_training_episode,
)
from eaa_cli.advising.teacher import Teacher
from eaa_cli.defaults import family_defaults, family_key
from eaa_cli.envs import make, make_vec, spec
from eaa_cli.errors import ConfigError, is_int
from eaa_cli.events import Episode, Eval, EventWriter, WriterLog
from eaa_cli.learners.coma import ComaConfig, ComaLearner, id_document
from eaa_cli.learners.policy import source_means
from eaa_cli.learners.ppo import PPOConfig
from eaa_cli.learners.sarsa import SarsaConfig
from eaa_cli.seeding import child_seed, make_rng, single_threaded
from eaa_cli.stages.distill import LoadedTree, load_tree
from eaa_cli.stages.ltt_teachers import LoadedLtt, load_ltt
from eaa_cli.stages.teachers import (
    INFO_FILE,
    LoadedTeacher,
    default_learner,
    learner_from_info,
    learner_info,
    load_teacher,
    make_learner,
)
from eaa_cli.store import ArtifactStore, Manifest
from eaa_cli.trees.memory import InternalModel

__all__ = [
    "AdviseConfig",
    "AdviseSettings",
    "AdviseProgress",
    "RunPlan",
    "advise",
    "check_inputs",
    "run_student",
    "area_under_curve",
    "LoadedRun",
    "load_run",
    "ADVISED_LEARNERS",
    "ADVISED_COMA",
    "TRANSFER_COMA",
    "CURVES_FILE",
    "MODEL_FILE",
    "EVENTS_FILE",
]

logger = logging.getLogger(__name__)

CURVES_FILE = "curves.json"
MODEL_FILE = "internal_model.json"
EVENTS_FILE = "events.mcap"
STUDENT_FILE = "student.pt"
STUDENT_INFO_FILE = "student.json"

ADVISED_LEARNERS: tuple[str, ...] = ("coma", "ppo", "sarsa")
"""The student learners the advised step drives."""


def student_learner_config(config: Any, learner: str) -> ComaConfig | PPOConfig | SarsaConfig:
    """The hyperparameters of student learner ``learner`` in a config with ``coma``, ``ppo`` and
    ``sarsa`` fields (:class:`AdviseConfig`, ``LttConfig``)."""
    configs: dict[str, ComaConfig | PPOConfig | SarsaConfig] = {
        "coma": config.coma,
        "ppo": config.ppo,
        "sarsa": config.sarsa,
    }
    return configs[learner]


def drop_other_learners(doc: dict[str, Any], learner: str) -> dict[str, Any]:
    """``doc`` (a config's ``asdict``) without the other learners' hyperparameters, as stored in
    a manifest: adding a learner leaves the other learners' artefact ids alone."""
    for other in ADVISED_LEARNERS:
        if other != learner:
            doc.pop(other)
    return id_document(doc)


ADVISED_PPO = PPOConfig(n_envs=1, rollout_fragment_length=5000, train_on="executed-behaviour")
"""An advised PPO student (Pacman): the original's values (one game, an update every 5,000
steps), trained on its executed actions with the behaviour policy's log-probs
(``learners.ppo`` notes, 4)."""

ADVISED_COMA = ComaConfig(guided_imitation=1.0, guided_advantage="nonnegative", advice_replay=1000)
"""An advised COMA student (USAR): the original's hyperparameters, on its guided steps (advised
or reused actions) a non-negative advantage plus an imitation term of weight 1
(``learners.coma``'s ``guided_*`` fields), and advice replay of the last 1,000 advised episodes
(``advice_replay``: the advice keeps training the network after the budget is spent).
With the original update the critic over-rates the overridden action, the advised action's
counterfactual advantage is mostly negative and the student's own network learns *against* the
advice (docs/learning-from-advice.md); ``ComaConfig()`` restores it."""

TRANSFER_COMA = ComaConfig(guided_imitation=1.0, guided_imitation_until="greedy")
"""A COMA student advised by a teacher of another env (``eaa transfer``): guided steps keep their
signed counterfactual advantage, and the imitation term stops where the network's greedy action
already is the guided one. The source teacher's paths can be wrong in the target: there the
critic's negative advantage is evidence, not bias, and a student that keeps imitating them learns
the target's own skills (digging) more slowly (docs/learning-from-advice.md). For the same reason
it replays no advice (``advice_replay`` 0): measured on Fig. 6's tree-only panel, replay lowers
the early return of every heuristic by 0.6-1.8 and the AUC of three of four."""

_CURVE_POINTS = 200  # eval_every default = episodes // 200, so a curve has >= 200 points


@dataclass(frozen=True, kw_only=True)
class AdviseConfig:
    """Everything that determines an advised run besides its inputs (and so its artefact id)."""

    heuristic: str = "mistake"
    """advising heuristic: early, alternative, importance or mistake (paper §IV)"""
    method: str = "eaa"
    """eaa (advice + explanations + internal model), aa (advice only), none (no teacher), the
    memory-based qchange / decay-reuse / reuse-budget, random, or ltt (Learn to Teach: advice
    when a learned policy says so; the LtT teacher is an input)"""
    episodes: int | None = None
    """training episodes; None = the env family's (:mod:`eaa_cli.defaults`)"""
    budget: int | None = None
    """advised (agent, step) pairs in training; None = the env family's (:mod:`eaa_cli.defaults`)"""
    threshold: float | None = None
    """importance threshold for importance / mistake; None = the env family's (spec §3.4)"""
    alternative_every: int | None = None
    """alternative heuristic period k; None = the env family's (USAR 4, Pacman 5)"""
    reuse_decay: float = 1.0
    """reuse decay γ (paper Alg. 1); 1.0 = never decay"""
    reuse_decay_per: Literal["episode", "follow"] = "episode"
    """what γ counts: training episodes (paper Alg. 1) or each agent's internal-model follows
    (the original HFO code, γ = 0.997)"""
    eval_every: int | None = None
    """training episodes between evaluations; None = max(1, episodes // 200)"""
    eval_episodes: int = 20
    """greedy episodes per evaluation point and curve"""
    teacher_mode: Literal["network", "tree"] = "network"
    """network: the teacher network advises, I(s) from its logits; tree: the tree advises, I(s)
    from the student's own logits (the original's 3-dt)"""
    allow_foreign_tree: bool = False
    """accept a tree distilled from another teacher (same env and sizes)"""
    legacy_ask_only_before_first_tree: bool = False
    """consult the teacher only until the first internal model exists (shipped EAA.py, spec §5.7)"""
    legacy_rebuild_every: int | None = None
    """store explanations only every N episodes while budget remains (original: 1000, §5.4)"""
    legacy_shared_alternative_counter: bool = False
    """one alternative counter shared by both agents (original; starves the medic, §3.3)"""
    legacy_eval: bool = False
    """also evaluate with the original's mixed protocol (free advice, sampled actions, §9.3)"""
    legacy_teacher_epsilon: bool = False
    """the teacher network samples at the student's ε (original, §9.5)"""
    reuse_variant: Literal["eaa", "zhu"] = "eaa"
    """memory-based methods (qchange, decay-reuse, reuse-budget): the EAA code's rules and
    parameters, or Zhu et al.'s own (``advising.reuse``; zhu's Q-change is not available)"""
    seed: int = 0
    """the one seed every random draw derives from"""
    coma: ComaConfig = ADVISED_COMA
    """the student's COMA hyperparameters (USAR; :data:`ADVISED_COMA`)"""
    ppo: PPOConfig = ADVISED_PPO
    """the student's PPO hyperparameters (Pacman; :data:`ADVISED_PPO`)"""
    sarsa: SarsaConfig = field(default_factory=SarsaConfig)
    """the student's SARSA hyperparameters (HFO; the original's values)"""

    def __post_init__(self) -> None:
        HEURISTICS.get(self.heuristic)  # UnknownNameError with "did you mean"
        METHODS.get(self.method)
        for name in ("episodes", "eval_every", "alternative_every"):
            value = getattr(self, name)
            if value is not None and (not is_int(value) or value < 1):
                raise ConfigError(f"'{name}' must be an int >= 1; got {value!r}.")
        if not is_int(self.eval_episodes) or self.eval_episodes < 1:
            raise ConfigError(f"'eval_episodes' must be an int >= 1; got {self.eval_episodes!r}.")
        if self.budget is not None and (not is_int(self.budget) or self.budget < 0):
            raise ConfigError(f"'budget' must be an int >= 0; got {self.budget!r}.")
        if self.teacher_mode not in ("network", "tree"):
            raise ConfigError(
                f"'teacher_mode' must be one of network, tree; got {self.teacher_mode!r}."
            )
        if not is_int(self.seed) or self.seed < 0:
            raise ConfigError(f"'seed' must be an int >= 0; got {self.seed!r}.")
        if self.ppo.n_envs != 1:
            raise ConfigError(
                f"an advised PPO student plays one game; 'ppo.n_envs' must be 1 (with "
                f"rollout_fragment_length = train_batch_size); got {self.ppo.n_envs}."
            )
        if self.legacy_eval and self.method == "none":
            raise ConfigError("'legacy_eval' needs a teacher; got method 'none'.")
        if self.reuse_variant not in REUSE_VARIANTS:
            raise ConfigError(
                f"'reuse_variant' must be one of {', '.join(REUSE_VARIANTS)}; "
                f"got {self.reuse_variant!r}."
            )
        if self.reuse_variant == "zhu" and self.method == "qchange":
            raise ConfigError(
                "Zhu's Q-change needs a per-step TD update, which COMA and PPO do not make; use "
                "--reuse-variant eaa (the EAA code's logit rule) with method qchange"
            )
        method = METHODS.get(self.method)
        learned = method.learned_teacher
        if (method.reuse_rule or method.random_actions or learned) and (
            self.legacy_eval or self.teacher_mode != "network"
        ):
            raise ConfigError(
                f"method {self.method!r} takes the teacher network's action and the clean "
                f"evaluation; drop --legacy-eval / --teacher-mode tree"
            )
        if learned and self.seed >= SESSION_SEED_BASE:
            raise ConfigError(
                f"'seed' must be an int < 2**31 for method 'ltt' (larger seeds are its training "
                f"sessions'); got {self.seed!r}."
            )
        # the sub-configs validate the rest
        self.heuristic_config()
        self.student_config()

    def to_dict(self, family: str, learner: str) -> dict[str, Any]:
        """The config as stored in a run's manifest: per-family defaults resolved, and only the
        student's own learner's hyperparameters (``learner`` = ``"coma"`` or ``"ppo"``)."""
        doc = drop_other_learners(asdict(self), learner)
        doc["alternative_every"] = self.heuristic_config(family).alternative_every
        method = METHODS.get(self.method)
        if method.reuse_rule is None:
            doc.pop("reuse_variant")  # only memory-based runs have one (older ids unchanged)
        if self.reuse_decay_per == "episode":
            doc.pop("reuse_decay_per")  # the default, absent from older ids
        if method.reuse_rule is not None or method.random_actions or method.learned_teacher:
            doc["heuristic"] = None  # these ask (or act) by their own rule, not a heuristic
        return doc

    def heuristic_config(self, family: str = "4room") -> HeuristicConfig:
        """The heuristic's parameters for an env family."""
        defaults = family_defaults(family)
        threshold = self.threshold
        if threshold is None:
            threshold = defaults.threshold(self.heuristic)
        every = self.alternative_every
        return HeuristicConfig(
            threshold=threshold,
            alternative_every=defaults.alternative_every if every is None else every,
            legacy_shared_alternative_counter=self.legacy_shared_alternative_counter,
        )

    def student_config(self) -> StudentConfig:
        """The student's per-step switches."""
        return StudentConfig(
            reuse_decay=self.reuse_decay,
            reuse_decay_per=self.reuse_decay_per,
            legacy_ask_only_before_first_tree=self.legacy_ask_only_before_first_tree,
            legacy_rebuild_every=self.legacy_rebuild_every,
            legacy_teacher_epsilon=self.legacy_teacher_epsilon,
        )

    def settings(self, family: str) -> AdviseSettings:
        """The concrete numbers for an env family (``"4room"``, ``"14room"``, ``"pacman"``)."""
        defaults = family_defaults(family)
        episodes = self.episodes or defaults.episodes
        return AdviseSettings(
            family=family,
            episodes=episodes,
            budget=defaults.budget if self.budget is None else int(self.budget),
            threshold=self.heuristic_config(family).threshold,
            eval_every=self.eval_every or max(1, episodes // _CURVE_POINTS),
        )


@dataclass(frozen=True)
class AdviseSettings:
    """The per-env numbers an :class:`AdviseConfig` resolves to (they enter the artefact id)."""

    family: str
    episodes: int
    budget: int
    threshold: float | None
    eval_every: int

    @property
    def eval_points(self) -> list[int]:
        """Training-episode counts at which the student is evaluated (0, every k, and the end)."""
        return list(range(0, self.episodes, self.eval_every)) + [self.episodes]


@dataclass(frozen=True)
class AdviseProgress:
    """What the run reports after each training episode (the CLI draws its bar from it)."""

    episode: int
    n_episodes: int
    recent_return: float
    """mean training return of the last 100 episodes"""
    budget_left: int
    internal_model_size: int
    """internal model nodes summed over agents"""
    eval_return: float | None
    """deployed eval return, when this episode was an evaluation point"""


@dataclass(frozen=True)
class RunPlan:
    """How a run departs from a plain advised run in the teacher's env (used by ``transfer``).

    The default plan is the ``advise`` stage itself.
    """

    stage: str = "advise"
    """stage name recorded in the event log's metadata"""
    env_id: str | None = None
    """env the student trains and is evaluated in; None = the teacher's"""
    env_overrides: dict[str, Any] = field(default_factory=dict)
    """config overrides of ``env_id``"""
    method: Method | None = None
    """the advising method; None = ``config.method``"""
    shift: FeatureShift | None = None
    """reflect with this source → target feature shift; None = accept all advice"""
    init_policy: dict[str, Any] | None = None
    """student weights to start from (``policy_state_dict`` form); None = fresh"""
    init_models: list[InternalModel] | None = None
    """internal models to start from (one per agent); None = empty"""
    init_episodes: int = 0
    """training episodes the student has already done (COMA: where its ε schedule resumes)"""
    train: bool = True
    """False: play no training episode and make no update; evaluate the starting student at
    every evaluation point"""
    reflect_reuse: bool = False
    """reflection also covers the internal model's branches (``Student.reflect_reuse``)"""
    distrust_until: int = 0
    """training episodes in which internal-model branches that reflection rejects are replaced
    by a uniform random action (EAA Explore)"""


def check_inputs(config: AdviseConfig, teacher: LoadedTeacher, tree: LoadedTree | None) -> None:
    """Refuse a teacher and tree that cannot advise together under ``config``, before any work.

    Used by ``advise`` and ``transfer`` once their inputs are loaded.

    Raises
    ------
    ConfigError : the method needs a tree and none is given; the tree was distilled on another env,
        has other dimensions than the teacher, or comes from another teacher (unless
        ``config.allow_foreign_tree``).
    """
    method = METHODS.get(config.method)
    if tree is None:
        if method.uses_tree:
            raise ConfigError(
                f"method '{config.method}' needs a tree; pass --tree (distill one with "
                f"`eaa distill --teacher {teacher.manifest.id}`)"
            )
        if config.teacher_mode == "tree" and method.uses_teacher:
            raise ConfigError("teacher_mode 'tree' needs a tree; pass --tree")
        return
    t_id, tr_id = teacher.manifest.id, tree.manifest.id
    if tree.env_id != teacher.env_id or tree.env_overrides != teacher.env_overrides:
        raise ConfigError(
            f"tree {tr_id} was distilled on env {tree.env_id} but teacher {t_id} acts in "
            f"{teacher.env_id}; pass a tree of this env (`eaa distill --teacher {t_id}`)"
        )
    sizes = (tree.policy.obs_dim, tree.policy.n_actions, tree.policy.n_agents)
    want = (teacher.learner.obs_dim, teacher.learner.n_actions, teacher.learner.n_agents)
    if sizes != want:
        raise ConfigError(
            f"tree {tr_id} reads (obs, actions, agents) {sizes} but teacher {t_id} has {want}; "
            f"pass a tree distilled from this teacher"
        )
    if tree.teacher_id != t_id and not config.allow_foreign_tree:
        raise ConfigError(
            f"tree {tr_id} was distilled from teacher {tree.teacher_id}, not from {t_id}; pass "
            f"that teacher, a tree of this one, or --allow-foreign-tree"
        )


@single_threaded()
def advise(
    config: AdviseConfig,
    teacher: str,
    tree: str | None,
    store: ArtifactStore,
    *,
    ltt: str | None = None,
    name: str | None = None,
    force: bool = False,
    command: list[str] | None = None,
    progress: Callable[[AdviseProgress], None] | None = None,
) -> Manifest:
    """Run the advised training of ``config`` and return the ``run`` artefact's manifest.

    ``teacher`` and ``tree`` are ids, prefixes or aliases (``tree`` may be None for ``aa`` with the
    network teacher and for ``none``). Method ``ltt`` needs ``ltt``, a Learn to Teach teacher
    trained for ``teacher`` (``stages.train_ltt.train_ltt``); it is the run's last input. A finished
    artefact with the same id is returned as is unless ``force``.

    Raises
    ------
    ArtifactNotFoundError, WrongArtifactKindError : an input is unknown or of the wrong kind.
    CorruptArtifactError : an input's payloads do not match its manifest.
    ConfigError : the tree does not belong to the teacher's env or teacher, or is missing; the
        LtT teacher is missing, was trained for another teacher, or is given to another method.

    Examples
    --------
    >>> from eaa_cli.stages.advise import AdviseConfig, advise               # doctest: +SKIP
    >>> m = advise(AdviseConfig(heuristic="mistake"), "teacher-4room", "tree-4room",
    ...            ArtifactStore("artifacts"))
    >>> m.metrics["budget_exhaustion_episode"], m.metrics["auc_deployed"]   # doctest: +SKIP
    """
    started = time.perf_counter()
    loaded = load_teacher(store, teacher)
    loaded_tree = load_tree(store, tree) if tree is not None else None
    check_inputs(config, loaded, loaded_tree)
    loaded_ltt = _load_ltt_input(config, loaded, ltt, store)
    if default_learner(loaded.env_id) not in ADVISED_LEARNERS:
        raise ConfigError(
            f"advising a {default_learner(loaded.env_id)} student ({loaded.env_id}) is not built "
            f"yet; advise USAR (COMA) or Pacman (PPO) students"
        )
    env = loaded.make_env()
    family = family_key(loaded.env_id, env)
    settings = config.settings(family)
    student_learner = default_learner(loaded.env_id)
    inputs = [loaded.manifest.id] + ([loaded_tree.manifest.id] if loaded_tree else [])
    if loaded_ltt is not None:
        inputs.append(loaded_ltt.manifest.id)
    with store.build(
        kind="run",
        stage="advise",
        config={
            **config.to_dict(family, student_learner),
            "env": loaded.env_id,
            "settings": asdict(settings),
        },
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
                config, settings, loaded, loaded_tree, env, build, store, progress, ltt=loaded_ltt
            )
            build.wall_time_s = time.perf_counter() - started
    return store.finish(build, name)


def _load_ltt_input(
    config: AdviseConfig, teacher: LoadedTeacher, ltt: str | None, store: ArtifactStore
) -> LoadedLtt | None:
    """The LtT teacher of a method-``ltt`` run (None for the other methods), checked."""
    t_id = teacher.manifest.id
    if not METHODS.get(config.method).learned_teacher:
        if ltt is not None:
            raise ConfigError(
                f"--ltt applies to --method ltt only; drop it or pass --method ltt (got method "
                f"{config.method!r})"
            )
        return None
    if ltt is None:
        raise ConfigError(
            f"method 'ltt' needs a Learn to Teach teacher; pass --ltt (train one with "
            f"`eaa train-ltt --teacher {t_id}`)"
        )
    loaded = load_ltt(store, ltt)
    if loaded.teacher_id != t_id:
        raise ConfigError(
            f"LtT teacher {loaded.manifest.id} was trained for teacher {loaded.teacher_id} "
            f"({loaded.env_id}), not for {t_id} ({teacher.env_id}); pass an LtT teacher of this "
            f"one (`eaa train-ltt --teacher {t_id}`)"
        )
    return loaded


def _eval_event(
    episode: int,
    mode: Literal["policy", "deployed", "legacy"],
    results: list[tuple[float, int]],
) -> Eval:
    returns = [r for r, _ in results]
    return Eval(
        episode=episode,
        n_episodes=len(results),
        mean_return=float(np.mean(returns)),
        std_return=float(np.std(returns)),
        mean_length=float(np.mean([n for _, n in results])),
        mode=mode,
        returns=returns,
    )


def run_student(
    config: AdviseConfig,
    settings: AdviseSettings,
    loaded: LoadedTeacher,
    loaded_tree: LoadedTree | None,
    env: Any,
    build: Any,
    store: ArtifactStore,
    progress: Callable[[AdviseProgress], None] | None,
    plan: RunPlan | None = None,
    ltt: LoadedLtt | None = None,
) -> dict[str, Any]:
    """Train one advised student and write a run artefact's payloads; return its metrics.

    The loop of ``advise`` and ``transfer``: a fresh (or ``plan.init_policy``) student of the
    teacher env's learner trains for ``settings.episodes`` episodes, advised by the teacher
    (network and/or ``loaded_tree``) under ``config``'s method, heuristic and budget, and is
    evaluated greedily at ``settings.eval_points``. ``plan`` says how a transfer run departs from
    a plain advised run (target env, reflection, starting weights and models); ``ltt`` is the
    learned teacher of method ``ltt``.

    Parameters
    ----------
    env : the env the student trains in (``loaded.make_env()`` or the transfer target)
    build : the open ``store.build(...)`` the payloads are written into (``build.dir``)

    Returns
    -------
    The run's metrics (returns, AUCs, budget left and exhaustion, advice, reuse and model sizes).
    """
    plan = plan or RunPlan()
    method = plan.method or METHODS.get(config.method)
    env_id = plan.env_id or loaded.env_id
    env_overrides = plan.env_overrides if plan.env_id else loaded.env_overrides
    eval_env = make(env_id, **env_overrides)
    agents = tuple(env.possible_agents)
    n_agents = len(agents)
    policy = loaded_tree.policy if loaded_tree is not None else None
    tree_id = loaded_tree.manifest.id if loaded_tree is not None else ""
    learner_config = student_learner_config(config, default_learner(loaded.env_id))
    learner = make_learner(env, learner_config, child_seed(config.seed, "student"))
    if plan.init_policy is not None:
        learner.load_policy_state_dict(plan.init_policy)
    if plan.init_episodes and hasattr(learner, "resume_schedule"):
        learner.resume_schedule(plan.init_episodes)
    per_episode_update = learner_config is config.coma
    teacher: Teacher | None = None
    learned: LttHeuristic | None = None  # method ltt: the learned teacher policy (θ̄)
    heuristic: Heuristic
    if method.uses_teacher:
        if ltt is not None:
            learned = heuristic = ltt.heuristic(settings.budget)
        else:
            heuristic = make_heuristic(
                # memory-based methods ask by their own coin; the teacher then always advises
                "early" if method.reuse_rule else config.heuristic,
                config.heuristic_config(settings.family),
                n_agents=n_agents,
            )
        teacher = Teacher(
            network=loaded.learner if config.teacher_mode == "network" else None,
            tree=policy,
            heuristic=heuristic,
            budget=settings.budget,
            explain=method.uses_memory,
            budget_per_agent=family_defaults(settings.family).budget_per_agent,
            n_agents=n_agents,
        )
    student = Student(
        learner=learner,
        agents=agents,
        method=method,
        n_features=policy.n_features if policy is not None else env.obs_dim,
        n_actions=env.n_actions,
        input_mode=policy.input_mode if policy is not None else "obs",
        config=config.student_config(),
        tree_id=tree_id,
        reflection=None if plan.shift is None else Reflection(plan.shift, env),
        reflect_reuse=plan.reflect_reuse,
        distrust_until=plan.distrust_until,
        reuse=None
        if method.reuse_rule is None
        else ReuseMemory(
            default_reuse_config(settings.family, method.reuse_rule, variant=config.reuse_variant),
            n_agents=n_agents,
        ),
    )
    if plan.init_models is not None:
        student.models = list(plan.init_models)
        student.model_built = True
    eval_seeds = [child_seed(config.seed, "eval", k) for k in range(config.eval_episodes)]
    # single-agent students of envs with a vectorised core play the eval episodes together
    eval_vec = (
        make_vec(env_id, len(eval_seeds), **env_overrides)
        if spec(env_id).vector_entry_point is not None
        and hasattr(learner, "policy_rows")
        and method.reuse_rule is None
        else None
    )
    # multi-agent students with a batched actor (COMA, SARSA) step both curves' games together, on
    # one env per game
    team_envs = (
        [make(env_id, **env_overrides) for _ in range(2 * len(eval_seeds))]
        if eval_vec is None and can_play_team_games(student)
        else None
    )
    eval_points = set(settings.eval_points)
    out = build.dir
    metadata = {
        "stage": plan.stage,
        "id": build.id,
        "seed": str(config.seed),
        "env": env_id,
        "agents": ",".join(agents),
        "method": config.method,
        "heuristic": config.heuristic,
        "teacher": loaded.manifest.id,
        "tree": tree_id,
    }
    curve: list[dict[str, Any]] = []
    training: dict[str, list[Any]] = {
        k: []
        for k in ("return", "length", "budget_left", "n_advice", "n_explanations", "n_reuse")
        + (("n_reject",) if plan.shift is not None else ())
    }
    budget_left = teacher.budget if teacher is not None else 0
    exhausted_at: int | None = None
    clock = 0
    recent: deque[float] = deque(maxlen=100)
    since_eval: list[float] = []
    by_source: dict[str, float] = {}  # the updates' per-source sums since the last evaluation
    by_replay: dict[str, float] = {}  # the same for the replayed advice (advice_replay)

    with EventWriter(out / EVENTS_FILE, metadata=metadata) as writer:
        log = WriterLog(writer)

        def add_eval(episode: int) -> float:
            # --- clean greedy evaluation: no teacher, no budget; the deployed student follows its
            # internal model as its next training episode would (γ^episode, the reuse decay)
            follow = student.follow_probabilities(episode) if method.uses_memory else None
            # without an internal model the deployed student is its policy
            policy_res, deployed_res = play_eval_point(
                student,
                eval_env,
                eval_seeds,
                with_deployed=method.deploys_memory,
                vec=eval_vec,
                team_envs=team_envs,
                follow=follow,
            )
            writer.write(_eval_event(episode, "deployed", deployed_res), clock=clock)
            writer.write(_eval_event(episode, "policy", policy_res), clock=clock)
            point: dict[str, Any] = {
                "episode": episode,
                "deployed_return": float(np.mean([r for r, _ in deployed_res])),
                "policy_return": float(np.mean([r for r, _ in policy_res])),
            }
            if config.legacy_eval:
                rng = make_rng(config.seed, "legacy-eval", episode)
                legacy_res = []
                for s in eval_seeds:
                    res = run_eval_episode(
                        eval_env,
                        student,
                        seed=s,
                        deployed=True,
                        teacher=teacher,
                        rng=rng,
                        follow=follow,
                    )
                    legacy_res.append((res.episode_return, res.length))
                writer.write(_eval_event(episode, "legacy", legacy_res), clock=clock)
                point["legacy_return"] = float(np.mean([r for r, _ in legacy_res]))
            point.update(
                training_return=float(np.mean(since_eval)) if since_eval else None,
                budget_left=budget_left,
                internal_model_size=dict(zip(agents, student.model_sizes, strict=True)),
                n_advice=sum(student.n_advice),
                n_explanations=sum(student.n_explanations),
                n_reuse=sum(student.n_reuse),
            )
            if by_source:  # how own, advised and reused steps entered the updates of the window
                point["learning"] = source_means(by_source)
                by_source.clear()
            if by_replay.get("replay/rows"):  # ComaConfig.advice_replay's imitation of the window
                rows = by_replay["replay/rows"]
                point.setdefault("learning", {})["replay"] = {
                    "rows": rows,
                    "agree": by_replay["replay/agree"] / rows,
                }
            by_replay.clear()
            if plan.shift is not None:
                point["n_reject"] = sum(student.n_reject)
            if student.reuse is not None:
                point["memory_entries"] = [student.reuse.n_entries(i) for i in range(n_agents)]
            curve.append(point)
            since_eval.clear()
            writer.flush()
            if learned is not None:  # ρ: the learned teacher sees the latest evaluation
                learned.observe_eval(point["deployed_return"])
            deployed_return: float = point["deployed_return"]
            return deployed_return

        add_eval(0)
        if not plan.train:  # the starting student, evaluated at every point; nothing trains
            for point in settings.eval_points[1:]:
                add_eval(point)
        for j in range(settings.episodes if plan.train else 0):
            # --- one advised training episode (COMA: then one update on its executed actions;
            # PPO updates inside the episode whenever its rollout buffer is full)
            epsilon = None
            if per_episode_update:  # COMA
                assert isinstance(learner, ComaLearner)
                epsilon = learner.begin_training_episode()
            if learned is not None:  # τ: the learned teacher sees the episode count
                learned.start_episode(j)
            res = run_training_episode(
                env,
                student,
                teacher,
                episode_idx=j,
                seed=child_seed(config.seed, "train-env", j),
                rng=make_rng(config.seed, "train-act", j),
                heuristic=method.name if (method.reuse_rule or learned) else config.heuristic,
                log=log,
                clock=clock,
            )
            stats = learner.update(res.batch) if per_episode_update else res.stats
            for key in [k for k in stats if k.startswith("src/")]:
                by_source[key] = by_source.get(key, 0.0) + stats.pop(key)
            for key in [k for k in stats if k.startswith("replay/")]:
                by_replay[key] = by_replay.get(key, 0.0) + stats.pop(key)
            if teacher is not None:
                budget_left = teacher.budget
                if budget_left == 0 and exhausted_at is None and settings.budget > 0:
                    exhausted_at = j + 1
            student.end_training_episode(j, budget_left)
            clock += res.length
            sizes = student.model_sizes
            writer.write(
                Episode(
                    episode=j,
                    episode_return=res.episode_return,
                    length=res.length,
                    epsilon=None if epsilon is None else float(epsilon),
                    budget_left=budget_left if teacher is not None else None,
                    internal_model_size=sum(sizes) if method.uses_memory else None,
                    terminated=res.terminated,
                    extra={
                        **{k: float(v) for k, v in sorted(stats.items())},
                        "n_advice": float(res.n_advice),
                        "n_explanations": float(res.n_explanations),
                        "n_reuse": float(res.n_reuse),
                        **({"n_reject": float(res.n_reject)} if plan.shift is not None else {}),
                    },
                ),
                clock=clock,
            )
            for key, value in (
                ("return", res.episode_return),
                ("length", res.length),
                ("budget_left", budget_left),
                ("n_advice", res.n_advice),
                ("n_explanations", res.n_explanations),
                ("n_reuse", res.n_reuse),
                ("n_reject", res.n_reject),
            ):
                if key in training:
                    training[key].append(value)
            recent.append(res.episode_return)
            since_eval.append(res.episode_return)
            eval_return = add_eval(j + 1) if (j + 1) in eval_points else None
            writer.end_episode()  # a chunk every DEFAULT_FLUSH_EVERY episodes and at each eval
            if progress is not None:
                progress(
                    AdviseProgress(
                        episode=j + 1,
                        n_episodes=settings.episodes,
                        recent_return=float(np.mean(recent)),
                        budget_left=budget_left,
                        internal_model_size=sum(sizes),
                        eval_return=eval_return,
                    )
                )

    # --- the rest of the artefact
    torch.save(learner.policy_state_dict(), out / STUDENT_FILE)
    student_info = {
        "env": env_id,
        "env_overrides": env_overrides,
        **learner_info(learner, env),
        "teacher": loaded.manifest.id,
        "tree": tree_id or None,
        "method": method.name,
        "heuristic": config.heuristic,
    }
    if method.uses_memory:  # how the deployed student follows its internal model from now on
        student_info["follow"] = student.follow_probabilities(
            settings.episodes if plan.train else 0
        )
    (out / STUDENT_INFO_FILE).write_text(json.dumps(student_info, indent=1, sort_keys=True))
    # the teacher's description, copied verbatim (so `eaa logs show RUN` names the actions)
    (out / INFO_FILE).write_bytes(store.file(loaded.manifest, INFO_FILE).read_bytes())
    models_doc = {
        "schema": "eaa.internal_models.v1",
        "tree": tree_id or None,
        "input_mode": student.input_mode,
        "feature_names": list(policy.feature_names) if policy is not None else [],
        "action_names": list(env.action_names),
        "agents": list(agents),
        "models": [m.to_dict() for m in student.models] if student.models is not None else [],
    }
    (out / MODEL_FILE).write_text(json.dumps(models_doc, indent=1, sort_keys=True))
    # the reference: the teacher's network, greedy, on the same evaluation episodes (in the env
    # the student trains in), played after training so that no advised episode is under way
    reference = teacher_eval_results(
        loaded.learner, eval_env, eval_seeds, vec=eval_vec, team_envs=team_envs
    )
    teacher_eval_return = float(np.mean([r for r, _ in reference]))
    (out / CURVES_FILE).write_text(
        json.dumps(
            {
                "eval_every": settings.eval_every,
                "eval_episodes": config.eval_episodes,
                "teacher_eval_return": teacher_eval_return,
                "points": curve,
                "training": training,
                "budget_exhaustion_episode": exhausted_at,
            },
            indent=1,
            sort_keys=True,
        )
    )
    metrics = _metrics(curve, settings, student, agents, exhausted_at, budget_left, clock, method)
    metrics["teacher_eval_return"] = teacher_eval_return
    if teacher is not None and teacher.budget_per_agent:
        metrics["budget"] = settings.budget * n_agents  # the total; each agent had settings.budget
        metrics["budget_per_agent"] = settings.budget
    if plan.shift is not None:
        metrics["n_reject"] = sum(student.n_reject)
    if student.reuse is not None:
        for i, agent in enumerate(agents):
            metrics[f"memory_entries_{agent}"] = student.reuse.n_entries(i)
        metrics["n_memory_deleted"] = sum(student.reuse.n_deleted)
    return metrics


def area_under_curve(episodes: list[int], returns: list[float]) -> float:
    """Trapezoid area under a curve divided by its episode span (= its mean height)."""
    x = np.asarray(episodes, dtype=np.float64)
    y = np.asarray(returns, dtype=np.float64)
    if x.size < 2 or x[-1] == x[0]:
        return float(y.mean()) if y.size else float("nan")
    return float(np.sum((y[1:] + y[:-1]) * np.diff(x)) / 2.0 / (x[-1] - x[0]))


def _metrics(
    curve: list[dict[str, Any]],
    settings: AdviseSettings,
    student: Student,
    agents: Sequence[str],
    exhausted_at: int | None,
    budget_left: int,
    env_steps: int,
    method: Method,
) -> dict[str, Any]:
    episodes = [p["episode"] for p in curve]
    metrics: dict[str, Any] = {
        "episodes": settings.episodes,
        "budget": settings.budget if method.uses_teacher else 0,
        "budget_left": budget_left if method.uses_teacher else 0,
        "budget_exhaustion_episode": exhausted_at,
        "auc_deployed": area_under_curve(episodes, [p["deployed_return"] for p in curve]),
        "auc_policy": area_under_curve(episodes, [p["policy_return"] for p in curve]),
        "final_deployed_return": curve[-1]["deployed_return"],
        "final_policy_return": curve[-1]["policy_return"],
        "n_advice": sum(student.n_advice),
        "n_explanations": sum(student.n_explanations),
        "n_reuse": sum(student.n_reuse),
        "reuse_rate": sum(student.n_reuse) / max(1, env_steps * len(agents)),
        "env_steps": env_steps,
    }
    for agent, size in zip(agents, student.model_sizes, strict=True):
        metrics[f"internal_model_size_{agent}"] = size
    return metrics


@dataclass(frozen=True)
class LoadedRun:
    """A run's final student read back from the store (weights and internal models)."""

    student: Student
    env_id: str
    env_overrides: dict[str, Any]
    manifest: Manifest
    follow: list[float] | None = None
    """per agent, the probability the deployed student follows its internal model where it
    decides (the reuse decay at the end of the run; None = always)"""


def load_run(store: ArtifactStore, ref: str) -> LoadedRun:
    """Resolve ``ref`` to a run artefact, verify its payloads and rebuild its final student."""
    manifest = store.resolve(ref, kind="run")
    info = json.loads(store.file(manifest, STUDENT_INFO_FILE).read_text())
    policy = torch.load(store.file(manifest, STUDENT_FILE), weights_only=True, map_location="cpu")
    doc = json.loads(store.file(manifest, MODEL_FILE).read_text())
    name = info["method"]
    method = (
        METHODS.get(name)
        if name in METHODS.names()
        else Method(name, uses_teacher=False, uses_memory=bool(doc["models"]))
    )
    student = Student(
        learner=learner_from_info(info, policy),
        agents=tuple(info["agents"]),
        method=method,
        n_features=len(doc["feature_names"]) or info["obs_dim"],
        n_actions=info["n_actions"],
        input_mode=doc["input_mode"],
        tree_id=doc["tree"] or "",
    )
    if method.uses_memory:
        student.models = [InternalModel.from_dict(m) for m in doc["models"]]
    return LoadedRun(
        student=student,
        env_id=info["env"],
        env_overrides=dict(info.get("env_overrides", {})),
        manifest=manifest,
        follow=info.get("follow"),
    )
