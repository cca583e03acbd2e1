"""Where independent tasks run: in this process, on a spawned local process pool, as Ray tasks, or
as SLURM jobs.

The sweep builds its cells here (:mod:`eaa_cli.sweep`) and Learn to Teach runs the 2m student
sessions of an iteration here (:mod:`eaa_cli.stages.train_ltt`); the module sits under ``stages/``
because both users are on that layer of the import order (STYLE.md §7 rule 1). Four executors
share one small interface (:class:`Executor`): ``submit(key, task)``, ``wait()`` (the tasks that
ended since the last call, at least one) and ``close()``; :meth:`Executor.map_ordered` runs a
batch and returns the results in task order, whatever order they finished in.

=========  ===============================================================================
executor   what runs the task
=========  ===============================================================================
serial     this process, when the caller waits for it (``jobs=1``)
local      a spawned ``ProcessPoolExecutor``; each worker pins BLAS and torch to one thread
ray        Ray core tasks with ``num_cpus=1``, on a local instance or the cluster at ``address``
slurm      one submitit job per task (``cpus_per_task=1``): sbatch on a SLURM cluster, or
           submitit's local subprocesses or in-process debug mode (:class:`SlurmConfig`)
=========  ===============================================================================

Every task function is expected to pin threads itself as well (the stages are
``@single_threaded``), so the same task gives the same bytes under every executor and job count.
On a pool, a task that raises hands its exception back as its result (``wait``) and a worker
that dies (killed, out of memory) becomes a :class:`WorkerDied` result; the serial executor lets
the exception propagate.

Reads and writes nothing itself, except the SLURM executor: submitit keeps each job's script,
pickled task and result, and logs under :attr:`SlurmConfig.folder`.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import difflib
import hashlib
import logging
import multiprocessing
import os
import pickle
import re
import shutil
import signal
import socket
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Literal, Protocol

from eaa_cli.errors import ConfigError, DependencyMissingError, EaaError, first_line
from eaa_cli.store import KEY_ENV

__all__ = [
    "EXECUTORS",
    "ExecutorName",
    "Executor",
    "AnyExecutor",
    "WorkerDied",
    "SerialExecutor",
    "PoolExecutor",
    "RayExecutor",
    "SLURM_CLUSTERS",
    "SlurmCluster",
    "SlurmOptionValue",
    "SlurmConfig",
    "SlurmExecutor",
    "parse_slurm_options",
    "check_slurm",
    "pin_threads",
    "make_executor",
    "open_executor",
    "map_ordered",
    "usable_cpus",
]

logger = logging.getLogger(__name__)

ExecutorName = Literal["local", "ray", "slurm"]
EXECUTORS: tuple[str, ...] = ("local", "ray", "slurm")
"""The executor names a user may pass (``local`` with one job runs serially in this process)."""


class WorkerDied(Exception):
    """The process (or Ray worker) running a task died before returning a result."""


def pin_threads() -> None:
    """Worker initialiser: one BLAS and one torch thread (the stages pin again per call)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(limits=1)


def _init_worker(parent_pid: int) -> None:
    """Pool worker initialiser: :func:`pin_threads`, and a watchdog that ends the worker once
    the process that started it is gone (a driver killed with SIGKILL cannot stop its pool; a
    worker it leaves would run on for the length of a cell, holding the driver's stdout)."""
    pin_threads()
    _exit_with_parent(parent_pid)


def _exit_with_parent(parent_pid: int) -> None:
    """End this process once ``parent_pid`` is no longer its parent (a watchdog thread)."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)  # like a kill: the store's temp build dir is debris for `eaa artifacts gc`

    threading.Thread(target=watch, name="eaa-parent-watchdog", daemon=True).start()


def _died(exc: BaseException) -> WorkerDied:
    return WorkerDied(f"the worker process died ({type(exc).__name__}: {exc})")


class Executor(Protocol):
    """Runs ``fn(task)`` for submitted tasks; ``capacity`` tasks at once."""

    capacity: int

    def submit(self, key: str, task: Any) -> None:
        """Queue ``fn(task)`` under ``key`` (unique among the tasks not yet returned by wait)."""
        ...

    def wait(self) -> list[tuple[str, Any]]:
        """Block until at least one task ended; ``(key, result)`` for each that did. A task that
        raised returns its exception, a dead worker a :class:`WorkerDied`."""
        ...

    def close(self) -> None:
        """Cancel what has not started and release the workers."""
        ...

    def map_ordered(
        self, tasks: Sequence[Any], *, on_done: Callable[[int, Any], None] | None = None
    ) -> list[Any]:
        """``[fn(t) for t in tasks]`` on this executor, in task order (see :func:`map_ordered`)."""
        ...


class _SubmitWait(Protocol):
    """What :class:`_MapMixin` needs of the executor it is mixed into."""

    def submit(self, key: str, task: Any) -> None: ...

    def wait(self) -> list[tuple[str, Any]]: ...


class _MapMixin:
    """:meth:`Executor.map_ordered` on top of ``submit`` / ``wait``."""

    def map_ordered(
        self: _SubmitWait,
        tasks: Sequence[Any],
        *,
        on_done: Callable[[int, Any], None] | None = None,
    ) -> list[Any]:
        """Run every task and return the results in task order.

        ``on_done(index, result)`` is called as each task ends (in completion order). The first
        failed task, in task order, raises its exception once every task has ended.
        """
        results: dict[int, Any] = {}
        for idx, task in enumerate(tasks):
            self.submit(str(idx), task)
        while len(results) < len(tasks):
            for key, result in self.wait():
                results[int(key)] = result
                if on_done is not None and not isinstance(result, BaseException):
                    on_done(int(key), result)
        ordered = [results[i] for i in range(len(tasks))]
        for result in ordered:
            if isinstance(result, BaseException):
                raise result
        return ordered


class SerialExecutor(_MapMixin):
    """Runs each task in this process when the caller waits for it."""

    capacity = 1

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self._fn = fn
        self._queue: list[tuple[str, Any]] = []

    def submit(self, key: str, task: Any) -> None:
        """Queue the task; it runs at the next :meth:`wait`."""
        self._queue.append((key, task))

    def wait(self) -> list[tuple[str, Any]]:
        """Run the oldest queued task. Unlike the pools, an exception it raises propagates here
        at once (the traceback stays whole)."""
        key, task = self._queue.pop(0)
        return [(key, self._fn(task))]

    def close(self) -> None:
        """Forget the queued tasks."""
        self._queue.clear()


class PoolExecutor(_MapMixin):
    """A spawned process pool of ``jobs`` workers, one BLAS/torch thread each."""

    def __init__(self, fn: Callable[[Any], Any], jobs: int) -> None:
        self._fn = fn
        self.capacity = jobs
        self._pool = cf.ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(os.getpid(),),
        )
        self._futures: dict[cf.Future[Any], str] = {}

    def submit(self, key: str, task: Any) -> None:
        """Send the task to a worker (``fn`` and ``task`` must pickle)."""
        self._futures[self._pool.submit(self._fn, task)] = key

    def wait(self) -> list[tuple[str, Any]]:
        """The tasks that ended (at least one)."""
        done, _ = cf.wait(list(self._futures), return_when=cf.FIRST_COMPLETED)
        out: list[tuple[str, Any]] = []
        for future in done:
            key = self._futures.pop(future)
            try:
                out.append((key, future.result()))
            except cf.process.BrokenProcessPool as exc:  # the worker died (killed, OOM)
                out.append((key, _died(exc)))
            except Exception as exc:  # the task raised: its exception, unpickled
                out.append((key, exc))
        return out

    def close(self) -> None:
        """Cancel what has not started; wait for the running tasks."""
        self._pool.shutdown(wait=True, cancel_futures=True)


RAY_CONNECT_TIMEOUT_S = 5.0
"""how long :func:`check_reachable` waits for a Ray head to accept a TCP connection"""


def check_reachable(address: str, timeout: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Raise EaaError unless ``host:port`` (a Ray head's GCS address; ``ray://host:port`` for a
    Ray client) accepts a TCP connection within ``timeout`` seconds. ``auto`` and addresses
    without a port are left to Ray."""
    target = address.split("://", 1)[-1]
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise EaaError(
            f"cannot reach the Ray cluster at {address!r} ({exc.strerror or exc}); start it with "
            "`ray start --head` or check --address"
        ) from None


class RayExecutor(_MapMixin):
    """Ray core tasks, ``num_cpus=1`` each, on a local instance or the cluster at ``address``.

    Raises
    ------
    DependencyMissingError : Ray is not installed.
    EaaError : the cluster at ``address`` cannot be reached.
    """

    def __init__(self, fn: Callable[[Any], Any], jobs: int | None, address: str | None) -> None:
        if address is not None:
            check_reachable(address)
        try:
            import ray
        except ImportError:
            raise DependencyMissingError(
                "Ray is not installed; install the [ray] extra (`pip install -e '.[ray]'`) or use "
                "--executor local"
            ) from None
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "logging_level": logging.WARNING,
                "configure_logging": True,
            }
            if address is None:
                kwargs["num_cpus"] = jobs or os.cpu_count() or 1
            if os.environ.get(KEY_ENV):  # the workers sign and check manifests as the driver does
                kwargs["runtime_env"] = {"env_vars": {KEY_ENV: os.environ[KEY_ENV]}}
            try:
                ray.init(address=address, **kwargs)
            except ConnectionError as exc:
                raise EaaError(
                    f"cannot reach the Ray cluster at {address!r} ({exc}); start it with "
                    "`ray start --head` or check --address"
                ) from None
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.capacity = max(1, jobs or cpus)
        self._remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        self._refs: dict[Any, str] = {}

    def submit(self, key: str, task: Any) -> None:
        """Submit the task to the cluster."""
        self._refs[self._remote.remote(task)] = key

    def wait(self) -> list[tuple[str, Any]]:
        """The tasks that ended (one at a time)."""
        done, _ = self._ray.wait(list(self._refs), num_returns=1)
        out: list[tuple[str, Any]] = []
        for ref in done:
            key = self._refs.pop(ref)
            try:
                out.append((key, self._ray.get(ref)))
            except self._ray.exceptions.RayTaskError as exc:  # the task raised
                cause = exc.as_instanceof_cause()
                out.append((key, cause if isinstance(cause, BaseException) else exc))
            except Exception as exc:  # worker crash, node lost
                out.append((key, _died(exc)))
        return out

    def close(self) -> None:
        """Cancel the pending tasks; shut Ray down if this executor started it."""
        for ref in self._refs:
            self._ray.cancel(ref, force=True)
        self._refs.clear()
        if self._started:
            self._ray.shutdown()


# --- SLURM (submitit) ---------------------------------------------------------------------------

SlurmCluster = Literal["slurm", "local", "debug"]
SLURM_CLUSTERS: tuple[str, ...] = ("slurm", "local", "debug")
"""where ``executor="slurm"`` runs its jobs: ``slurm`` (sbatch), ``local`` (submitit's
subprocesses on this machine), ``debug`` (in this process, one job at a time)"""

SLURM_JOBS = 64
"""jobs in flight on a SLURM cluster when ``jobs`` is not given"""

SLURM_POLL_S = 1.0
"""how often :meth:`SlurmExecutor.wait` looks for finished jobs (submitit reads a result file;
it asks ``sacct`` about jobs without one at most once a minute)"""

SlurmOptionValue = str | int | bool
"""the value of one extra sbatch parameter (:attr:`SlurmConfig.options`)"""

_LIST_OPTIONS = frozenset({"setup", "teardown", "srun_args"})
"""submitit parameters that take a list: each ``KEY=VALUE`` adds one item"""
_OPTION_KEY = re.compile(r"[a-z][a-z0-9_]*")


@dataclass(frozen=True, kw_only=True)
class SlurmConfig:
    """How ``executor="slurm"`` submits its jobs, through submitit's ``AutoExecutor``."""

    cluster: SlurmCluster = "slurm"
    """``slurm``: sbatch on this SLURM cluster; ``local``: submitit's subprocesses on this
    machine; ``debug``: in this process, one job at a time"""
    folder: str = "eaa-slurm-logs"
    """submitit's folder for the jobs' scripts, pickled tasks and results, and logs (relative to
    the working directory), in one subfolder ``<UTC time>-<pid>`` per executor; on a cluster it
    must be on a filesystem the compute nodes mount"""
    options: tuple[tuple[str, SlurmOptionValue], ...] = ()
    """extra sbatch parameters for every job as (submitit name, value) pairs, e.g.
    ``(("partition", "cpu"), ("time", 120))``; see :func:`parse_slurm_options`"""
    timeout_min: int = 240
    """each job's time limit in minutes (4 h; the longest paper cell, the 14-room Learn to
    Teach teacher, is priced at 1.7 h); ``time`` in ``options`` overrides it on SLURM"""
    job_name: str = "eaa"
    """the jobs' name in ``squeue``"""

    def __post_init__(self) -> None:
        if self.cluster not in SLURM_CLUSTERS:
            raise ConfigError(
                f"'cluster' must be one of {', '.join(SLURM_CLUSTERS)}; got {self.cluster!r}."
            )
        timeout = self.timeout_min
        if isinstance(timeout, bool) or not isinstance(timeout, int) or timeout < 1:
            raise ConfigError(f"'timeout_min' must be an int >= 1; got {timeout!r}.")
        if not self.job_name:
            raise ConfigError("'job_name' must be a non-empty string; got ''.")
        for key, _ in self.options:
            if not isinstance(key, str) or not _OPTION_KEY.fullmatch(key):
                raise ConfigError(
                    f"'options' keys must be submitit parameter names such as 'partition'; "
                    f"got {key!r}."
                )

    @property
    def default_jobs(self) -> int:
        """Jobs in flight without ``jobs``: :data:`SLURM_JOBS` on SLURM, the usable cores with
        ``local``, one with ``debug``."""
        return {"slurm": SLURM_JOBS, "local": usable_cpus(), "debug": 1}[self.cluster]

    def parameters(self) -> dict[str, Any]:
        """The keyword arguments of submitit's ``AutoExecutor.update_parameters``: one CPU, the
        job name and time limit, and each option as ``slurm_<name>`` (ignored off SLURM)."""
        out: dict[str, Any] = {
            "name": self.job_name,
            "timeout_min": self.timeout_min,
            "cpus_per_task": 1,
        }
        for key, value in self.options:
            if key in _LIST_OPTIONS:
                out.setdefault(f"slurm_{key}", []).append(str(value))
            else:
                out[f"slurm_{key}"] = value
        return out


def parse_slurm_options(items: Sequence[str]) -> tuple[tuple[str, SlurmOptionValue], ...]:
    """``["partition=cpu", "time=120"]`` -> ``(("partition", "cpu"), ("time", 120))``.

    Keys are submitit's names for sbatch parameters (``mail-type`` may be written for
    ``mail_type``); integers and ``true``/``false`` become numbers and booleans, the rest stays
    text. Whether submitit knows a key is checked by :func:`check_slurm`.

    Raises
    ------
    ConfigError : an item is not ``KEY=VALUE``.
    """
    out: list[tuple[str, SlurmOptionValue]] = []
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip().lower().replace("-", "_")
        if not sep or not _OPTION_KEY.fullmatch(key) or not raw.strip():
            raise ConfigError(
                f"--slurm-option {item!r} is not KEY=VALUE; pass e.g. --slurm-option "
                "partition=cpu or --slurm-option time=120"
            )
        raw = raw.strip()
        value: SlurmOptionValue = raw
        if re.fullmatch(r"[0-9]+", raw):
            value = int(raw)
        elif raw.lower() in ("true", "false"):
            value = raw.lower() == "true"
        out.append((key, value))
    return tuple(out)


def check_slurm(config: SlurmConfig) -> ModuleType:
    """Check, before any work, that ``config`` can submit jobs here; return submitit.

    Raises
    ------
    DependencyMissingError : submitit is not installed.
    ConfigError : ``cluster="slurm"`` without ``sbatch`` or ``srun`` on the PATH, or an option
        submitit does not know.
    """
    try:
        import submitit
    except ImportError:
        raise DependencyMissingError(
            "submitit is not installed; install the [slurm] extra (`pip install -e '.[slurm]'`) "
            "or use --executor local"
        ) from None
    if config.cluster == "slurm":
        for tool in ("sbatch", "srun"):
            if shutil.which(tool) is None:
                raise ConfigError(
                    f"`{tool}` not found on the PATH; run on a SLURM login node, or pass "
                    "--slurm-cluster local to run the jobs as subprocesses here"
                )
    # the names AutoExecutor itself checks slurm_* parameters against (a dict one is left out)
    known = sorted(submitit.SlurmExecutor._valid_parameters() - {"additional_parameters"})
    for key, _ in config.options:
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"--slurm-option {key}: unknown SLURM parameter {key!r}.{hint} Valid: "
                f"{', '.join(known)}"
            )
    return submitit


def _key_digest() -> str | None:
    """A digest of this process's store signing key, if any (the key itself stays here)."""
    key = os.environ.get(KEY_ENV)
    return hashlib.sha256(key.encode()).hexdigest()[:16] if key else None


@dataclass(frozen=True)
class _Raised:
    """What a SLURM job returns when its task raised: the exception itself (submitit would keep
    only its traceback text) and that text."""

    exc: BaseException
    trace: str


@dataclass(frozen=True)
class _SlurmTask:
    """A submitit job's entry point: the store key must have arrived, threads are pinned as on
    the pool (:func:`pin_threads`), then ``fn(task)``; an exception comes back as a value."""

    fn: Callable[[Any], Any]
    key_digest: str | None
    """:func:`_key_digest` of the driver: the job must see the same ``EAA_STORE_KEY``"""
    local: bool = False
    """a job of submitit's local cluster: it ends with the controller process that started it
    (so that :meth:`SlurmExecutor.close` can stop it even where SIGINT is ignored)"""

    def __call__(self, task: Any) -> Any:
        if self.local:
            _exit_with_parent(os.getppid())
        try:
            if _key_digest() != self.key_digest:
                raise EaaError(
                    f"the job does not see the driver's {KEY_ENV}; let sbatch export the "
                    "driver's environment (its default: unset SBATCH_EXPORT) and do not set "
                    f"{KEY_ENV} in the nodes' shell startup files"
                    if self.key_digest
                    else f"the job has {KEY_ENV} set but the driver does not; set the same key "
                    "for the driver, or unset it in the nodes' shell startup files"
                )
            pin_threads()
            return self.fn(task)
        except Exception as exc:
            trace = traceback.format_exc()
            try:  # it must survive the trip back (an exception with extra __init__ arguments)
                pickle.loads(pickle.dumps(exc))
            except Exception:
                exc = RuntimeError(f"{type(exc).__name__}: {exc}")
            return _Raised(exc, trace)


LOCAL_CANCEL_WAIT_S = 3.0
"""how long :meth:`SlurmExecutor.close` waits for a cancelled local job before killing it"""


class SlurmExecutor(_MapMixin):
    """One submitit job per task (``cpus_per_task=1``), ``jobs`` in flight; see
    :class:`SlurmConfig` for the cluster, the log folder and extra sbatch parameters.

    Each job pins BLAS and torch to one thread before the task runs, as the pool's workers do,
    so the results are the same bytes. The workers get the driver's environment (``sbatch``
    exports it by default; the local cluster inherits it), so ``EAA_STORE_KEY`` reaches them;
    a job that does not see the driver's key fails with a message saying so.

    Raises
    ------
    DependencyMissingError : submitit is not installed.
    ConfigError : no ``sbatch`` with ``cluster="slurm"``, or an option submitit refuses.
    """

    def __init__(self, fn: Callable[[Any], Any], jobs: int | None, config: SlurmConfig) -> None:
        submitit = check_slurm(config)
        self._submitit = submitit
        self.config = config
        self.capacity = jobs or config.default_jobs
        # one folder per executor, so a local job whose pid repeats never meets an old result
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        self.folder = Path(config.folder).absolute() / f"{stamp}-{os.getpid()}"
        """where this executor's jobs keep their files (``<job id>_0_log.err`` and the rest)"""
        self._executor = submitit.AutoExecutor(folder=self.folder, cluster=config.cluster)
        try:
            self._executor.update_parameters(**config.parameters())
        except (ValueError, NameError, TypeError, AssertionError) as exc:
            raise ConfigError(
                f"--slurm-option: submitit refused the parameters ({first_line(exc)})"
            ) from None
        self._task = _SlurmTask(fn, _key_digest(), local=config.cluster == "local")
        self._jobs: dict[str, Any] = {}
        self._refused: list[tuple[str, Any]] = []
        logger.info("submitit %s jobs; logs in %s", config.cluster, self.folder)

    def submit(self, key: str, task: Any) -> None:
        """Submit the task as one job (``fn`` and ``task`` must pickle). A submission sbatch
        refuses becomes a :class:`WorkerDied` result of the next :meth:`wait`."""
        try:
            job = self._executor.submit(self._task, task)
        except self._submitit.core.utils.FailedJobError as exc:  # sbatch exited with an error
            why = f"sbatch refused the job ({_last_line(exc)}); check --slurm-option"
            self._refused.append((key, WorkerDied(why)))
            return
        logger.debug("task %s is job %s", key, job.job_id)
        self._jobs[key] = job

    def wait(self) -> list[tuple[str, Any]]:
        """The jobs that ended (at least one), polled every :data:`SLURM_POLL_S` seconds."""
        assert self._jobs or self._refused, "wait() with no job in flight"
        while True:
            out, self._refused = self._refused, []
            for key, job in list(self._jobs.items()):
                if job.done():
                    del self._jobs[key]
                    out.append((key, self._result(job)))
            if out:
                return out
            time.sleep(SLURM_POLL_S)

    def _result(self, job: Any) -> Any:
        """A finished job's result: the task's value or exception, or :class:`WorkerDied`."""
        utils = self._submitit.core.utils
        if self.config.cluster == "local" and not job.paths.result_pickle.exists():
            return self._died(job)  # its process has ended (submitit would wait 15 s for NFS)
        try:
            value = job.result()
        except utils.FailedJobError as exc:  # it failed outside the task (unpickling, imports)
            return self._died(job, _last_line(exc))
        except utils.UncompletedJobError:  # killed, timed out, out of memory: no result
            return self._died(job, f"state {job.state}" if self.config.cluster == "slurm" else "")
        if isinstance(value, _Raised):
            logger.debug("job %s raised:\n%s", job.job_id, value.trace)
            return value.exc
        return value

    def _died(self, job: Any, why: str = "") -> WorkerDied:
        cluster = self.config.cluster
        what = "SLURM job" if cluster == "slurm" else f"submitit {cluster} job"
        why = f" ({why})" if why else ""
        return WorkerDied(
            f"{what} {job.job_id} ended without a result{why}; see its log {job.paths.stderr}"
        )

    def close(self) -> None:
        """Cancel the jobs still queued or running.

        A local job is sent SIGINT (submitit's cancel); one still running after
        :data:`LOCAL_CANCEL_WAIT_S` (its controller inherited an ignored SIGINT, as under
        ``nohup`` or a background shell) has its controller killed, and the job, which watches
        its controller, ends with it.
        """
        jobs = list(self._jobs.values())
        for job in jobs:
            if self.config.cluster != "slurm" or not job.done():  # scancel on a finished job
                job.cancel(check=False)  # would complain on stderr
        if self.config.cluster == "local":
            deadline = time.monotonic() + LOCAL_CANCEL_WAIT_S
            while any(not job.done() for job in jobs) and time.monotonic() < deadline:
                time.sleep(0.1)
            for job in jobs:
                if not job.done():  # a local job's id is its controller's pid
                    with contextlib.suppress(ProcessLookupError, ValueError):
                        os.kill(int(job.job_id), signal.SIGKILL)
        self._jobs.clear()
        self._refused.clear()


def _last_line(exc: BaseException) -> str:
    """The exception line of a submitit error's traceback text (or its last line)."""
    text = str(exc)
    parts = text.split("-" * 22)
    body = parts[1] if len(parts) >= 3 else text
    lines = [line.strip() for line in body.strip().splitlines() if line.strip()]
    return lines[-1] if lines else type(exc).__name__


def _check(executor: str, jobs: int | None) -> None:
    if executor not in EXECUTORS:
        raise ConfigError(f"'executor' must be one of {', '.join(EXECUTORS)}; got {executor!r}.")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ConfigError(f"'jobs' must be an int >= 1; got {jobs!r}.")


AnyExecutor = SerialExecutor | PoolExecutor | RayExecutor | SlurmExecutor
"""what :func:`make_executor` returns (each implements :class:`Executor`)"""


def make_executor(
    fn: Callable[[Any], Any],
    *,
    executor: ExecutorName = "local",
    jobs: int | None = None,
    address: str | None = None,
    n_tasks: int | None = None,
    slurm: SlurmConfig | None = None,
) -> AnyExecutor:
    """The executor that runs ``fn``: ``local`` with one job (``jobs`` or the cores this process
    may use, capped at ``n_tasks``) is serial, with more a process pool; ``ray`` is Ray;
    ``slurm`` submits one job per task as ``slurm`` says (default :class:`SlurmConfig`).

    Raises
    ------
    ConfigError : an unknown executor or ``jobs < 1``; for ``slurm``, see :func:`check_slurm`.
    DependencyMissingError : ``ray`` without Ray installed, ``slurm`` without submitit.
    """
    _check(executor, jobs)
    if executor == "ray":
        return RayExecutor(fn, jobs, address)
    if executor == "slurm":
        return SlurmExecutor(fn, jobs, slurm or SlurmConfig())
    n = jobs or usable_cpus()
    if n_tasks is not None:
        n = min(n, max(1, n_tasks))
    return SerialExecutor(fn) if n == 1 else PoolExecutor(fn, n)


def usable_cpus() -> int:
    """The CPUs this process may run on: its affinity mask where the OS has one (Linux), else
    the machine's count."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


@contextlib.contextmanager
def open_executor(
    fn: Callable[[Any], Any],
    *,
    executor: ExecutorName = "local",
    jobs: int | None = None,
    address: str | None = None,
    n_tasks: int | None = None,
    slurm: SlurmConfig | None = None,
) -> Iterator[AnyExecutor]:
    """:func:`make_executor` as a context manager that closes it (several batches, one pool)."""
    pool = make_executor(
        fn, executor=executor, jobs=jobs, address=address, n_tasks=n_tasks, slurm=slurm
    )
    try:
        yield pool
    finally:
        pool.close()


def map_ordered(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    *,
    executor: ExecutorName = "local",
    jobs: int | None = None,
    address: str | None = None,
    on_done: Callable[[int, Any], None] | None = None,
    slurm: SlurmConfig | None = None,
) -> list[Any]:
    """``[fn(t) for t in tasks]``, run on ``executor`` (``slurm``: how, for ``executor="slurm"``),
    results in task order.

    The results do not depend on the executor or the job count as long as ``fn`` is a pure
    function of its task (seeded, single-threaded). ``on_done(index, result)`` is called as each
    task ends. The first task (in task order) that raised re-raises here, after all have ended.

    Examples
    --------
    >>> map_ordered(abs, [-2, 3, -1], jobs=1)
    [2, 3, 1]
    """
    with open_executor(
        fn, executor=executor, jobs=jobs, address=address, n_tasks=len(tasks), slurm=slurm
    ) as pool:
        return pool.map_ordered(tasks, on_done=on_done)
