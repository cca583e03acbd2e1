"""HFO 2v2 simulator speed benchmark: cycles/s and episodes/s, single process.

Two policies through the array path (``HfoEnv.reset_arrays`` / ``step_arrays``, one call = one
server cycle for both learners, finished trials restarted): (a) uniformly random among the legal
actions (SHOOT / DRIBBLE / PASS when kickable, else the driver's MOVE), (b) always DRIBBLE when
kickable. Target on the 2-core reference machine: >= 20,000 cycles/s (the spec's floor,
spec/hfo_simulator.md §7.3 e, is 2,000). The random draws are made before the timed loop.

BLAS threads are pinned to 1 before numpy is imported, the seed is fixed, and each measurement
is preceded by a warm-up. The last line printed is one JSON object.

    .venv/bin/python benchmarks/bench_hfo.py [--cycles N] [--seed S]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

from eaa_cli.envs import make  # noqa: E402
from eaa_cli.envs.hfo import DRIBBLE, MOVE  # noqa: E402
from eaa_cli.seeding import child_seed, make_rng  # noqa: E402

TARGET_CYCLES_PER_S = 20_000


def cycles_per_s(policy: str, n_cycles: int, seed: int) -> tuple[float, float, int]:
    """(cycles/s, episodes/s, episodes) of ``n_cycles`` cycles under ``policy``."""
    env = make("hfo-2v2")
    rng = make_rng(seed, "bench-hfo", policy)

    def run(cycles: int) -> int:
        choices = rng.integers(0, 3, (cycles, 2)).tolist()  # SHOOT, DRIBBLE or PASS
        _, masks = env.reset_arrays(child_seed(seed, policy))
        episodes = 0
        for t in range(cycles):
            row = choices[t]
            actions = [
                MOVE if masks[i, MOVE] else (row[i] if policy == "random" else DRIBBLE)
                for i in (0, 1)
            ]
            _, masks, _, terminated, truncated, _ = env.step_arrays(actions)
            if terminated or truncated:
                episodes += 1
                _, masks = env.reset_arrays()
        return episodes

    run(min(2_000, n_cycles))  # warm-up
    start = time.perf_counter()
    episodes = run(n_cycles)
    elapsed = time.perf_counter() - start
    return n_cycles / elapsed, episodes / elapsed, episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=40_000, help="cycles per policy")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    results = {p: cycles_per_s(p, args.cycles, args.seed) for p in ("random", "dribble")}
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
