"""Pacman speed benchmark: env steps/s under a uniformly random policy, finished games restarted.

(a) N = 1 through the Gymnasium API, ``PacmanEnv.step`` (with ``reset()`` after each episode).
(b) N = 256 (``--n-games``) through the batched core, ``PacmanVec.step``, finished games
    restarted with ``reset_games``; steps/s counts game steps (N per call).
Targets on the 2-core reference machine: N = 1 >= 1,800 steps/s, N = 256 >= 45,000 steps/s.
The random actions are drawn before the timed loop; their cost is not included.

BLAS threads are pinned to 1 before numpy is imported, the seed is fixed, and each measurement
is preceded by a warm-up. The last line printed is one JSON object.

    .venv/bin/python benchmarks/bench_pacman.py [--steps-n1 N] [--calls-vec N] [--n-games N]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

from eaa_cli.envs import make  # noqa: E402
from eaa_cli.envs.pacman import PacmanConfig, PacmanVec  # noqa: E402
from eaa_cli.seeding import child_seed, make_rng  # noqa: E402

TARGET_N1 = 1_800
TARGET_VEC = 45_000


def single_env_steps_per_s(n_steps: int, seed: int) -> tuple[float, int]:
    """Steps/s of ``PacmanEnv.step`` with uniformly random actions; returns (rate, episodes)."""
    env = make("pacman-classic")
    rng = make_rng(seed, "bench-pacman-n1")

    def run(steps: int) -> int:
        actions = rng.integers(0, 4, steps).tolist()
        env.reset(seed=child_seed(seed, "n1"))
        episodes = 0
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                episodes += 1
                env.reset()
        return episodes

    run(min(2_000, n_steps))  # warm-up (also builds the layout tables)
    start = time.perf_counter()
    episodes = run(n_steps)
    return n_steps / (time.perf_counter() - start), episodes


def vec_steps_per_s(n_games: int, n_calls: int, seed: int) -> tuple[float, int]:
    """Game steps/s of ``PacmanVec.step`` on ``n_games`` games; returns (rate, episodes)."""
    vec = PacmanVec(PacmanConfig(), n_games=n_games)
    rng = make_rng(seed, "bench-pacman-vec")

    def run(calls: int) -> int:
        actions = rng.integers(0, 4, (calls, n_games))
        seeds = rng.integers(0, 2**63, (calls, n_games))
        vec.reset(child_seed(seed, "vec"))
        episodes = 0
        for t in range(calls):
            _, _, terminated, truncated = vec.step(actions[t])
            done = terminated | truncated
            if done.any():
                episodes += int(done.sum())
                vec.reset_games(done, seeds[t])
        return episodes

    run(min(50, n_calls))  # warm-up
    start = time.perf_counter()
    episodes = run(n_calls)
    return n_calls * n_games / (time.perf_counter() - start), episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps-n1", type=int, default=20_000, help="PacmanEnv steps")
    parser.add_argument("--calls-vec", type=int, default=1_000, help="PacmanVec.step calls")
    parser.add_argument("--n-games", type=int, default=256, help="games in the batch")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rate_n1, episodes_n1 = single_env_steps_per_s(args.steps_n1, args.seed)
    rate_vec, episodes_vec = vec_steps_per_s(args.n_games, args.calls_vec, args.seed)
    print(f"{'path':<28} {'N':>5} {'steps':>9} {'episodes':>9} {'steps/s':>10} {'target':>8}")
    print(
        f"{'PacmanEnv.step':<28} {1:>5} {args.steps_n1:>9,} {episodes_n1:>9,} "
        f"{rate_n1:>10,.0f} {TARGET_N1:>8,}"
    )
    print(
        f"{'PacmanVec.step':<28} {args.n_games:>5} {args.calls_vec * args.n_games:>9,} "
        f"{episodes_vec:>9,} {rate_vec:>10,.0f} {TARGET_VEC:>8,}"
    )
    print(
        json.dumps(
            {
                "benchmark": "pacman",
                "n_games": args.n_games,
                "steps_per_s_n1": round(rate_n1, 1),
                "steps_per_s_n256": round(rate_vec, 1),
                "target_steps_per_s_n1": TARGET_N1,
                "target_steps_per_s_n256": TARGET_VEC,
            }
        )
    )


if __name__ == "__main__":
    main()
