"""SARSA / CMAC speed benchmark: µs per ``step_logits`` call, per ``update`` and per HFO episode.

(a) ``SarsaLearner.step_logits`` on one HFO joint observation (2 agents × 8 features × 32
    tilings = 512 tile rows, 5 actions), the call the advised student and the teacher make every
    env cycle; with the default collision-free table and with the hashed 2^20 table.
    ``epsilon_greedy`` on its result (one decision of each agent).
(b) ``SarsaLearner.update``: one non-terminal SARSA(0) step (Q(s, a) and Q(s', a'), 256 tiles
    moved) and one terminal step. Target: step_logits ≤ 50 µs, update ≤ 50 µs on the busy
    2-core reference machine, i.e. well under one simulator cycle (≈ 50-200 µs).
(c) Whole training episodes on ``hfo-2v2`` (``learners.sarsa.run_episode``): ms per episode and
    µs per cycle, simulator included.

BLAS threads are pinned to 1 before numpy is imported, the seed is fixed, and each measurement is
preceded by a warm-up; call timings are medians of 10 runs. The last line printed is one JSON
object.

    .venv/bin/python benchmarks/bench_sarsa.py [--calls N] [--episodes N] [--seed S]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from eaa_cli.envs import make  # noqa: E402
from eaa_cli.learners.sarsa import (  # noqa: E402
    SarsaConfig,
    SarsaLearner,
    Transition,
    epsilon_greedy,
    run_episode,
)
from eaa_cli.seeding import child_seed, make_rng  # noqa: E402

OBS_DIM, N_ACTIONS = 24, 5  # HFO 2v2
TARGET_STEP_US = 50.0
TARGET_UPDATE_US = 50.0


def time_calls(fn, n_calls: int, repeats: int = 10) -> float:
    """µs per call of ``fn()``: the median over ``repeats`` runs of ``n_calls / repeats`` calls."""
    for _ in range(min(500, n_calls)):
        fn()
    per_run = max(1, n_calls // repeats)
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(per_run):
            fn()
        runs.append((time.perf_counter() - start) / per_run * 1e6)
    return float(np.median(runs))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--calls", type=int, default=20000, help="calls per timing")
    parser.add_argument("--episodes", type=int, default=100, help="timed HFO training episodes")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rng = make_rng(args.seed, "bench-sarsa")
    obs = rng.uniform(-1, 1, (2, OBS_DIM)).astype(np.float32)
    masks = np.array([[1, 1, 1, 0, 0], [1, 1, 1, 0, 0]], np.int8)

    # --- (a) acting
    learner = SarsaLearner(OBS_DIM, N_ACTIONS, seed=args.seed)
    learner.weights[:] = rng.normal(size=learner.weights.shape) * 1e-3
    hashed = SarsaLearner(OBS_DIM, N_ACTIONS, SarsaConfig(memory_size=2**20), seed=args.seed)
    step_us = time_calls(lambda: learner.step_logits(obs), args.calls)
    hashed_us = time_calls(lambda: hashed.step_logits(obs), args.calls // 10)
    q = learner.step_logits(obs)
    act_rng = make_rng(args.seed, "bench-sarsa-act")
    greedy_us = time_calls(lambda: epsilon_greedy(q, masks, 0.01, act_rng), args.calls)
    print(f"step_logits (2 agents):         {step_us:7.1f} µs  (target ≤ {TARGET_STEP_US:.0f} µs)")
    print(f"step_logits, hashed 2^20 table: {hashed_us:7.1f} µs")
    print(f"epsilon_greedy (2 decisions):   {greedy_us:7.1f} µs")

    # --- (b) updates
    f = learner.features(obs)
    step = Transition(0, f[0], 1, 0.0, next_features=f[1], next_action=2)
    end = Transition(1, f[1], 0, 1.0)
    update_us = time_calls(lambda: learner.update(step), args.calls)
    terminal_us = time_calls(lambda: learner.update(end), args.calls)
    print(
        f"update (s, a, r, s', a'):       {update_us:7.1f} µs  (target ≤ {TARGET_UPDATE_US:.0f} µs)"
    )
    print(f"update (terminal):              {terminal_us:7.1f} µs")

    # --- (c) training episodes on the simulator
    env = make("hfo-2v2")
    fresh = SarsaLearner(OBS_DIM, N_ACTIONS, seed=args.seed)
    for e in range(5):  # warm-up
        run_episode(env, fresh, seed=child_seed(args.seed, "w", e), rng=act_rng, explore=True)
    cycles = decisions = 0
    start = time.perf_counter()
    for e in range(args.episodes):
        res = run_episode(
            env,
            fresh,
            seed=child_seed(args.seed, "bench-env", e),
            rng=make_rng(args.seed, "bench-act", e),
            explore=True,
        )
        cycles += res.length
        decisions += int(res.stats["decisions"])
    episode_ms = (time.perf_counter() - start) / args.episodes * 1e3
    cycle_us = episode_ms * 1e3 * args.episodes / cycles
    print(
        f"training episode: {episode_ms:6.2f} ms ({cycles / args.episodes:.1f} cycles, "
        f"{decisions / args.episodes:.1f} decisions; {cycle_us:.0f} µs per cycle, simulator "
        f"included)"
    )
    print(
        json.dumps(
            {
                "benchmark": "sarsa",
                "step_logits_us": round(step_us, 2),
                "step_logits_hashed_us": round(hashed_us, 2),
                "epsilon_greedy_us": round(greedy_us, 2),
                "update_us": round(update_us, 2),
                "update_terminal_us": round(terminal_us, 2),
                "episode_ms": round(episode_ms, 3),
                "cycle_us": round(cycle_us, 2),
                "cycles_per_episode": round(cycles / args.episodes, 2),
                "decisions_per_episode": round(decisions / args.episodes, 2),
            }
        )
    )


if __name__ == "__main__":
    main()
