"""PPO speed benchmark: µs per ``policy()`` / ``act()`` call and seconds per ``update()``.

(a) ``PPOLearner.policy`` (the numpy eval-mode forward an advised student calls every env step)
    at B = 1 and B = 50 (one rollout step of the 50 games), next to the same forward through the
    torch module under ``no_grad`` for comparison; ``act`` (policy + inverse-CDF sampling) at
    B = 1. Target: policy() at B = 1 ≤ 30 µs.
(b) ``PPOLearner.update`` on one default train batch of 5000 steps (20 epochs × 10 minibatches
    of 500, the 13 → 256 → 256 → 4 + 1 network with dropout, Adam). Target: ≤ 3 s.

BLAS and torch threads are pinned to 1 before numpy/torch are imported, the seed is fixed, and each
measurement is preceded by a warm-up; call timings are medians of 10 runs, update timings the
best and the mean of ``--updates`` calls. The last line printed is one JSON object.

    .venv/bin/python benchmarks/bench_ppo.py [--calls N] [--updates N] [--seed S]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from eaa_cli.learners.ppo import PPOBatch, PPOConfig, PPOLearner, log_softmax  # noqa: E402
from eaa_cli.seeding import make_rng  # noqa: E402

OBS_DIM, N_ACTIONS = 13, 4  # Pacman
TARGET_POLICY_B1_US = 30.0
TARGET_UPDATE_S = 3.0


def time_calls(fn, n_calls: int, repeats: int = 10) -> float:
    """µs per call of ``fn()``: the median over ``repeats`` runs of ``n_calls / repeats`` calls.

    The median keeps the figure stable when other processes share the cores.
    """
    for _ in range(min(1000, n_calls)):
        fn()
    per_run = max(1, n_calls // repeats)
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(per_run):
            fn()
        runs.append((time.perf_counter() - start) / per_run * 1e6)
    return float(np.median(runs))


def random_batch(learner: PPOLearner, n: int, seed: int) -> PPOBatch:
    """A train batch of ``n`` binary observations with the learner's own logits and values."""
    rng = make_rng(seed, "bench-ppo-batch")
    obs = (rng.random((n, OBS_DIM)) < 0.3).astype(np.float32)
    logits, values = learner.policy(obs)
    actions = learner.act(obs, None, explore=True, rng=rng)
    return PPOBatch(
        obs=obs,
        actions=actions,
        logp=log_softmax(logits)[np.arange(n), actions].astype(np.float32),
        logits=logits.copy(),
        values=values.copy(),
        advantages=(rng.normal(size=n) * 50).astype(np.float32),
        value_targets=(values + rng.normal(size=n) * 100).astype(np.float32),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--calls", type=int, default=20000, help="policy() calls per timing")
    parser.add_argument("--updates", type=int, default=3, help="timed update() calls")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)

    cfg = PPOConfig()
    learner = PPOLearner(OBS_DIM, N_ACTIONS, cfg, seed=args.seed)
    rng = make_rng(args.seed, "bench-ppo-obs")
    obs50 = (rng.random((cfg.n_envs, OBS_DIM)) < 0.3).astype(np.float32)
    obs1 = obs50[:1].copy()

    # --- (a) acting
    policy_b1_us = time_calls(lambda: learner.policy(obs1), args.calls)
    policy_b50_us = time_calls(lambda: learner.policy(obs50), args.calls // 4)
    act_rng = make_rng(args.seed, "bench-ppo-act")
    act_b1_us = time_calls(lambda: learner.act(obs1, None, explore=True, rng=act_rng), args.calls)
    t_obs1 = torch.as_tensor(obs1)

    def torch_forward() -> None:
        with torch.no_grad():
            learner.model(t_obs1)

    torch_b1_us = time_calls(torch_forward, args.calls // 4)
    print(f"policy() B=1:  {policy_b1_us:7.1f} µs  (target ≤ {TARGET_POLICY_B1_US:.0f} µs)")
    print(f"policy() B=50: {policy_b50_us:7.1f} µs")
    print(f"act()    B=1:  {act_b1_us:7.1f} µs  (policy + sampling)")
    print(f"torch module forward B=1 (no_grad, for comparison): {torch_b1_us:7.1f} µs")

    # --- (b) one update on a 5000-step batch
    batch = random_batch(learner, cfg.train_batch_size, args.seed)
    learner.update(batch)  # warm-up
    times = []
    for _ in range(args.updates):
        start = time.perf_counter()
        stats = learner.update(batch)
        times.append(time.perf_counter() - start)
    update_s = min(times)
    n_sgd = int(stats["n_sgd_steps"])
    print(
        f"update() on {len(batch)} steps ({n_sgd} SGD steps of {cfg.sgd_minibatch_size}): "
        f"{update_s:.3f} s best of {args.updates} (mean {np.mean(times):.3f} s; "
        f"target ≤ {TARGET_UPDATE_S:.0f} s)"
    )
    print(
        json.dumps(
            {
                "benchmark": "ppo",
                "policy_b1_us": round(policy_b1_us, 2),
                "policy_b50_us": round(policy_b50_us, 2),
                "act_b1_us": round(act_b1_us, 2),
                "torch_forward_b1_us": round(torch_b1_us, 2),
                "update_s": round(update_s, 4),
                "update_mean_s": round(float(np.mean(times)), 4),
                "update_rows": len(batch),
                "update_sgd_steps": n_sgd,
            }
        )
    )


if __name__ == "__main__":
    main()
