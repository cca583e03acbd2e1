"""Stage ``train-ltt``: train a Learn to Teach teacher policy (LtT-PGPE, spec/baselines.md §3.2).

The learned teacher decides only *when* to advise (advice only, like ``aa``): it advises iff
θᵀφ > 0 over the nine teacher-state features of :mod:`eaa_cli.advising.ltt`. Its episodes are
whole student training *sessions*:

1. a fresh seeded student and a budget B₀ (the env family's, as the heuristics);
2. at most H checkpoints: every E training episodes the student is evaluated alone (clean,
   greedy) for K_e episodes, giving R̄_k (it is also evaluated once before training, so ρ is
   defined from the first episode on); evaluation never advises;
3. r_k = R̄_k / R_ref; the session stops at k_c, the first k with mean(R̄_{k−2..k}) >= 0.95 R_ref,
   and r_k = r_{k_c} fills k_c < k <= H (no more training);
4. G = (1/H) Σ_k r_k − κ·1[not converged by H].

θ is learned by antithetic PGPE with common random numbers: θ₀ = 0 (never advises); iteration j
draws ε_1..ε_m ~ N(0, I₉) and runs the 2m sessions θ_j ± σε_i, the pair i on the same session
seed s_{j,i}; the 2m returns are rank-transformed to u ∈ [−0.5, 0.5] and θ_{j+1} = θ_j +
α/(2mσ)·Σ_i (u_i⁺ − u_i⁻) ε_i. The teacher is θ̄ = θ_J; the θ_j with the best mean G is logged.
The 2m sessions of an iteration run in parallel on the sweep's executors
(:mod:`eaa_cli.stages.executors`: this process, a local process pool, Ray or SLURM jobs); every
session is a pure function of its task (seeded, one thread), so the result is the same for every
executor and job count. Session seeds are >= 2**31 (:data:`SESSION_SEED_BASE`) and the reported
runs' seeds are below it, so no session shares a student, env or action stream with a reported run.

J, E, H and B₀ default to the env family's row of :mod:`eaa_cli.defaults` (spec §3.2): 4-room
E = 10, H = 200 (<= 2,000 episodes), J = 6; 14-room E = 40, H = 250 (<= 10,000 episodes), J = 3;
other families take the 4-room numbers. Every family: K_e = 20, m = 4, σ = 0.5, α = 0.3,
κ = 0.25. I_ref (median teacher importance) and R_ref (mean teacher return) come from 100 greedy
teacher episodes, measured once here.

Reads: a ``teacher`` artefact (hash-checked). Writes (kind ``ltt``, inputs ``[teacher id]``):

- ``teacher_theta.json``: θ̄, the best-mean-G θ, feature names, I_ref, R_ref, B₀, the session
  horizon E·H, and θ_j with its returns per iteration;
- ``sessions.csv``: one row per session (j, i, sign, seed, G, k_c, advice used, env steps,
  episodes, seconds; ``seconds`` is wall time, the one column that differs between runs);
- ``events.mcap``: one ``/episode`` per session (the teacher's episode: return G, length = env
  steps, budget left, ``terminated`` = converged) and one ``/eval`` per iteration (the 2m
  returns), so ``eaa logs`` reads it as any other log.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eaa_cli.advising.evaluation import (
    can_play_team_games,
    run_eval_episode,
    run_eval_team_games,
)
from eaa_cli.advising.ltt import (
    FEATURE_NAMES,
    LTT_METHOD,
    N_FEATURES,
    SESSION_SEED_BASE,
    LttHeuristic,
    LttPolicy,
    LttReferences,
    converged,
    measure_references,
    pgpe_update,
    session_return,
)
from eaa_cli.advising.student import (
    METHODS,
    Student,
    run_training_episode,
)
from eaa_cli.advising.teacher import Teacher
from eaa_cli.defaults import family_defaults, family_key
from eaa_cli.errors import ConfigError, is_int, is_real
from eaa_cli.events import Episode, Eval, EventWriter
from eaa_cli.learners.coma import ComaConfig, ComaLearner
from eaa_cli.learners.ppo import PPOConfig
from eaa_cli.learners.sarsa import SarsaConfig
from eaa_cli.seeding import child_seed, make_rng, single_threaded
from eaa_cli.stages.advise import (
    ADVISED_COMA,
    ADVISED_LEARNERS,
    ADVISED_PPO,
    drop_other_learners,
    student_learner_config,
)
from eaa_cli.stages.executors import ExecutorName, SlurmConfig, check_slurm, open_executor
from eaa_cli.stages.ltt_teachers import THETA_FILE, THETA_SCHEMA
from eaa_cli.stages.teachers import LoadedTeacher, default_learner, load_teacher, make_learner
from eaa_cli.store import ArtifactStore, Manifest

__all__ = [
    "LttConfig",
    "LttSettings",
    "LttProgress",
    "SessionResult",
    "SESSION_SEED_BASE",
    "SESSIONS_FILE",
    "ltt_store_config",
    "session_seed",
    "run_session",
    "train_ltt",
]

logger = logging.getLogger(__name__)

SESSIONS_FILE = "sessions.csv"
EVENTS_FILE = "events.mcap"

_CSV_COLUMNS = (
    "j",
    "i",
    "sign",
    "seed",
    "G",
    "k_c",
    "advice_used",
    "env_steps",
    "episodes",
    "seconds",
)


@dataclass(frozen=True, kw_only=True)
class LttConfig:
    """Everything that determines a trained LtT teacher besides its teacher (and so its id)."""

    iterations: int | None = None
    """PGPE iterations J; None = the env family's (4-room 6, 14-room 3; spec §3.2)"""
    perturbations: int = 4
    """perturbations m per iteration (2m sessions; spec §3.2)"""
    session_episodes: int | None = None
    """training episodes E between checkpoints; None = the env family's (4-room 10, 14-room 40)"""
    checkpoints: int | None = None
    """checkpoints H per session (at most E·H training episodes); None = the env family's (4-room
    200, 14-room 250)"""
    eval_episodes: int = 20
    """clean greedy evaluation episodes K_e per checkpoint (spec §3.2)"""
    sigma: float = 0.5
    """perturbation scale σ (spec §3.2)"""
    step_size: float = 0.3
    """PGPE step size α (spec §3.2)"""
    kappa: float = 0.25
    """penalty κ on G for a session that does not converge by H (spec §3.2)"""
    converge_fraction: float = 0.95
    """a session converges when the mean of the last ``converge_window`` R̄_k reaches this
    fraction of R_ref (spec §3.2: 0.95)"""
    converge_window: int = 3
    """checkpoints averaged for the convergence test (spec §3.2: R̄_{k−2..k})"""
    reference_episodes: int = 100
    """greedy teacher episodes that measure I_ref and R_ref (spec §3.2)"""
    budget: int | None = None
    """advice budget B₀ of a session; None = the env family's, as ``advise`` (4-room 10,000,
    14-room 30,000)"""
    seed: int = 0
    """the seed the perturbations, session seeds and reference episodes derive from"""
    coma: ComaConfig = ADVISED_COMA
    """the session student's COMA hyperparameters (USAR; as ``advise``)"""
    ppo: PPOConfig = ADVISED_PPO
    """the session student's PPO hyperparameters (Pacman; as ``advise``)"""
    sarsa: SarsaConfig = field(default_factory=SarsaConfig)
    """the session student's SARSA hyperparameters (HFO; as ``advise``)"""

    def __post_init__(self) -> None:
        for name in ("iterations", "session_episodes", "checkpoints", "budget"):
            value = getattr(self, name)
            low = 0 if name == "budget" else 1
            if value is not None and (not is_int(value) or value < low):
                raise ConfigError(f"'{name}' must be None or an int >= {low}; got {value!r}.")
        for name in ("perturbations", "eval_episodes", "converge_window", "reference_episodes"):
            value = getattr(self, name)
            if not is_int(value) or value < 1:
                raise ConfigError(f"'{name}' must be an int >= 1; got {value!r}.")
        for name in ("sigma", "step_size", "converge_fraction"):
            value = getattr(self, name)
            if not is_real(value) or not value > 0:
                raise ConfigError(f"'{name}' must be a number > 0; got {value!r}.")
        if not is_real(self.kappa) or self.kappa < 0:
            raise ConfigError(f"'kappa' must be a number >= 0; got {self.kappa!r}.")
        if not is_int(self.seed) or self.seed < 0:
            raise ConfigError(f"'seed' must be an int >= 0; got {self.seed!r}.")
        if self.ppo.n_envs != 1:
            raise ConfigError(
                f"a session's PPO student plays one game; 'ppo.n_envs' must be 1; got "
                f"{self.ppo.n_envs}."
            )

    def settings(self, family: str) -> LttSettings:
        """The concrete numbers for an env family (``"4room"``, ``"14room"``, ...)."""
        defaults = family_defaults(family)
        return LttSettings(
            family=family,
            iterations=self.iterations or defaults.ltt_iterations,
            session_episodes=self.session_episodes or defaults.ltt_session_episodes,
            checkpoints=self.checkpoints or defaults.ltt_checkpoints,
            budget=defaults.budget if self.budget is None else int(self.budget),
        )

    def learner_config(self, learner: str) -> ComaConfig | PPOConfig | SarsaConfig:
        """The session student's hyperparameters for learner ``coma``, ``ppo`` or ``sarsa``."""
        return student_learner_config(self, learner)

    def to_dict(self, learner: str) -> dict[str, Any]:
        """The config as stored in the manifest: only the student's own learner's settings."""
        return drop_other_learners(asdict(self), learner)


@dataclass(frozen=True)
class LttSettings:
    """The per-env numbers an :class:`LttConfig` resolves to (they enter the artefact id)."""

    family: str
    iterations: int
    session_episodes: int
    checkpoints: int
    budget: int

    @property
    def horizon_episodes(self) -> int:
        """E·H: the most training episodes a session plays (τ's denominator)."""
        return self.session_episodes * self.checkpoints


@dataclass(frozen=True)
class LttProgress:
    """What the stage reports as sessions end (the CLI draws its bar from it)."""

    sessions_done: int
    n_sessions: int
    iteration: int
    """the iteration the sessions belong to (0-based)"""
    n_iterations: int
    session_return: float | None
    """G of the session that just ended (None on an iteration's summary)"""
    mean_return: float | None
    """mean G of the iteration, once all its sessions ended"""


@dataclass(frozen=True)
class SessionResult:
    """One student training session under a fixed θ."""

    session_return: float
    """G"""
    converged_at: int | None
    """k_c (1-based checkpoint), None if it did not converge by H"""
    eval_returns: tuple[float, ...]
    """R̄_1..R̄_K (K = k_c, or H)"""
    initial_return: float
    """R̄_0: the fresh student's evaluation"""
    advice_used: int
    episodes: int
    """training episodes played"""
    env_steps: int
    """env steps, training and evaluation"""
    seconds: float
    """wall time (informational)"""


def ltt_store_config(config: LttConfig, env_id: str, env: Any) -> dict[str, Any]:
    """The config document of a ``train-ltt`` artefact for a teacher acting in ``env_id``
    (the stage stores and hashes exactly this; the sweep predicts ids with it)."""
    family = family_key(env_id, env)
    return {
        **config.to_dict(default_learner(env_id)),
        "env": env_id,
        "settings": asdict(config.settings(family)),
    }


def session_seed(seed: int, iteration: int, perturbation: int) -> int:
    """s_{j,i}: the student and env seed of both sessions of perturbation i in iteration j."""
    return SESSION_SEED_BASE + child_seed(seed, "ltt-session", iteration, perturbation)


def run_session(
    loaded: LoadedTeacher,
    config: LttConfig,
    settings: LttSettings,
    refs: LttReferences,
    theta: NDArray[np.float64] | tuple[float, ...],
    seed: int,
) -> SessionResult:
    """One session (spec §3.2): a fresh student seeded with ``seed`` trains under θ.

    The student is evaluated alone (clean, greedy, K_e episodes on fixed starts) before
    training and every E training episodes; the session stops at convergence or after H
    checkpoints. The teacher network is ``loaded``'s (greedy actions, I_T from its logits).
    """
    started = time.perf_counter()
    env = loaded.make_env()
    eval_env = loaded.make_env()
    agents = tuple(env.possible_agents)
    learner_name = default_learner(loaded.env_id)
    learner = make_learner(env, config.learner_config(learner_name), child_seed(seed, "student"))
    per_episode_update = learner_name == "coma"
    heuristic = LttHeuristic(
        LttPolicy(theta),
        refs,
        budget=settings.budget,
        horizon_episodes=settings.horizon_episodes,
    )
    teacher = Teacher(
        network=loaded.learner,
        tree=None,
        heuristic=heuristic,
        budget=settings.budget,
        explain=False,
        budget_per_agent=family_defaults(settings.family).budget_per_agent,
        n_agents=len(agents),
    )
    student = Student(
        learner=learner,
        agents=agents,
        method=METHODS.get(LTT_METHOD),
        n_features=env.obs_dim,
        n_actions=env.n_actions,
        input_mode="obs",
    )
    eval_seeds = [child_seed(seed, "eval", k) for k in range(config.eval_episodes)]
    # a student with a batched actor (COMA) plays the evaluation episodes together
    team_envs = [loaded.make_env() for _ in eval_seeds] if can_play_team_games(student) else None
    env_steps = 0

    def evaluate() -> float:
        # --- the student alone: no teacher, no budget, greedy
        nonlocal env_steps
        if team_envs is not None:
            results = run_eval_team_games(team_envs, student, eval_seeds, deployed=False)
        else:
            results = []
            for s in eval_seeds:
                res = run_eval_episode(eval_env, student, seed=s, deployed=False)
                results.append((res.episode_return, res.length))
        env_steps += sum(n for _, n in results)
        return float(np.mean([r for r, _ in results]))

    initial = evaluate()
    heuristic.observe_eval(initial)
    eval_returns: list[float] = []
    converged_at: int | None = None
    episode = 0
    for k in range(1, settings.checkpoints + 1):
        # --- E advised training episodes (COMA: one update per episode)
        for _ in range(settings.session_episodes):
            heuristic.start_episode(episode)
            if per_episode_update:  # COMA
                assert isinstance(learner, ComaLearner)
                learner.begin_training_episode()
            res = run_training_episode(
                env,
                student,
                teacher,
                episode_idx=episode,
                seed=child_seed(seed, "train-env", episode),
                rng=make_rng(seed, "train-act", episode),
                heuristic=LTT_METHOD,
            )
            if per_episode_update:
                learner.update(res.batch)
            env_steps += res.length
            episode += 1
        # --- checkpoint k: evaluate, then the convergence constraint
        eval_returns.append(evaluate())
        heuristic.observe_eval(eval_returns[-1])
        if converged(
            eval_returns,
            r_ref=refs.r_ref,
            window=config.converge_window,
            fraction=config.converge_fraction,
        ):
            converged_at = k
            break
    g, _ = session_return(
        eval_returns,
        checkpoints=settings.checkpoints,
        r_ref=refs.r_ref,
        kappa=config.kappa,
        converged_at=converged_at,
    )
    return SessionResult(
        session_return=g,
        converged_at=converged_at,
        eval_returns=tuple(eval_returns),
        initial_return=initial,
        advice_used=teacher.n_advised,
        episodes=episode,
        env_steps=env_steps,
        seconds=time.perf_counter() - started,
    )


@dataclass(frozen=True)
class _SessionTask:
    """What a worker needs to run one session (picklable)."""

    store_root: str
    teacher_id: str
    config: LttConfig
    settings: LttSettings
    refs: LttReferences
    theta: tuple[float, ...]
    seed: int


def _session_task(task: _SessionTask) -> SessionResult:
    """An executor's entry point: load the teacher, run the session on one thread."""
    with single_threaded():
        loaded = load_teacher(ArtifactStore(task.store_root), task.teacher_id)
        return run_session(loaded, task.config, task.settings, task.refs, task.theta, task.seed)


@single_threaded()
def train_ltt(
    config: LttConfig,
    teacher: str,
    store: ArtifactStore,
    *,
    executor: ExecutorName = "local",
    jobs: int | None = None,
    address: str | None = None,
    slurm: SlurmConfig | None = None,
    name: str | None = None,
    force: bool = False,
    resume: bool = False,
    command: list[str] | None = None,
    progress: Callable[[LttProgress], None] | None = None,
) -> Manifest:
    """Train the LtT teacher policy of ``config`` for ``teacher``; return the ``ltt`` manifest.

    ``teacher`` is an id, prefix or alias. The 2m sessions of each iteration run on
    ``executor``: ``local`` runs them in this process with ``jobs=1`` and on a spawned pool of
    ``jobs`` workers otherwise (default: all cores, at most 2m); ``ray`` as Ray tasks (a local
    instance, or the cluster at ``address``); ``slurm`` as one submitit job each, as ``slurm``
    says. The artefact does not depend on the executor. A
    finished artefact with the same id is returned as is unless ``force``.

    Every finished session is kept in the store's scratch directory for this id until the
    artefact commits; with ``resume`` an interrupted run reuses those sessions and runs only the
    rest (the artefact is the same as an uninterrupted run's, ``seconds`` aside).

    Raises
    ------
    ArtifactNotFoundError, WrongArtifactKindError, CorruptArtifactError : a bad teacher.
    ConfigError : a student this env's learner cannot be advised, or a teacher whose greedy
        return is not > 0.
    DependencyMissingError : ``executor="ray"`` without Ray installed, ``executor="slurm"``
        without submitit.
    ConfigError : ``executor="slurm"`` without ``sbatch`` on a SLURM cluster, or a SLURM option
        submitit refuses.

    Examples
    --------
    >>> from eaa_cli.stages.train_ltt import LttConfig, train_ltt            # doctest: +SKIP
    >>> m = train_ltt(LttConfig(), "teacher-4room", ArtifactStore("artifacts"), jobs=2)
    >>> m.metrics["theta"], m.metrics["total_env_steps"]                     # doctest: +SKIP
    """
    started = time.perf_counter()
    if executor == "slurm":
        check_slurm(slurm or SlurmConfig())
    loaded = load_teacher(store, teacher)
    learner_name = default_learner(loaded.env_id)
    if learner_name not in ADVISED_LEARNERS:
        raise ConfigError(
            f"advising a {learner_name} student ({loaded.env_id}) is not built; LtT needs an "
            "advised student"
        )
    env = loaded.make_env()
    doc = ltt_store_config(config, loaded.env_id, env)
    settings = config.settings(doc["settings"]["family"])
    with store.build(
        kind="ltt",
        stage="train-ltt",
        config=doc,
        inputs=[loaded.manifest.id],
        seed=config.seed,
        command=command or [],
        name=name,
        force=force,
    ) as build:
        if build.reused:
            logger.info("LtT teacher %s already built; reusing it", build.id)
        else:
            build.metrics = _train(
                config,
                settings,
                loaded,
                env,
                build,
                store,
                executor,
                jobs,
                address,
                slurm,
                progress,
                resume,
            )
            build.wall_time_s = time.perf_counter() - started
    return store.finish(build, name)


def _train(
    config: LttConfig,
    settings: LttSettings,
    loaded: LoadedTeacher,
    env: Any,
    build: Any,
    store: ArtifactStore,
    executor: ExecutorName,
    jobs: int | None,
    address: str | None,
    slurm: SlurmConfig | None,
    progress: Callable[[LttProgress], None] | None,
    resume: bool,
) -> dict[str, Any]:
    m, n_iter = config.perturbations, settings.iterations
    scratch = build.scratch
    n_sessions = 2 * m * n_iter
    refs, ref_summary = measure_references(
        env, loaded.learner, n_episodes=config.reference_episodes, seed=config.seed
    )
    logger.info("LtT references: I_ref %.4f, R_ref %.4f", refs.i_ref, refs.r_ref)
    root = str(Path(store.root).resolve())
    theta = np.zeros(N_FEATURES, dtype=np.float64)
    history: list[dict[str, Any]] = []
    rows: list[dict[str, Any]] = []
    clock = 0
    metadata = {
        "stage": "train-ltt",
        "id": build.id,
        "seed": str(config.seed),
        "env": loaded.env_id,
        "teacher": loaded.manifest.id,
    }
    with (
        open_executor(
            _session_task,
            executor=executor,
            jobs=jobs,
            address=address,
            n_tasks=2 * m,
            slurm=slurm,
        ) as pool,
        EventWriter(build.dir / EVENTS_FILE, metadata=metadata) as writer,
    ):
        for j in range(n_iter):
            # --- m antithetic pairs θ_j ± σε_i, each pair on one session seed
            eps = make_rng(config.seed, "ltt-perturbations", j).standard_normal((m, N_FEATURES))
            tasks = []
            for i in range(m):
                for sign in (1, -1):
                    tasks.append(
                        _SessionTask(
                            store_root=root,
                            teacher_id=loaded.manifest.id,
                            config=config,
                            settings=settings,
                            refs=refs,
                            theta=tuple(float(v) for v in theta + sign * config.sigma * eps[i]),
                            seed=session_seed(config.seed, j, i),
                        )
                    )
            # --- sessions kept from an interrupted run (resume), then the rest on the pool
            paths = [scratch / _session_file(j, idx) for idx in range(len(tasks))]
            cached: dict[int, SessionResult] = {}
            for idx, (task, path) in enumerate(zip(tasks, paths, strict=True)):
                result = _load_session(path, task) if resume else None
                if result is not None:
                    cached[idx] = result
            if cached:
                logger.info("LtT iteration %d: %d sessions resumed", j, len(cached))
            todo = [idx for idx in range(len(tasks)) if idx not in cached]
            done = [len(cached)]

            def on_done(
                pos: int,
                result: SessionResult,
                j: int = j,
                done: list[int] = done,
                todo: list[int] = todo,
                tasks: list[_SessionTask] = tasks,
                paths: list[Path] = paths,
            ) -> None:
                _save_session(paths[todo[pos]], tasks[todo[pos]], result)
                done[0] += 1
                if progress is not None:
                    progress(
                        LttProgress(
                            sessions_done=2 * m * j + done[0],
                            n_sessions=n_sessions,
                            iteration=j,
                            n_iterations=n_iter,
                            session_return=result.session_return,
                            mean_return=None,
                        )
                    )

            ran = pool.map_ordered([tasks[idx] for idx in todo], on_done=on_done)
            cached.update(zip(todo, ran, strict=True))
            results: list[SessionResult] = [cached[idx] for idx in range(len(tasks))]
            # --- log the sessions in task order (deterministic), then the PGPE step
            returns = [r.session_return for r in results]
            for idx, (task, res) in enumerate(zip(tasks, results, strict=True)):
                i, sign = idx // 2, 1 if idx % 2 == 0 else -1
                rows.append(
                    {
                        "j": j,
                        "i": i,
                        "sign": sign,
                        "seed": task.seed,
                        "G": res.session_return,
                        "k_c": res.converged_at,
                        "advice_used": res.advice_used,
                        "env_steps": res.env_steps,
                        "episodes": res.episodes,
                        "seconds": res.seconds,
                    }
                )
                clock += res.env_steps
                writer.write(
                    Episode(
                        episode=len(rows) - 1,
                        episode_return=res.session_return,
                        length=res.env_steps,
                        budget_left=settings.budget - res.advice_used,
                        terminated=res.converged_at is not None,
                        extra={
                            "iteration": float(j),
                            "perturbation": float(i),
                            "sign": float(sign),
                            "k_c": float(res.converged_at or 0),
                            "advice_used": float(res.advice_used),
                            "episodes": float(res.episodes),
                            "initial_return": res.initial_return,
                            "final_eval_return": res.eval_returns[-1],
                        },
                    ),
                    clock=clock,
                )
            writer.write(
                Eval(
                    episode=len(rows),
                    n_episodes=len(returns),
                    mean_return=float(np.mean(returns)),
                    std_return=float(np.std(returns)),
                    mean_length=float(np.mean([r.env_steps for r in results])),
                    mode="policy",
                    returns=returns,
                ),
                clock=clock,
            )
            writer.flush()
            history.append(
                {
                    "iteration": j,
                    "theta": [float(v) for v in theta],
                    "mean_return": float(np.mean(returns)),
                    "returns": returns,
                }
            )
            theta = pgpe_update(
                theta,
                eps,
                returns[0::2],
                returns[1::2],
                step_size=config.step_size,
                sigma=config.sigma,
            )
            logger.info("LtT iteration %d: mean G %.4f", j, history[-1]["mean_return"])
            if progress is not None:
                progress(
                    LttProgress(
                        sessions_done=2 * m * (j + 1),
                        n_sessions=n_sessions,
                        iteration=j,
                        n_iterations=n_iter,
                        session_return=None,
                        mean_return=history[-1]["mean_return"],
                    )
                )

    # --- the artefact: θ̄ = θ_J, the best-mean-G θ_j, the session log
    best = max(history, key=lambda h: (h["mean_return"], -h["iteration"]))
    theta_doc = {
        "schema": THETA_SCHEMA,
        "feature_names": list(FEATURE_NAMES),
        "theta": [float(v) for v in theta],
        "best_theta": best["theta"],
        "best_iteration": best["iteration"],
        "best_mean_return": best["mean_return"],
        "i_ref": refs.i_ref,
        "r_ref": refs.r_ref,
        "reference": {"episodes": config.reference_episodes, **ref_summary},
        "budget": settings.budget,
        "horizon_episodes": settings.horizon_episodes,
        "teacher": loaded.manifest.id,
        "env": loaded.env_id,
        "iterations": history,
    }
    out = build.dir
    (out / THETA_FILE).write_text(json.dumps(theta_doc, indent=1, sort_keys=True))
    (out / SESSIONS_FILE).write_text(_sessions_csv(rows))
    return {
        "sessions": len(rows),
        "iterations": n_iter,
        "total_env_steps": int(sum(r["env_steps"] for r in rows)),
        "total_episodes": int(sum(r["episodes"] for r in rows)),
        "total_session_s": float(sum(r["seconds"] for r in rows)),
        "converged_sessions": int(sum(r["k_c"] is not None for r in rows)),
        "mean_advice_used": float(np.mean([r["advice_used"] for r in rows])),
        "final_mean_return": history[-1]["mean_return"],
        "best_mean_return": best["mean_return"],
        "best_iteration": best["iteration"],
        "theta": theta_doc["theta"],
        "i_ref": refs.i_ref,
        "r_ref": refs.r_ref,
    }


def _session_file(iteration: int, index: int) -> str:
    return f"session-{iteration:03d}-{index:03d}.json"


def _task_key(task: _SessionTask) -> dict[str, Any]:
    return {"theta": list(task.theta), "seed": task.seed}


def _save_session(path: Path, task: _SessionTask, result: SessionResult) -> None:
    """Keep one finished session in the scratch dir (written whole, then renamed)."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"task": _task_key(task), "result": asdict(result)}))
    tmp.replace(path)


def _load_session(path: Path, task: _SessionTask) -> SessionResult | None:
    """The kept result of ``task``, or None when there is none or it belongs to another task."""
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
        if doc["task"] != _task_key(task):
            logger.warning("ignoring %s: it was run for another session", path.name)
            return None
        res = doc["result"]
        res["eval_returns"] = tuple(res["eval_returns"])
        return SessionResult(**res)
    except (OSError, ValueError, KeyError, TypeError):
        logger.warning("ignoring unreadable kept session %s", path.name)
        return None


def _sessions_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(_CSV_COLUMNS)
    for r in rows:
        writer.writerow(
            [
                r["j"],
                r["i"],
                r["sign"],
                r["seed"],
                repr(float(r["G"])),
                "" if r["k_c"] is None else r["k_c"],
                r["advice_used"],
                r["env_steps"],
                r["episodes"],
                f"{r['seconds']:.3f}",
            ]
        )
    return buf.getvalue()
