"""USAR speed benchmark: env joint steps/s and COMA training episodes/s.

(a) ``step_arrays`` joint steps/s on ``usar-4room`` and ``usar-14room`` under a random masked policy
    (the policy's own cost, a few µs of Python per step, is included).
(b) COMA training from scratch on ``usar-4room-norubble``: ``--episodes`` (default 3,000) training
    episodes with one update each, plus a 50-episode greedy evaluation every 1,000 episodes (at 0,
    1000, 2000: the original's cadence). That is the work the original code does in ≈125 s (≈24
    episodes/s); the target here is ≥ 240 episodes/s. For information, the same on ``usar-4room``
    (rubble everywhere), whose early episodes run to the 15-step limit.

BLAS and torch threads are pinned to 1 before numpy/torch are imported, the seed is fixed, and each
measurement is preceded by a warm-up. The last line printed is one JSON object.

    .venv/bin/python benchmarks/bench_usar.py [--episodes N] [--env-steps N] [--seed S]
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

from eaa_cli.envs import make  # noqa: E402
from eaa_cli.learners.coma import ComaConfig, ComaLearner, evaluate, run_episode  # noqa: E402
from eaa_cli.seeding import child_seed, make_rng  # noqa: E402

TARGET_EPISODES_PER_S = 240
EVAL_EVERY = 1000
EVAL_EPISODES = 50


def env_steps_per_s(env_id: str, n_steps: int, seed: int) -> float:
    """Joint steps/s through ``step_arrays`` with uniformly random available actions."""
    env = make(env_id)
    rng = make_rng(seed, "bench-env", env_id)

    def run(steps: int) -> None:
        uniforms = rng.random((steps, 2)).tolist()
        _, masks = env.reset_arrays(child_seed(seed, env_id, 0))
        episode = 0
        for u0, u1 in uniforms:
            legal0, legal1 = np.flatnonzero(masks[0]), np.flatnonzero(masks[1])
            actions = (legal0[int(u0 * len(legal0))], legal1[int(u1 * len(legal1))])
            _, masks, _, terminated, truncated, _ = env.step_arrays(actions)
            if terminated or truncated:
                episode += 1
                _, masks = env.reset_arrays(child_seed(seed, env_id, episode))

    run(min(2000, n_steps))  # warm-up
    start = time.perf_counter()
    run(n_steps)
    return n_steps / (time.perf_counter() - start)


def coma_training(n_episodes: int, seed: int, env_id: str = "usar-4room-norubble") -> dict:
    """Train COMA from scratch with periodic greedy evaluations; returns timing figures."""
    env = make(env_id)
    eval_env = make(env_id)

    def new_learner(s: int) -> ComaLearner:
        return ComaLearner(
            ComaConfig(),
            obs_dim=env.obs_dim,
            state_dim=env.state_dim,
            n_actions=env.n_actions,
            seed=s,
        )

    # --- warm-up on a throw-away learner
    warm, rng = new_learner(seed + 1), make_rng(seed, "bench-warmup")
    for k in range(30):
        warm.begin_training_episode()
        warm.update(run_episode(env, warm, seed=k, rng=rng, explore=True)[0])
    evaluate(eval_env, warm, n_episodes=5, seed=0)

    learner, rng = new_learner(seed), make_rng(seed, "bench-act")
    lengths, chunk_rates, evals = [], [], []
    start = chunk_start = time.perf_counter()
    for k in range(n_episodes):
        if k % EVAL_EVERY == 0:
            returns = evaluate(
                eval_env, learner, n_episodes=EVAL_EPISODES, seed=child_seed(seed, k)
            )
            evals.append((k, float(returns.mean())))
        learner.begin_training_episode()
        batch, _ = run_episode(
            env, learner, seed=child_seed(seed, "bench-train", k), rng=rng, explore=True
        )
        learner.update(batch)
        lengths.append(batch.n_steps)
        if (k + 1) % EVAL_EVERY == 0 or k + 1 == n_episodes:
            now = time.perf_counter()
            done = (k % EVAL_EVERY) + 1
            chunk_rates.append((k + 1, done / (now - chunk_start), float(np.mean(lengths[-done:]))))
            chunk_start = now
    elapsed = time.perf_counter() - start
    return {
        "episodes": n_episodes,
        "elapsed_s": elapsed,
        "episodes_per_s": n_episodes / elapsed,
        "mean_episode_length": float(np.mean(lengths)),
        "chunks": chunk_rates,
        "evals": evals,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3000, help="COMA training episodes")
    parser.add_argument("--env-steps", type=int, default=50_000, help="joint steps per env")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)

    steps_4 = env_steps_per_s("usar-4room", args.env_steps, args.seed)
    print(f"env usar-4room   step_arrays, random masked policy: {steps_4:10,.0f} joint steps/s")
    steps_14 = env_steps_per_s("usar-14room", args.env_steps, args.seed)
    print(f"env usar-14room  step_arrays, random masked policy: {steps_14:10,.0f} joint steps/s")

    result = coma_training(args.episodes, args.seed)
    for episode, mean_return in result["evals"]:
        print(f"  eval before episode {episode:5d}: greedy return {mean_return:5.2f}")
    for episode, rate, length in result["chunks"]:
        print(f"  episodes up to {episode:5d}: {rate:6.1f} episodes/s, mean length {length:5.2f}")
    n_evals = len(result["evals"])
    print(
        f"COMA usar-4room-norubble: {result['episodes']} training episodes + {n_evals}x"
        f"{EVAL_EPISODES} greedy eval episodes in {result['elapsed_s']:.1f} s = "
        f"{result['episodes_per_s']:.1f} episodes/s (target {TARGET_EPISODES_PER_S}; the original "
        f"≈ 24), mean episode length {result['mean_episode_length']:.2f}"
    )
    # Worst case for the per-episode cost: usar-4room (rubble everywhere), where early episodes
    # run to the 15-step limit.
    long = coma_training(min(1000, args.episodes), args.seed, env_id="usar-4room")
    print(
        f"COMA usar-4room (long episodes): {long['episodes']} episodes at "
        f"{long['episodes_per_s']:.1f} episodes/s, mean episode length "
        f"{long['mean_episode_length']:.2f} (informational)"
    )
    print(
        json.dumps(
            {
                "benchmark": "usar",
                "env_steps_per_s_4room": round(steps_4, 1),
                "env_steps_per_s_14room": round(steps_14, 1),
                "coma_train_episodes_per_s": round(result["episodes_per_s"], 1),
                "mean_episode_length": round(result["mean_episode_length"], 3),
                "target_episodes_per_s": TARGET_EPISODES_PER_S,
            }
        )
    )


if __name__ == "__main__":
    main()
