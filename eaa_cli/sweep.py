"""Sweeps: build the cells of a plan in dependency order, in process, on a pool, on Ray or SLURM.

The cells and their ids come from :mod:`eaa_cli.pipelines` (:func:`~eaa_cli.pipelines.plan`);
this module prices and builds them:

- :func:`estimate` prices the cells still to build from the measured CPU time of comparable
  finished cells in the store (else from :data:`RATES`, measured on the 2-core reference machine);
- :func:`run_plan` builds the cells to do: in this process (``jobs=1``), on a local
  ``ProcessPoolExecutor`` (spawned workers), as Ray core tasks (``num_cpus=1`` each) or as SLURM
  jobs (submitit, one CPU each), through the executors of :mod:`eaa_cli.stages.executors`
  (shared with Learn to Teach). Every stage
  pins BLAS and torch to one thread, so ids and bytes are the same under every executor. A failed
  cell is reported and the others go on; its dependents are skipped.

``load_pipeline`` and ``plan`` stay importable from here, as docs/python-api.md shows them.

Reads: manifests (finished cells, measured rates). Writes: artefacts (only through the stages)
and the aliases ``<scale>-<kind>-<name>...`` of the cells it builds.
"""

from __future__ import annotations

import dataclasses
import logging
import socket
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from eaa_cli.errors import ConfigError, EaaError
from eaa_cli.pipelines import STAGES, Plan, PlannedCell, load_pipeline, make_config, plan
from eaa_cli.stages.executors import (
    EXECUTORS,
    ExecutorName,
    SlurmConfig,
    WorkerDied,
    check_slurm,
    make_executor,
)
from eaa_cli.store import ArtifactStore, Manifest

__all__ = [
    "RATES",
    "SCALE_RATES",
    "EVAL_EPISODE_COST",
    "work_units",
    "CellTask",
    "CellOutcome",
    "SweepProgress",
    "SweepReport",
    "Estimate",
    "estimate",
    "build_seconds",
    "run_plan",
    "run_cell",
    "manifest_of",
    "load_pipeline",
    "plan",
]

logger = logging.getLogger(__name__)

OutcomeStatus = Literal["built", "reused", "failed", "skipped"]

# Measured on the 2-core reference machine with one other CPU-heavy job (load average ≈ 2): work
# units (see work_units) per second of the cells of `eaa sweep fig4 fig5 fig6 fig7 --scale quick
# --jobs 1` from an empty store (153 cells, 41 min), and of paper-scale 14-room cells. Used only
# when the store holds no comparable finished cell.
RATES: dict[tuple[str, str], float] = {
    ("train-teacher", "usar-4room"): 580.0,  # 16,000 episodes + 81 × 50 evals in 34 s
    ("train-teacher", "usar-4room-norubble"): 900.0,  # 16,000 episodes + 33 × 50 in 22 s
    ("train-teacher", "usar-4room-rubble3"): 580.0,
    ("train-teacher", "usar-14room"): 140.0,  # 40,000 episodes + 41 × 50 evals in 306 s
    ("train-teacher", "pacman-classic"): 4500.0,  # env steps/s: 40 × 5,000 steps in 44 s
    ("train-teacher", "hfo-2v2"): 165.0,
    ("distill", "usar-4room"): 790.0,
    ("distill", "usar-4room-norubble"): 790.0,
    ("distill", "usar-4room-rubble3"): 790.0,
    ("distill", "usar-14room"): 250.0,
    ("distill", "pacman-classic"): 44.0,
    ("distill", "hfo-2v2"): 138.0,
    ("advise", "usar-4room"): 240.0,  # evaluation episodes at EVAL_EPISODE_COST
    ("advise", "usar-4room-norubble"): 580.0,  # its students' episodes are short
    ("advise", "usar-4room-rubble3"): 240.0,
    ("advise", "usar-14room"): 64.0,  # 16,000 episodes in ≈ 250 s (paper scale)
    ("advise", "pacman-classic"): 53.0,
    # EAA: 2,000 episodes + 201 × 40 evaluation episodes; batched evaluation made the cell
    # 0.47-0.76 × as long as the 54-65 s it took under the reference load
    ("advise", "hfo-2v2"): 140.0,
    # the 45 quick transfer cells: 737 s against 920 s priced at 250 (the teacher decides only
    # when asked, reflection remembers its verdicts)
    ("transfer", "usar-4room-rubble3"): 300.0,
    ("transfer", "usar-4room"): 300.0,
    ("transfer", "usar-4room-norubble"): 580.0,
    # Learn to Teach: training + evaluation episodes of its sessions (upper bound: no session
    # stops early)
    ("train-ltt", "usar-4room"): 250.0,
    ("train-ltt", "usar-14room"): 105.0,
}
_DEFAULT_RATE = 50.0

SCALE_RATES: dict[tuple[str, str, str], float] = {
    # 10,000 episodes + 201 × 20 evaluation episodes of Q-change and decay-reuse students in
    # 1,036-1,322 s (two cells at a time): their episodes average ≈ 135 steps, against ≈ 60 in
    # the quick cells RATES was measured on, so the paper cells run 4-5 times slower per episode.
    ("advise", "pacman-classic", "paper"): 12.0,
}
"""Rates of the cells of one scale where they differ from :data:`RATES` (the students' episodes
get longer as they learn), keyed (stage, env, scale); measured on the reference machine."""

EVAL_EPISODE_COST: dict[str, float] = {"coma": 0.05, "sarsa": 0.56}
"""What one evaluation episode of an advised student costs, in training episodes, per learner
(absent: 1). COMA's and SARSA's evaluation games are stepped together (``advising.evaluation``):
measured 0.048-0.056 on ``usar-4room`` (600 EAA-mistake episodes evaluated every 600 against
every 3) and 0.56-0.59 on ``hfo-2v2`` (2,000 EAA-early episodes evaluated every 2,000 against
every 10: the simulator's own cycles, which are not batched, are most of an HFO evaluation
episode)."""


def _eval_cost(doc: Mapping[str, Any]) -> float:
    learner = next((name for name in EVAL_EPISODE_COST if name in doc), None)
    return EVAL_EPISODE_COST[learner] if learner is not None else 1.0


# --- estimates ------------------------------------------------------------------------------------


def work_units(stage: str, doc: Mapping[str, Any]) -> float:
    """How much work a cell is, in the unit its rate is measured in.

    train-teacher (COMA): training + evaluation episodes; (PPO): env steps of training;
    distill: episodes played (VIPER rollouts, teacher, held-out and evaluation episodes);
    advise and transfer: training episodes + evaluation episodes (two modes when the student has
    a memory; a transfer of method nn-transfer trains no episode), an evaluation episode counted
    as :data:`EVAL_EPISODE_COST` training episodes; train-ltt likewise.
    """
    if stage == "train-teacher":
        if doc.get("learner") == "ppo":
            return float(doc["iterations"] * doc["ppo"]["train_batch_size"])
        n_evals = doc["episodes"] // max(1, doc["eval_every"]) + 1
        return float(doc["episodes"] + n_evals * doc["eval_episodes"])
    if stage == "distill":
        v = doc.get("viper", {})
        played = v.get("n_iterations", 15) * v.get("n_rollouts", 100)
        played += v.get("n_teacher_episodes", 100) + v.get("n_heldout_episodes", 100)
        return float(played + 2 * doc.get("eval_episodes", 300))
    if stage == "train-ltt":  # at most: no session converges early
        s = doc["settings"]
        per_session = s["session_episodes"] * s["checkpoints"]
        per_session += (s["checkpoints"] + 1) * doc["eval_episodes"] * _eval_cost(doc)
        n_sessions = 2 * doc["perturbations"] * s["iterations"]
        return float(n_sessions * per_session + doc["reference_episodes"])
    if stage in ("advise", "transfer"):
        s = doc["settings"]
        n_points = s["episodes"] // max(1, s["eval_every"]) + 1
        modes = 2 if doc.get("method") in ("eaa", "continue") else 1
        trained = 0 if doc.get("method") == "nn-transfer" else s["episodes"]
        return float(trained + n_points * doc["eval_episodes"] * modes * _eval_cost(doc))
    return 0.0


def _rate_key(stage: str, doc: Mapping[str, Any]) -> tuple[str, str, str]:
    env = doc.get("env", doc.get("target_env"))
    return (stage, str(env), str(doc.get("method", doc.get("learner", ""))))


def build_seconds(manifest: Manifest) -> float:
    """The single-core time a finished cell took: its CPU time, else (a manifest written before
    CPU time was recorded) its wall time; 0.0 when neither is known.

    CPU time is what a cell costs whatever else ran beside it; the wall time of a cell that
    shared its core with other work can be several times longer.
    """
    seconds = manifest.cpu_time_s if manifest.cpu_time_s is not None else manifest.wall_time_s
    return max(0.0, float(seconds or 0.0))


def _measured_rates(store: ArtifactStore) -> dict[tuple[str, str, str], float]:
    """Work units per second of the finished cells in ``store``, per (stage, env, method)."""
    units: dict[tuple[str, str, str], float] = {}
    seconds: dict[tuple[str, str, str], float] = {}
    for m in store.list():
        if m.stage not in STAGES or build_seconds(m) <= 0:
            continue
        try:
            u = work_units(m.stage, m.config)
        except (KeyError, TypeError):
            continue
        key = _rate_key(m.stage, m.config)
        units[key] = units.get(key, 0.0) + u
        seconds[key] = seconds.get(key, 0.0) + build_seconds(m)
    return {k: units[k] / seconds[k] for k in units if units[k] > 0}


@dataclass(frozen=True)
class Estimate:
    """The predicted time of the cells still to build."""

    n_cells: int
    """cells to do"""
    cell_s: float
    """the sum of their single-core build times"""
    jobs: int
    wall_s: float
    """``max(cell_s / jobs, critical_path_s)``"""
    critical_path_s: float
    """the longest chain of dependent cells to do"""
    by_kind: dict[str, tuple[int, float]]
    """kind -> (cells, seconds)"""
    n_from_store: int
    """estimates based on comparable finished cells (the rest use :data:`RATES`)"""
    all_cell_s: float
    """the whole plan from an empty store: the measured CPU times (else wall times) of its
    finished cells plus the estimates of the cells to do (missing cells are not counted)"""
    all_wall_s: float
    """``max(all_cell_s / jobs, the longest dependency chain of all cells)``"""


def estimate(plan_: Plan, store: ArtifactStore, *, jobs: int = 1) -> Estimate:
    """Price the cells to do of ``plan_`` and fill in their ``estimate_s``.

    A cell's time is its work (:func:`work_units`) divided by the rate measured on the finished
    cells in the store with the same stage, env and method (or learner); without any, the rate
    from :data:`SCALE_RATES` for the plan's scale, else from :data:`RATES`. The wall time is the
    sum ÷ ``jobs``, or the longest dependency chain if that is longer.
    """
    measured = _measured_rates(store)
    by_kind: dict[str, tuple[int, float]] = {}
    total = 0.0
    n_store = 0
    todo = plan_.by_status("todo")
    for pc in todo:
        assert pc.doc is not None
        key = _rate_key(pc.cell.stage, pc.doc)
        if key in measured:
            rate, pc.estimate_source = measured[key], "store"
            n_store += 1
        else:
            rate = SCALE_RATES.get(
                (pc.cell.stage, key[1], plan_.scale),
                RATES.get((pc.cell.stage, key[1]), _DEFAULT_RATE),
            )
            pc.estimate_source = "table"
        pc.estimate_s = work_units(pc.cell.stage, pc.doc) / rate
        total += pc.estimate_s
        n, s = by_kind.get(pc.cell.kind, (0, 0.0))
        by_kind[pc.cell.kind] = (n + 1, s + pc.estimate_s)
    chain: dict[str, float] = {}
    full_chain: dict[str, float] = {}
    full = 0.0
    for pc in plan_.cells.values():  # dependency order
        if pc.status == "todo":
            own = pc.estimate_s or 0.0
            before = [chain.get(d, 0.0) for d in pc.cell.deps]
            chain[pc.cell.key] = own + max(before, default=0.0)
        elif pc.status == "finished":
            manifest = manifest_of(store, pc)
            own = build_seconds(manifest) if manifest is not None else 0.0
        else:
            continue
        full += own
        before = [full_chain.get(d, 0.0) for d in pc.cell.deps]
        full_chain[pc.cell.key] = own + max(before, default=0.0)
    critical = max(chain.values(), default=0.0)
    jobs = max(1, jobs)
    return Estimate(
        n_cells=len(todo),
        cell_s=total,
        jobs=jobs,
        wall_s=max(total / jobs, critical),
        critical_path_s=critical,
        by_kind=by_kind,
        n_from_store=n_store,
        all_cell_s=full,
        all_wall_s=max(full / jobs, max(full_chain.values(), default=0.0)),
    )


# --- running cells --------------------------------------------------------------------------------


@dataclass(frozen=True)
class CellTask:
    """What a worker needs to build one cell (picklable; plain values only)."""

    key: str
    name: str
    stage: str
    config: dict[str, Any]
    inputs: tuple[str, ...]
    """input artefact ids, in the stage's order"""
    store_root: str
    command: tuple[str, ...] = ()
    executor: str = "local"


@dataclass(frozen=True)
class CellOutcome:
    """How one cell of a sweep ended."""

    key: str
    name: str
    status: OutcomeStatus
    id: str | None = None
    wall_time_s: float | None = None
    cpu_time_s: float | None = None
    """the CPU time of the cell's build (its manifest's ``cpu_time_s``; built cells only)"""
    error: str | None = None
    """one line for failed and skipped cells"""
    traceback: str | None = None
    """the traceback of an unexpected exception (a bug, not a user error)"""
    host: str | None = None


def run_cell(task: CellTask) -> CellOutcome:
    """Build one cell into the store at ``task.store_root`` (a worker's entry point).

    Never raises for a cell's own failure: user errors become ``error`` (their one line), other
    exceptions ``error`` plus ``traceback``.
    """
    started = time.perf_counter()
    host = socket.gethostname()
    try:
        store = ArtifactStore(task.store_root)
        missing = [i for i in task.inputs if not store.exists(i)]
        if missing:
            shared = f"; {_shared_store(task.executor)}" if task.executor in _CLUSTERS else ""
            raise EaaError(
                f"input {missing[0]} is not in the store {task.store_root} on {host}{shared}"
            )
        spec = STAGES.get(task.stage)
        config = make_config(spec.config_cls(), task.config, task.stage)
        command = list(task.command)
        if task.stage == "train-teacher":
            from eaa_cli.stages.train_teacher import train_teacher

            manifest = train_teacher(config, store, resume=True, command=command)
        elif task.stage == "distill":
            from eaa_cli.stages.distill import distill

            manifest = distill(config, task.inputs[0], store, command=command)
        elif task.stage == "advise":
            from eaa_cli.stages.advise import advise

            ltt = task.inputs[-1] if config.method == "ltt" else None
            trees = task.inputs[1 : len(task.inputs) - (ltt is not None)]
            tree = trees[0] if trees else None
            manifest = advise(config, task.inputs[0], tree, store, ltt=ltt, command=command)
        elif task.stage == "train-ltt":
            from eaa_cli.stages.train_ltt import train_ltt

            # the cell is one CPU of the sweep: its sessions run one after the other in it
            manifest = train_ltt(
                config, task.inputs[0], store, jobs=1, resume=True, command=command
            )
        elif task.stage == "transfer":
            from eaa_cli.stages.transfer import transfer

            if config.method == "continue":
                manifest = transfer(config, store, from_run=task.inputs[0], command=command)
            else:
                tree = task.inputs[1] if len(task.inputs) > 1 else None
                manifest = transfer(
                    config, store, teacher=task.inputs[0], tree=tree, command=command
                )
        else:
            raise AssertionError(f"stage {task.stage!r} is registered but has no runner")
    except EaaError as exc:
        return CellOutcome(
            task.key,
            task.name,
            "failed",
            error=str(exc),
            wall_time_s=time.perf_counter() - started,
            host=host,
        )
    except Exception as exc:  # a bug in a stage: keep the traceback, let the sweep go on
        return CellOutcome(
            task.key,
            task.name,
            "failed",
            error=f"{type(exc).__name__}: {exc}",
            traceback=traceback.format_exc(),
            wall_time_s=time.perf_counter() - started,
            host=host,
        )
    return CellOutcome(
        task.key,
        task.name,
        "built",
        id=manifest.id,
        wall_time_s=time.perf_counter() - started,
        cpu_time_s=manifest.cpu_time_s,
        host=host,
    )


class _Cells:
    """Adapts an executor (:mod:`eaa_cli.stages.executors`) to cells: tasks in, outcomes out."""

    def __init__(self, pool: Any) -> None:
        self._pool = pool
        self.capacity = pool.capacity
        self._tasks: dict[str, CellTask] = {}

    def submit(self, task: CellTask) -> str:
        self._tasks[task.key] = task
        self._pool.submit(task.key, task)
        return task.key

    def wait(self) -> list[CellOutcome]:
        out = []
        for key, result in self._pool.wait():
            task = self._tasks.pop(key)
            if isinstance(result, BaseException):  # the worker died (killed, out of memory)
                one_line = isinstance(result, (WorkerDied, EaaError))  # a job's own check
                error = str(result) if one_line else _died(result)
                out.append(CellOutcome(task.key, task.name, "failed", error=error))
            else:
                out.append(result)
        return out

    def close(self) -> None:
        self._pool.close()


def _died(exc: BaseException) -> str:
    return f"the worker process died ({type(exc).__name__}: {exc})"


_CLUSTERS = {"ray": "Ray", "slurm": "SLURM"}
"""the executors whose workers may run on other machines -> how their docs name them"""


def _shared_store(executor: str) -> str:
    """The shared-filesystem requirement, as the executor's error messages state it."""
    return (
        f"with {_CLUSTERS.get(executor, executor)} the store must be on a filesystem that every "
        f"node mounts at the same path (see docs/{executor}.md)"
    )


@dataclass(frozen=True)
class SweepProgress:
    """What a sweep reports whenever a cell starts or ends (the CLI draws its bar from it)."""

    total: int
    """cells this sweep builds"""
    done: int
    """of them ended (built, failed or skipped)"""
    running: tuple[str, ...]
    """names of the cells being built"""
    failed: int
    skipped: int
    ended: CellOutcome | None = None
    """the cell that just ended, if any"""


@dataclass
class SweepReport:
    """How every cell of a sweep ended."""

    outcomes: dict[str, CellOutcome]
    """cell key -> outcome, for the cells this sweep tried (and those it skipped)"""
    plan: Plan
    wall_time_s: float
    executor: str
    jobs: int

    def count(self, status: OutcomeStatus) -> int:
        """Number of cells that ended with ``status``."""
        return sum(1 for o in self.outcomes.values() if o.status == status)

    @property
    def ok(self) -> bool:
        """True when no cell failed, was invalid or was blocked."""
        return self.count("failed") == 0 and not (
            self.plan.by_status("invalid") or self.plan.by_status("blocked")
        )


def run_plan(
    plan_: Plan,
    store: ArtifactStore,
    *,
    executor: ExecutorName = "local",
    jobs: int | None = None,
    address: str | None = None,
    slurm: SlurmConfig | None = None,
    progress: Callable[[SweepProgress], None] | None = None,
    command: Sequence[str] = (),
) -> SweepReport:
    """Build the cells ``plan_`` marks as to do, dependencies first; reuse the finished ones.

    ``executor="local"`` runs in this process with ``jobs=1`` and on a spawned process pool of
    ``jobs`` workers otherwise (default: all cores). ``executor="ray"`` submits Ray core tasks
    (``num_cpus=1`` each) to a local Ray instance or to the cluster at ``address``;
    ``executor="slurm"`` submits one submitit job per cell as ``slurm`` says (default: sbatch
    on this cluster, :data:`~eaa_cli.stages.executors.SLURM_JOBS` in flight). On a cluster the
    store root must be a path every node sees (a shared filesystem). Ready cells start longest
    first. A cell that fails is reported and the cells that read it are skipped; the others go
    on. Every built artefact gets its cell's alias in the store.

    Raises
    ------
    DependencyMissingError
        ``executor="ray"`` without Ray installed, ``executor="slurm"`` without submitit.
    ConfigError
        ``executor="slurm"`` without ``sbatch`` on a SLURM cluster, or a SLURM option submitit
        refuses (:func:`~eaa_cli.stages.executors.check_slurm`).
    """
    started = time.perf_counter()
    if executor not in EXECUTORS:
        raise ConfigError(f"'executor' must be one of {', '.join(EXECUTORS)}; got {executor!r}.")
    if jobs is not None and (not isinstance(jobs, int) or jobs < 1):
        raise ConfigError(f"'jobs' must be an int >= 1; got {jobs!r}.")
    if executor == "slurm":
        check_slurm(slurm or SlurmConfig())  # before the first alias is written
    todo = {pc.cell.key: pc for pc in plan_.by_status("todo")}
    outcomes: dict[str, CellOutcome] = {}
    ids: dict[str, str] = {  # a finished cell has its id
        k: pc.id for k, pc in plan_.cells.items() if pc.status == "finished" and pc.id is not None
    }
    _alias(store, [(pc.cell.alias, pc.id) for pc in plan_.by_status("finished")])
    root = str(Path(store.root).resolve())
    if not todo:
        return SweepReport(outcomes, plan_, time.perf_counter() - started, executor, jobs or 1)
    if plan_.by_status("todo")[0].estimate_s is None:
        estimate(plan_, store, jobs=jobs or 1)

    pool = _Cells(
        make_executor(
            run_cell,
            executor=executor,
            jobs=jobs,
            address=address,
            n_tasks=len(todo),
            slurm=slurm,
        )
    )
    running: dict[str, str] = {}
    waiting = dict(todo)
    n_failed = n_skipped = 0

    def report(ended: CellOutcome | None) -> None:
        if progress is not None:
            progress(
                SweepProgress(
                    total=len(todo),
                    done=len(outcomes),
                    running=tuple(running.values()),
                    failed=n_failed,
                    skipped=n_skipped,
                    ended=ended,
                )
            )

    def skip_dependents(key: str, why: str) -> None:
        nonlocal n_skipped
        for other in list(waiting.values()):
            # a cell that reads two failed cells (a run reads the teacher and its tree) is
            # skipped once, by whichever reaches it first
            if key in other.cell.deps and other.cell.key in waiting:
                del waiting[other.cell.key]
                outcomes[other.cell.key] = CellOutcome(
                    other.cell.key, other.cell.name, "skipped", error=why
                )
                n_skipped += 1
                report(outcomes[other.cell.key])
                skip_dependents(other.cell.key, why)

    try:
        report(None)
        while waiting or running:
            ready = [
                pc for pc in waiting.values() if all(d in ids for d in pc.cell.deps)
            ]  # plan order, then longest first
            ready.sort(key=lambda pc: -(pc.estimate_s or 0.0))
            for pc in ready[: max(0, pool.capacity - len(running))]:
                del waiting[pc.cell.key]
                task = CellTask(
                    key=pc.cell.key,
                    name=pc.cell.name,
                    stage=pc.cell.stage,
                    config=pc.cell.config,
                    inputs=tuple(ids[d] for d in pc.cell.deps),
                    store_root=root,
                    command=tuple(command),
                    executor=executor,
                )
                pool.submit(task)
                running[pc.cell.key] = pc.cell.name
                report(None)
            if not running:
                break  # nothing can start: unreachable, since dependents of failures are skipped
            for outcome in pool.wait():
                running.pop(outcome.key, None)
                outcome = _checked(outcome, todo[outcome.key], store, executor)
                outcomes[outcome.key] = outcome
                if outcome.status == "built":
                    assert outcome.id is not None, f"{outcome.name} was built without an id"
                    ids[outcome.key] = outcome.id
                    _alias(store, [(todo[outcome.key].cell.alias, outcome.id)])
                    report(outcome)
                else:
                    n_failed += 1
                    report(outcome)
                    skip_dependents(outcome.key, f"reads {outcome.name}, which failed")
    finally:
        pool.close()
    return SweepReport(
        outcomes, plan_, time.perf_counter() - started, executor, getattr(pool, "capacity", 1)
    )


def _checked(
    outcome: CellOutcome, pc: PlannedCell, store: ArtifactStore, executor: str
) -> CellOutcome:
    """A built cell must be visible in the driver's store under its predicted id."""
    if outcome.status != "built":
        return outcome
    if not store.exists(str(outcome.id)):
        return dataclasses.replace(
            outcome,
            status="failed",
            error=(
                f"built {outcome.id} on {outcome.host}, but it is not in {store.root} here; "
                f"{_shared_store(executor)}"
            ),
        )
    if outcome.id != pc.id:  # the id prediction drifted from the stage: a bug, worth a warning
        logger.warning(
            "%s: built %s but the plan predicted %s; dependents use the built id",
            outcome.name,
            outcome.id,
            pc.id,
        )
    return outcome


def _alias(store: ArtifactStore, pairs: Iterable[tuple[str | None, str | None]]) -> None:
    """Point each alias at its id unless it already does."""
    current = None
    for alias, target in pairs:
        if alias is None or target is None:
            continue
        if current is None:
            current = store.names()
        if current.get(alias) != target:
            try:
                store.set_name(alias, target)
            except ConfigError as exc:  # a cell name that is no valid alias: skip it
                logger.warning("no alias for %s: %s", target, exc)


def manifest_of(store: ArtifactStore, pc: PlannedCell) -> Manifest | None:
    """The finished artefact of a planned cell, if it is in the store."""
    if pc.id is None or not store.exists(pc.id):
        return None
    return store.resolve(pc.id)
