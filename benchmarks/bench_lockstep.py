"""Benchmark: teacher training against advised students, one and K at a time (issue 21's targets).

In one process and one run:

1. a COMA teacher on ``usar-4room`` for E episodes (``train-teacher``, its default evaluation):
   ``teacher_eps_per_s``;
2. its tree (two VIPER iterations, not timed);
3. one EAA-mistake student for E episodes, with the evaluation the pipelines use (20 greedy
   episodes every E // 200): ``advise_eps_per_s_k1``;
4. K such students (seeds 1..K) for E episodes each: ``advise_eps_per_s_k16`` counts every
   student's episodes. Lockstep runs (the K students stepped together, one batched forward pass)
   are not built yet, so the K students run one after another here and the JSON says
   ``"lockstep": false``; this is the baseline the lockstep work is measured against;
5. the event-logging overhead of the same advised training episodes, logged against not logged
   (``bench_advise.py``'s measurement: the median CPU-time ratio of ``--repeats`` pairs).

Targets (issue 21): ``advise_eps_per_s_k16 >= 0.5 * teacher_eps_per_s`` and
``logging_overhead <= 0.05``. Measure on an idle machine and report the load average.

Usage::

    .venv/bin/python benchmarks/bench_lockstep.py                  # E = 500, K = 16
    .venv/bin/python benchmarks/bench_lockstep.py --episodes 1000 --k 4

The last line is one JSON object.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402
from bench_advise import logging_overhead  # noqa: E402

from eaa_cli.stages.advise import AdviseConfig, advise  # noqa: E402
from eaa_cli.stages.distill import DistillConfig, distill  # noqa: E402
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher  # noqa: E402
from eaa_cli.store import ArtifactStore  # noqa: E402

ENV = "usar-4room"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=500, help="E: episodes per run")
    parser.add_argument("--k", type=int, default=16, help="K: students of the batch")
    parser.add_argument("--teacher-episodes", type=int, default=None, help="default: E")
    parser.add_argument("--repeats", type=int, default=7, help="logging overhead pairs")
    parser.add_argument("--store", default=None, help="default: a temporary store")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        store = ArtifactStore(args.store or tmp)
        n_teacher = args.teacher_episodes or args.episodes
        start = time.perf_counter()
        teacher = train_teacher(
            TrainTeacherConfig(env=ENV, episodes=n_teacher, seed=0), store, force=True
        )
        teacher_s = time.perf_counter() - start
        tree = distill(DistillConfig(iterations=2), teacher.id, store)

        def students(seeds: range) -> float:
            start = time.perf_counter()
            for seed in seeds:
                config = AdviseConfig(
                    method="eaa", heuristic="mistake", episodes=args.episodes, seed=seed
                )
                advise(config, teacher.id, tree.id, store, force=True)
            return time.perf_counter() - start

        k1_s = students(range(0, 1))
        k_s = students(range(1, 1 + args.k))
        cost = logging_overhead(
            store, teacher.id, tree.id, args.episodes, 0, "mistake", args.repeats
        )
    result = {
        "benchmark": "lockstep",
        "env": ENV,
        "episodes": args.episodes,
        "k": args.k,
        "lockstep": False,
        "teacher_eps_per_s": round(n_teacher / teacher_s, 1),
        "advise_eps_per_s_k1": round(args.episodes / k1_s, 1),
        f"advise_eps_per_s_k{args.k}": round(args.k * args.episodes / k_s, 1),
        "logging_overhead": round(cost["overhead"], 4),
        "logging_share_overhead": round(cost["share_overhead"], 4),
        "load_average": round(os.getloadavg()[0], 2),
    }
    print(
        f"teacher {result['teacher_eps_per_s']} episodes/s; EAA-mistake students: "
        f"K=1 {result['advise_eps_per_s_k1']} episodes/s, K={args.k} (one after another) "
        f"{result[f'advise_eps_per_s_k{args.k}']} episodes/s; logging overhead "
        f"{result['logging_overhead']:+.1%} (inside a logged run "
        f"{result['logging_share_overhead']:+.1%}; load average {result['load_average']})"
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
