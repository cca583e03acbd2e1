"""Benchmark: the internal model's µs per state, and the event-logging overhead of an advised run.

1. Internal model: the medic's internal model is grown from the explanations of every state the
   student meets in a short EAA run (so it holds the branches an advised student would have);
   then ``InternalModel.decide`` answers a batch of tree inputs (one numpy step per stored level)
   and ``decide_one`` answers them one at a time. Target: <= 5 µs per state, batched.
2. Logging overhead: the same ``early`` EAA training episodes (same seed, hence the same advice)
   with every event written to ``events.mcap`` versus no event log, in CPU time. The two run
   ``--repeats`` times as pairs, and the overhead is the median of the pairs' ratios: on a shared
   VM the speed of a core drifts by ±10 % within a minute, more than the cost measured, so with
   two CPUs the two runs of a pair run at the same time, each pinned to its own CPU (swapped at
   every pair); with one CPU, one after the other (the order alternates). The logged runs write
   and flush as the stages do (``EventWriter.end_episode`` after each episode). Target: <= 5 %
   overhead.

Usage::

    .venv/bin/python benchmarks/bench_advise.py                   # teacher-4room, tree-4room
    .venv/bin/python benchmarks/bench_advise.py --episodes 500 --store /tmp/astore

Without the named teacher and tree in the store, a 1000-episode teacher and a 2-iteration tree
are built in a temp store first (a few seconds). The last line is one JSON object.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import concurrent.futures  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import multiprocessing  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from eaa_cli.advising.heuristics import make_heuristic  # noqa: E402
from eaa_cli.advising.student import (  # noqa: E402
    METHODS,
    Student,
    StudentConfig,
    run_training_episode,
)
from eaa_cli.advising.teacher import Teacher  # noqa: E402
from eaa_cli.errors import ArtifactNotFoundError  # noqa: E402
from eaa_cli.events import EventWriter, WriterLog  # noqa: E402
from eaa_cli.learners.coma import ComaConfig  # noqa: E402
from eaa_cli.seeding import child_seed, make_rng  # noqa: E402
from eaa_cli.stages.advise import AdviseConfig  # noqa: E402
from eaa_cli.stages.distill import DistillConfig, distill, load_tree  # noqa: E402
from eaa_cli.stages.teachers import load_teacher, make_learner  # noqa: E402
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher  # noqa: E402
from eaa_cli.store import ArtifactStore  # noqa: E402
from eaa_cli.trees.memory import InternalModel  # noqa: E402
from eaa_cli.trees.paths import tree_inputs  # noqa: E402


def _inputs(store_dir: str, teacher: str, tree: str) -> tuple[ArtifactStore, str, str]:
    store = ArtifactStore(store_dir)
    try:
        load_teacher(store, teacher)
        load_tree(store, tree)
        return store, teacher, tree
    except ArtifactNotFoundError:
        tmp = ArtifactStore(tempfile.mkdtemp(prefix="bench-advise-"))
        m = train_teacher(TrainTeacherConfig(episodes=1000, eval_every=1000, eval_episodes=5), tmp)
        t = distill(
            DistillConfig(iterations=2, samples=1000, teacher_episodes=20, rollouts=10),
            m.id,
            tmp,
        )
        return tmp, m.id, t.id


def _setup(store, teacher_ref, tree_ref, seed, heuristic="early"):
    loaded = load_teacher(store, teacher_ref)
    tree = load_tree(store, tree_ref)
    env = loaded.make_env()
    agents = tuple(env.possible_agents)
    teacher = Teacher(
        network=loaded.learner,
        tree=tree.policy,
        heuristic=make_heuristic(
            heuristic,
            AdviseConfig(heuristic=heuristic).heuristic_config("4room"),  # the 4-room settings
            n_agents=len(agents),
        ),
        budget=10_000,
    )
    student = Student(
        learner=make_learner(env, ComaConfig(), child_seed(seed, "student")),
        agents=agents,
        method=METHODS.get("eaa"),
        n_features=tree.policy.n_features,
        n_actions=env.n_actions,
        input_mode=tree.policy.input_mode,
        config=StudentConfig(),
        tree_id=tree.manifest.id,
    )
    return env, teacher, student, tree.policy


def _train(
    env, teacher, student, episodes, seed, log, collect=None, end_episode=None, heuristic="early"
):
    clock = 0
    for j in range(episodes):
        student.learner.begin_training_episode()
        res = run_training_episode(
            env,
            student,
            teacher,
            episode_idx=j,
            seed=child_seed(seed, "train-env", j),
            rng=make_rng(seed, "train-act", j),
            heuristic=heuristic,
            log=log,
            clock=clock,
        )
        student.learner.update(res.batch)
        clock += res.length
        if end_episode is not None:
            end_episode()
        if collect is not None:
            collect(res.batch)
    return clock


def time_run(
    store, teacher, tree, episodes, seed, logged: bool, heuristic: str
) -> tuple[float, int]:
    """CPU seconds of ``episodes`` advised training episodes, logged or not; and the events."""
    env, t, s, _ = _setup(store, teacher, tree, seed, heuristic)
    with tempfile.TemporaryDirectory() as tmp:
        if logged:
            with EventWriter(Path(tmp) / "events.mcap", metadata={"bench": "1"}) as writer:
                log = WriterLog(writer)  # as the advise stage logs
                start = time.process_time()
                _train(
                    env,
                    t,
                    s,
                    episodes,
                    seed,
                    log,
                    end_episode=writer.end_episode,
                    heuristic=heuristic,
                )
                elapsed = time.process_time() - start
                n = writer.n_messages
        else:
            start = time.process_time()
            _train(env, t, s, episodes, seed, None, heuristic=heuristic)
            elapsed = time.process_time() - start
            n = 0
    return elapsed, n


class _TimedLog:
    """:class:`WriterLog` whose calls, and the writer's end of episode, add their wall time to
    ``seconds``: the logging's own share of a run, measured inside the run."""

    def __init__(self, writer: EventWriter) -> None:
        self.seconds = 0.0
        self._log, self._end = WriterLog(writer), writer.end_episode

    def _timed(self, fn, *args, **kwargs):
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - start

    def __call__(self, event, clock: int) -> None:
        self._timed(self._log, event, clock)

    def reuse(self, *args, **kwargs) -> None:
        self._timed(self._log.reuse, *args, **kwargs)

    def reject(self, *args, **kwargs) -> None:
        self._timed(self._log.reject, *args, **kwargs)

    def end_episode(self, *args, **kwargs) -> None:
        self._timed(self._end, *args, **kwargs)


def logging_share(store, teacher, tree, episodes, seed, heuristic: str) -> dict[str, float]:
    """The logging's time inside one logged run (every event call, every end of episode and the
    file's close) against the rest of that run: ``logged / (total - logged)`` estimates the
    overhead without comparing two runs, so the machine's drift between runs does not enter."""
    env, t, s, _ = _setup(store, teacher, tree, seed, heuristic)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        writer = EventWriter(Path(tmp) / "events.mcap", metadata={"bench": "1"}).open()
        log = _TimedLog(writer)
        _train(env, t, s, episodes, seed, log, end_episode=log.end_episode, heuristic=heuristic)
        log._timed(writer.close)
        total = time.perf_counter() - start
        n = writer.n_messages
    return {
        "share_overhead": log.seconds / (total - log.seconds),
        "share_us_per_event": log.seconds / max(1, n) * 1e6,
        "share_total_s": total,
    }


def _pinned_run(root, teacher, tree, episodes, seed, logged, heuristic, cpu) -> tuple[float, int]:
    """:func:`time_run` in a worker process pinned to CPU ``cpu``."""
    os.sched_setaffinity(0, {cpu})
    torch.set_num_threads(1)
    return time_run(ArtifactStore(root), teacher, tree, episodes, seed, logged, heuristic)


def logging_overhead(
    store, teacher, tree, episodes, seed, heuristic: str, repeats: int
) -> dict[str, float]:
    """The logging overhead: the median over ``repeats`` pairs (logged, not logged) of their
    CPU-time ratio minus 1; with the per-event cost and the median times.

    With two CPUs or more, the two runs of a pair run at the same time in two processes, each
    pinned to its own CPU, so that both see the same drift of the machine's speed. The CPUs need
    not be equally fast (on a VM they are not), so pairs come in couples with the CPUs swapped
    (``repeats`` is rounded up to even), and the overhead is the median over couples of the
    geometric mean of their two ratios, in which the two CPUs' speeds cancel. With one CPU the
    runs go one after the other (the order alternates) and the overhead is the median ratio.
    """
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    off, on, ratios, n_events = [], [], [], 0
    pool = (
        concurrent.futures.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn"))
        if len(cpus) >= 2
        else None
    )
    if pool is not None:
        repeats += repeats % 2
    try:
        for k in range(repeats):
            pair = {}
            if pool is not None:
                futures = {
                    logged: pool.submit(
                        _pinned_run,
                        str(store.root),
                        teacher,
                        tree,
                        episodes,
                        seed,
                        logged,
                        heuristic,
                        cpus[(k + int(logged)) % 2],
                    )
                    for logged in (False, True)
                }
                for logged, future in futures.items():
                    pair[logged], n = future.result()
                    n_events = max(n_events, n)
            else:
                for logged in (k % 2 == 0, k % 2 == 1):
                    pair[logged], n = time_run(
                        store, teacher, tree, episodes, seed, logged, heuristic
                    )
                    n_events = max(n_events, n)
            off.append(pair[False])
            on.append(pair[True])
            ratios.append(pair[True] / pair[False] - 1.0)
    finally:
        if pool is not None:
            pool.shutdown()
    off_s, on_s = statistics.median(off), statistics.median(on)
    shares = [logging_share(store, teacher, tree, episodes, seed, heuristic) for _ in range(3)]
    if pool is not None:  # couples of pairs with the CPUs swapped
        couples = [
            math.sqrt((1 + a) * (1 + b)) - 1 for a, b in zip(ratios[::2], ratios[1::2], strict=True)
        ]
        overhead = statistics.median(couples)
    else:
        overhead = statistics.median(ratios)
    return {
        "overhead": overhead,
        "us_per_event": (on_s - off_s) / max(1, n_events) * 1e6,
        "off_s": off_s,
        "on_s": on_s,
        "n_events": n_events,
        "concurrent_pairs": pool is not None,
        "share_overhead": statistics.median(x["share_overhead"] for x in shares),
        "share_us_per_event": statistics.median(x["share_us_per_event"] for x in shares),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--store", default="artifacts")
    parser.add_argument("--teacher", default="teacher-4room")
    parser.add_argument("--tree", default="tree-4room")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--heuristic", default="early", help="mistake logs the most (advice at every mistake)"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    store, teacher, tree = _inputs(args.store, args.teacher, args.tree)

    # --- 1. internal model: grow it from the explanations of the states of a short EAA run
    env, t, s, policy = _setup(store, teacher, tree, args.seed)
    states: list[np.ndarray] = []

    def collect(batch) -> None:
        prev = np.vstack([np.full((1, batch.actions.shape[1]), -1), batch.actions[:-1]])
        steps = np.arange(batch.n_steps)
        x = tree_inputs(
            batch.obs[:-1], prev, steps, n_actions=policy.n_actions, mode=policy.input_mode
        )
        states.append(x[:, 0])

    _train(env, t, s, 200, args.seed, None, collect)
    X = np.concatenate(states).astype(np.float32)
    medic = policy.trees[0]
    model = InternalModel(n_features=policy.n_features, agent="medic").fit(
        list(medic.explain(X[::2]))  # half the states: the other half includes unseen ones
    )
    X_big = np.tile(X, (max(1, 20000 // len(X)), 1))
    model.decide(X_big[:100])  # compile the arrays outside the timing
    reps = 20
    start = time.perf_counter()
    for _ in range(reps):
        actions, _ = model.decide(X_big)
    batched_us = (time.perf_counter() - start) / (reps * len(X_big)) * 1e6
    n_one = min(len(X), 5000)
    start = time.perf_counter()
    for x in X[:n_one]:
        model.decide_one(x)
    one_us = (time.perf_counter() - start) / n_one * 1e6
    decided = float(np.mean(actions != -1))
    print(
        f"internal model: {model.n_nodes} nodes (teacher tree {medic.node_count}), depth "
        f"{model.max_depth}; {len(X_big)} states: batched {batched_us:.3f} µs/state, one at a "
        f"time {one_us:.2f} µs/state; decided {decided:.1%}"
    )

    # --- 2. logging overhead on identical early runs
    cost = logging_overhead(
        store, teacher, tree, args.episodes, args.seed, args.heuristic, args.repeats
    )
    overhead, per_event_us, n_events = cost["overhead"], cost["us_per_event"], cost["n_events"]
    print(
        f"{args.heuristic} EAA, {args.episodes} episodes: logging off {cost['off_s']:.2f} s, "
        f"on {cost['on_s']:.2f} s of CPU "
        f"({n_events} events, {per_event_us:.1f} µs each) -> overhead {overhead:+.1%} (median of "
        f"{args.repeats} pairs); {args.episodes / cost['on_s']:.0f} episodes/s logged; "
        f"inside a logged run the logging takes {cost['share_overhead']:+.1%} "
        f"({cost['share_us_per_event']:.1f} µs per event)"
    )
    print(
        json.dumps(
            {
                "benchmark": "advise",
                "internal_model_nodes": model.n_nodes,
                "internal_model_batched_us_per_state": round(batched_us, 4),
                "internal_model_one_us_per_state": round(one_us, 3),
                "decided_fraction": round(decided, 4),
                "episodes": args.episodes,
                "heuristic": args.heuristic,
                "logging_off_s": round(cost["off_s"], 3),
                "logging_on_s": round(cost["on_s"], 3),
                "n_events": n_events,
                "logging_overhead": round(overhead, 4),
                "logging_us_per_event": round(per_event_us, 1),
                "logging_share_overhead": round(cost["share_overhead"], 4),
                "logging_share_us_per_event": round(cost["share_us_per_event"], 2),
                "episodes_per_s": round(args.episodes / cost["on_s"], 1),
            }
        )
    )


if __name__ == "__main__":
    main()
