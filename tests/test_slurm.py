"""The SLURM executor (submitit): options, results, exceptions, dead and cancelled jobs.

No SLURM cluster is needed: submitit's ``local`` cluster runs each job as a subprocess of this
machine (the same pickled task, result file and logs as on SLURM) and ``debug`` runs it in this
process. What is checked is behaviour: a task's value and its exception come back as they are,
threads are pinned as on the pool, a job that dies is a one-line WorkerDied naming its job and
log, closing cancels the jobs still running, the store key must reach the jobs, and bad options
are refused in one line before anything is submitted. The sweep through this executor (same ids
and bytes as the pool, failed cells, the CLI's errors) is in test_sweep.py.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pytest

from eaa_cli.errors import ConfigError, EaaError
from eaa_cli.stages import executors
from eaa_cli.stages.executors import (
    SlurmConfig,
    SlurmExecutor,
    WorkerDied,
    check_slurm,
    map_ordered,
    parse_slurm_options,
)
from eaa_cli.store import KEY_ENV

cloudpickle = pytest.importorskip("cloudpickle")  # submitit's own dependency
pytest.importorskip("submitit")
# the jobs run in fresh processes that cannot import this test module: send its functions whole
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def task(x: int) -> tuple[int, int, str | None]:
    """x * 10 and the threads this job runs on; 2 raises, 3 kills the job's process."""
    if x == 2:
        raise ConfigError("'x' must not be 2; got 2.")
    if x == 3:
        os._exit(7)
    import torch

    return x * 10, torch.get_num_threads(), os.environ.get("OMP_NUM_THREADS")


def sleeper(pid_file: str) -> None:
    Path(pid_file).write_text(str(os.getpid()))
    time.sleep(120)


def run_all(ex: SlurmExecutor, tasks: dict[str, object]) -> dict[str, object]:
    for key, t in tasks.items():
        ex.submit(key, t)
    out: dict[str, object] = {}
    while len(out) < len(tasks):
        out.update(ex.wait())
    return out


def test_options_parse_to_submitit_parameters() -> None:
    options = parse_slurm_options(
        ["partition=cpu", "time=120", "mail-type=END", "use_srun=false", "setup=module load x"]
    )
    assert options == (
        ("partition", "cpu"),
        ("time", 120),
        ("mail_type", "END"),
        ("use_srun", False),
        ("setup", "module load x"),
    )
    config = SlurmConfig(cluster="local", options=(*options, ("setup", "source venv")))
    assert config.parameters() == {
        "name": "eaa",
        "timeout_min": 240,
        "cpus_per_task": 1,
        "slurm_partition": "cpu",
        "slurm_time": 120,
        "slurm_mail_type": "END",
        "slurm_use_srun": False,
        "slurm_setup": ["module load x", "source venv"],  # a list option gathers its items
    }
    check_slurm(config)  # every key is one submitit knows


@pytest.mark.parametrize(
    ("items", "message"),
    [
        (["partition"], "--slurm-option 'partition' is not KEY=VALUE; pass e.g."),
        (["=cpu"], "--slurm-option '=cpu' is not KEY=VALUE"),
        (["partition="], "--slurm-option 'partition=' is not KEY=VALUE"),
        (["9lives=1"], "--slurm-option '9lives=1' is not KEY=VALUE"),
    ],
)
def test_bad_option_syntax_is_one_line(items: list[str], message: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_slurm_options(items)
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_unknown_options_and_bad_configs_are_refused() -> None:
    config = SlurmConfig(cluster="local", options=(("partiton", "cpu"),))
    with pytest.raises(ConfigError, match=r"^--slurm-option partiton: unknown SLURM parameter "):
        check_slurm(config)
    with pytest.raises(ConfigError, match="Did you mean 'partition'"):
        check_slurm(config)
    with pytest.raises(ConfigError, match=r"^'cluster' must be one of slurm, local, debug"):
        SlurmConfig(cluster="slrum")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^'timeout_min' must be an int >= 1; got 0\.$"):
        SlurmConfig(timeout_min=0)


def test_no_sbatch_names_the_fix(monkeypatch) -> None:
    monkeypatch.setattr(executors.shutil, "which", lambda name: None)
    with pytest.raises(ConfigError) as info:
        SlurmExecutor(task, 1, SlurmConfig(cluster="slurm"))
    assert str(info.value) == (
        "`sbatch` not found on the PATH; run on a SLURM login node, or pass --slurm-cluster "
        "local to run the jobs as subprocesses here"
    )


def test_local_jobs_return_values_exceptions_and_deaths(tmp_path) -> None:
    ex = SlurmExecutor(task, 2, SlurmConfig(cluster="local", folder=str(tmp_path / "logs")))
    assert ex.capacity == 2 and ex.folder.parent == tmp_path / "logs"
    try:
        out = run_all(ex, {"a": 0, "b": 2, "c": 3})
    finally:
        ex.close()
    assert out["a"] == (0, 1, "1")  # one torch thread and one BLAS thread, as on the pool
    # the task's own exception, not submitit's wrapper with a traceback text
    assert type(out["b"]) is ConfigError and str(out["b"]) == "'x' must not be 2; got 2."
    died = out["c"]
    assert isinstance(died, WorkerDied)
    line = str(died)
    assert line.startswith("submitit local job ") and "ended without a result; see its log " in line
    log = Path(line.rsplit(" ", 1)[1])
    assert log.parent == ex.folder and log.name.endswith("_0_log.err") and log.exists()
    assert "\n" not in line


def test_map_ordered_on_the_debug_cluster_keeps_task_order(tmp_path) -> None:
    slurm = SlurmConfig(cluster="debug", folder=str(tmp_path / "logs"))
    assert map_ordered(task, [1, 0], executor="slurm", slurm=slurm) == [(10, 1, "1"), (0, 1, "1")]
    with pytest.raises(ConfigError, match="'x' must not be 2"):  # re-raised once all ended
        map_ordered(task, [0, 2], executor="slurm", slurm=slurm)


@pytest.mark.parametrize("sigint", ["handled", "ignored"])
def test_close_cancels_the_running_jobs(tmp_path, sigint) -> None:
    """Also when the driver ignores SIGINT (nohup, a background shell): its local jobs inherit
    that, and submitit's cancel (a SIGINT) would not stop them."""
    ex = SlurmExecutor(sleeper, 1, SlurmConfig(cluster="local", folder=str(tmp_path / "logs")))
    pid_file = tmp_path / "job.pid"
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if sigint == "ignored" else None
    try:
        ex.submit("sleep", str(pid_file))
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    deadline = time.monotonic() + 60
    while not pid_file.exists():
        assert time.monotonic() < deadline, "the job did not start in 60 s"
        time.sleep(0.1)
    pid = int(pid_file.read_text())
    ex.close()
    deadline = time.monotonic() + 20
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        if time.monotonic() > deadline:
            os.kill(pid, 9)
            raise AssertionError("the job outlived close() by 20 s")
        time.sleep(0.1)


def test_a_job_without_the_drivers_store_key_fails_saying_so(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(KEY_ENV, "secret")
    ex = SlurmExecutor(task, 1, SlurmConfig(cluster="debug", folder=str(tmp_path / "logs")))
    monkeypatch.delenv(KEY_ENV)  # a debug job sees the environment at its submission
    [(_, result)] = run_all(ex, {"a": 0}).items()
    assert isinstance(result, EaaError)
    assert str(result).startswith(f"the job does not see the driver's {KEY_ENV}; let sbatch export")


def test_train_ltt_checks_slurm_before_any_work(tmp_path, cli, monkeypatch) -> None:
    monkeypatch.setattr(executors.shutil, "which", lambda name: None)
    args = ["train-ltt", "--teacher", "nosuch", "--executor", "slurm"]
    result = cli(*args, store=tmp_path / "store")
    assert result.exit_code == 2, result.output
    assert result.stderr.strip().startswith("error: `sbatch` not found on the PATH;")
    assert "Traceback" not in result.output and not (tmp_path / "store").exists()
    result = cli(*args, "--slurm-cluster", "local", "--slurm-option", "mem", store=tmp_path / "s")
    assert result.exit_code == 2
    assert result.stderr.strip() == (
        "error: --slurm-option 'mem' is not KEY=VALUE; pass e.g. --slurm-option partition=cpu or "
        "--slurm-option time=120"
    )
    # the teacher is looked up only once the executor's options passed
    result = cli(*args, "--slurm-cluster", "local", store=tmp_path / "s")
    assert result.exit_code == 1 and "no artefact 'nosuch'" in result.stderr
