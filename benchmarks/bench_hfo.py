"""HFO 2v2 simulator speed benchmark: cycles/s and episodes/s, single process.

Two policies through the array path (``HfoEnv.reset_arrays`` / ``step_arrays``, one call = one
server cycle for both learners, finished trials restarted): (a) uniformly random among the legal
actions (SHOOT / DRIBBLE / PASS when kickable, else the driver's MOVE), (b) always DRIBBLE when
kickable. Target on the 2-core reference machine: >= 20,000 cycles/s (the spec's floor,
spec/hfo_simulator.md §7.3 e, is 2,000). The random draws are made before the timed loop.

BLAS threads are pinned to 1 before numpy is imported, the seed is fixed, and each measurement
is preceded by a warm-up. Every repeat replays the same trajectory; the best repeat is reported
(the least disturbed by other processes). ``--profile`` prints a cProfile summary per policy
(one untimed run) before the table. The last line printed is one JSON object.

    .venv/bin/python benchmarks/bench_hfo.py [--cycles N] [--seed S] [--repeat R] [--profile]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import pstats  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

from eaa_cli.envs import make  # noqa: E402
from eaa_cli.envs.hfo import DRIBBLE, MOVE  # noqa: E402
from eaa_cli.seeding import child_seed, make_rng  # noqa: E402

TARGET_CYCLES_PER_S = 20_000


def make_runner(policy: str, seed: int) -> Callable[[list[list[int]]], int]:
    """A function running one cycle per row of ``choices`` (each learner's SHOOT / DRIBBLE /
    PASS pick when kickable, used by the random policy) from the seeded reset; returns the
    number of finished episodes. The same choices replay the same trajectory."""
    env = make("hfo-2v2")

    def run(choices: list[list[int]]) -> int:
        _, masks = env.reset_arrays(child_seed(seed, policy))
        episodes = 0
        for row in choices:
            actions = [
                MOVE if masks[i, MOVE] else (row[i] if policy == "random" else DRIBBLE)
                for i in (0, 1)
            ]
            _, masks, _, terminated, truncated, _ = env.step_arrays(actions)
            if terminated or truncated:
                episodes += 1
                _, masks = env.reset_arrays()
        return episodes

    return run


def cycles_per_s(
    policy: str, n_cycles: int, seed: int, repeat: int = 1
) -> tuple[float, float, int]:
    """(cycles/s, episodes/s, episodes) of ``n_cycles`` cycles under ``policy``, best of
    ``repeat`` timed runs."""
    run = make_runner(policy, seed)
    rng = make_rng(seed, "bench-hfo", policy)  # drawn before the timed loop
    warm_up = rng.integers(0, 3, (min(2_000, n_cycles), 2)).tolist()
    choices = rng.integers(0, 3, (n_cycles, 2)).tolist()
    run(warm_up)
    best = float("inf")
    episodes = 0
    for _ in range(repeat):
        start = time.perf_counter()
        episodes = run(choices)
        best = min(best, time.perf_counter() - start)
    return n_cycles / best, episodes / best, episodes


def profile(policy: str, n_cycles: int, seed: int, top: int = 25) -> str:
    """cProfile summary (sorted by own time) of one run of ``n_cycles`` cycles."""
    run = make_runner(policy, seed)
    choices = make_rng(seed, "bench-hfo", policy).integers(0, 3, (n_cycles, 2)).tolist()
    profiler = cProfile.Profile()
    profiler.runcall(run, choices)
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(top)
    return out.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=40_000, help="cycles per policy")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per policy (best)")
    parser.add_argument(
        "--profile", action="store_true", help="print a cProfile summary per policy first"
    )
    args = parser.parse_args()

    policies = ("random", "dribble")
    if args.profile:
        for p in policies:
            print(f"--- cProfile, policy {p}, {min(args.cycles, 10_000):,} cycles")
            print(profile(p, min(args.cycles, 10_000), args.seed))
    results = {p: cycles_per_s(p, args.cycles, args.seed, max(1, args.repeat)) for p in policies}
    print(
        f"{'policy':<10} {'cycles':>9} {'episodes':>9} {'cycles/s':>10} {'episodes/s':>11} "
        f"{'target':>8}"
    )
    for policy, (rate, eps_rate, episodes) in results.items():
        print(
            f"{policy:<10} {args.cycles:>9,} {episodes:>9,} {rate:>10,.0f} {eps_rate:>11,.1f} "
            f"{TARGET_CYCLES_PER_S:>8,}"
        )
    print(
        json.dumps(
            {
                "benchmark": "hfo_sim",
                "cycles_per_s_random": round(results["random"][0], 1),
                "episodes_per_s_random": round(results["random"][1], 2),
                "cycles_per_s_dribble": round(results["dribble"][0], 1),
                "episodes_per_s_dribble": round(results["dribble"][1], 2),
                "target_cycles_per_s": TARGET_CYCLES_PER_S,
            }
        )
    )


if __name__ == "__main__":
    main()
