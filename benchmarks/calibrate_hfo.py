"""HFO 2v2 simulator calibration: outcome mix and trial lengths of scripted offense policies.

Plays ``--episodes`` trials each of four offense policies (both learners use the same one; a
learner that cannot kick always sends MOVE, as HFO's drivers do) and prints goal rate, status
distribution, trial-length statistics and action shares, next to the targets of
spec/hfo_simulator.md §7 and the authors' one real-server log ([LOG], 10 trials: 2 goals,
7 captured, 1 out of bounds, 0 out of time; 74.3 frames per trial, 99.0 per goal trial):

- ``random``: uniform among SHOOT, DRIBBLE, PASS (§7.3 a: CAPTURED dominates, goals <= ~15 %,
  out of time < 5 %, mean length 50-120 cycles);
- ``dribble``: always DRIBBLE (§7.3 b: should almost never score);
- ``handcoded``: HFO's `example/high_level_custom_agent.py` rule (§7.3 b): SHOOT if f6 < 0.137
  and f8 > -0.747; PASS if f10 >= f8, f11 >= -0.999 and f12 >= 0.464 (never, f12 <= 0); else
  DRIBBLE (should score clearly more than random);
- ``shoot_close``: SHOOT within 15 m of the goal centre (f6 < -0.651), else DRIBBLE.

Trial length counts cycles from the reset (the frame clock, 2 at the first observation).

    .venv/bin/python benchmarks/calibrate_hfo.py [--episodes N] [--seed S]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from eaa_cli.envs import make  # noqa: E402
from eaa_cli.envs.hfo import DRIBBLE, MOVE, PASS, SHOOT, HfoStatus  # noqa: E402
from eaa_cli.seeding import child_seed, make_rng  # noqa: E402

SHOOT_CLOSE_F6 = 2.0 * 15.0 / 85.9069 - 1.0  # goal distance 15 m, normalised


def _handcoded(f: np.ndarray, rng: np.random.Generator) -> int:
    if f[6] < 0.137 and f[8] > -0.747:
        return SHOOT
    if f[10] >= f[8] and f[11] >= -0.999 and f[12] >= 0.464:
        return PASS
    return DRIBBLE


POLICIES: dict[str, Callable[[np.ndarray, np.random.Generator], int]] = {
    "random": lambda f, rng: int(rng.integers(3)),
    "dribble": lambda f, rng: DRIBBLE,
    "handcoded": _handcoded,
    "shoot_close": lambda f, rng: SHOOT if f[6] < SHOOT_CLOSE_F6 else DRIBBLE,
}


def play(policy: str, n_episodes: int, seed: int) -> dict:
    """Statistics of ``n_episodes`` trials with both learners on ``policy``."""
    env = make("hfo-2v2")
    choose = POLICIES[policy]
    rng = make_rng(seed, "calibrate-hfo", policy)
    statuses: Counter[int] = Counter()
    actions: Counter[int] = Counter()
    lengths: list[int] = []
    goal_lengths: list[int] = []
    decisions = 0
    obs, masks = env.reset_arrays(child_seed(seed, policy))
    for _ in range(n_episodes):
        while True:
            joint = []
            for i in (0, 1):
                if masks[i, MOVE]:
                    joint.append(MOVE)
                else:
                    a = choose(obs[i], rng)
                    actions[a] += 1
                    decisions += 1
                    joint.append(a)
            obs, masks, _, terminated, truncated, info = env.step_arrays(joint)
            if terminated or truncated:
                break
        statuses[info["status"]] += 1
        lengths.append(info["cycle"])
        if info["status"] == HfoStatus.GOAL:
            goal_lengths.append(info["cycle"])
        obs, masks = env.reset_arrays()
    n_dec = max(1, sum(actions.values()))
    arr = np.array(lengths)
    return {
        "episodes": n_episodes,
        "goal_rate": statuses[HfoStatus.GOAL] / n_episodes,
        "status_share": {
            s.name: statuses[int(s)] / n_episodes for s in HfoStatus if s != HfoStatus.SERVER_DOWN
        },
        "length_mean": float(arr.mean()),
        "length_p10_p50_p90": [float(v) for v in np.percentile(arr, [10, 50, 90])],
        "goal_length_mean": float(np.mean(goal_lengths)) if goal_lengths else None,
        "decisions_per_episode": decisions / n_episodes,
        "action_share": {
            name: actions[a] / n_dec
            for name, a in (("SHOOT", SHOOT), ("DRIBBLE", DRIBBLE), ("PASS", PASS))
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500, help="trials per policy")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    start = time.perf_counter()
    results = {p: play(p, args.episodes, args.seed) for p in POLICIES}
    elapsed = time.perf_counter() - start
    print(
        f"{'policy':<12} {'goal':>6} {'capt':>6} {'oob':>6} {'oot':>6} {'len mean':>9} "
        f"{'p10/p50/p90':>14} {'goal len':>9} {'dec/ep':>7}  SHOOT/DRIBBLE/PASS"
    )
    for policy, r in results.items():
        s = r["status_share"]
        p10, p50, p90 = r["length_p10_p50_p90"]
        goal_len = f"{r['goal_length_mean']:9.1f}" if r["goal_length_mean"] else f"{'-':>9}"
        a = r["action_share"]
        print(
            f"{policy:<12} {s['GOAL']:6.1%} {s['CAPTURED_BY_DEFENSE']:6.1%} "
            f"{s['OUT_OF_BOUNDS']:6.1%} {s['OUT_OF_TIME']:6.1%} {r['length_mean']:9.1f} "
            f"{p10:4.0f}/{p50:4.0f}/{p90:4.0f} {goal_len} {r['decisions_per_episode']:7.1f}  "
            f"{a['SHOOT']:.0%}/{a['DRIBBLE']:.0%}/{a['PASS']:.0%}"
        )
    print(
        "targets (spec §7.3): random: captured dominates, goal <= ~15%, oot < 5%, mean length "
        "50-120; dribble: ~0 goals; handcoded: clearly more goals than random"
    )
    print(
        "real server [LOG] (10 trials, early EAA run): goal 20%, captured 70%, oob 10%, oot 0%, "
        "74.3 frames/trial, 99.0 frames/goal trial"
    )
    print(f"({sum(r['episodes'] for r in results.values())} trials in {elapsed:.1f} s)")
    print(json.dumps({"benchmark": "hfo_calibration", "seed": args.seed, "results": results}))


if __name__ == "__main__":
    main()
