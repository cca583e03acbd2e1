"""Benchmark: VIPER distill wall time, and µs per explained state (batched) vs sklearn.

Distils a stored teacher with the paper-mode defaults (VIPER + DAgger, 15 iterations) and times
the whole stage work (teacher data, iterations, final greedy evaluation of tree and teacher). Then
takes the states of the aggregated VIPER dataset and times explanations of the medic's tree:

- ``TreeArrays.explain`` on the whole batch (decision-path arrays: one numpy step per tree level);
- the same, turned into ``Explanation`` objects (conditions with names, thresholds, values);
- sklearn's ``predict_proba`` and ``decision_path`` called on one state at a time (what a
  per-step advising loop would do without the arrays).

Usage::

    .venv/bin/python benchmarks/bench_distill.py                 # teacher-4room in ./artifacts
    .venv/bin/python benchmarks/bench_distill.py --teacher legacy-nr --store /tmp/dstore

Without the named teacher in the store, a 1500-episode no-rubble teacher is trained in a temp store
first (a few seconds). The last line is one JSON object.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from eaa_cli.errors import ArtifactNotFoundError  # noqa: E402
from eaa_cli.learners.coma import evaluate as coma_evaluate  # noqa: E402
from eaa_cli.seeding import child_seed  # noqa: E402
from eaa_cli.stages.distill import ComaOracle, DistillConfig  # noqa: E402
from eaa_cli.stages.teachers import load_teacher  # noqa: E402
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher  # noqa: E402
from eaa_cli.store import ArtifactStore  # noqa: E402
from eaa_cli.trees.viper import evaluate_policy, viper  # noqa: E402

__all__: list[str] = []


def _teacher(store_path: str, name: str):
    try:
        return load_teacher(ArtifactStore(store_path), name), name
    except ArtifactNotFoundError:
        tmp = ArtifactStore(tempfile.mkdtemp(prefix="eaa-bench-"))
        config = TrainTeacherConfig(
            env="usar-4room-norubble", episodes=1500, eval_every=1500, eval_episodes=20, seed=0
        )
        print(f"teacher {name!r} not in {store_path}; training a 1500-episode one ...")
        manifest = train_teacher(config, tmp)
        return load_teacher(tmp, manifest.id), f"trained-{manifest.id}"


def _per_call_us(fn, items, repeat: int = 1) -> float:
    best = float("inf")
    for _ in range(repeat):
        started = time.perf_counter()
        for item in items:
            fn(item)
        best = min(best, time.perf_counter() - started)
    return best / len(items) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default="artifacts")
    parser.add_argument("--teacher", default="teacher-4room")
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--n-single", type=int, default=500, help="states for per-state sklearn")
    args = parser.parse_args()
    torch.set_num_threads(1)

    teacher, teacher_name = _teacher(args.store, args.teacher)
    env = teacher.make_env()
    config = DistillConfig(iterations=args.iterations)
    viper_config = config.viper_config(env)

    # --- distill (the stage's work: VIPER, then tree and teacher on the same evaluation episodes)
    started = time.perf_counter()
    result = viper(
        viper_config,
        env=env,
        oracle=ComaOracle(teacher.learner),
        agents=env.possible_agents,
        feature_names=env.feature_names,
        action_names=env.action_names,
    )
    viper_s = time.perf_counter() - started
    seed = child_seed(config.seed, "evaluate")
    tree_returns = evaluate_policy(env, result.policy, n_episodes=config.eval_episodes, seed=seed)
    teacher_returns = coma_evaluate(
        env, teacher.learner, n_episodes=config.eval_episodes, seed=seed, greedy=True
    )
    distill_s = time.perf_counter() - started
    print(f"teacher {teacher_name} on {teacher.env_id}")
    print(
        f"distill: {distill_s:.2f} s ({viper_s:.2f} s VIPER, {args.iterations} iterations, "
        f"{result.n_rows} joint steps aggregated)"
    )
    per_agent = zip(env.possible_agents, result.heldout_fidelity_per_agent, strict=True)
    print(
        f"fidelity {result.heldout_fidelity:.4f} "
        f"({', '.join(f'{a} {f:.4f}' for a, f in per_agent)}); "
        f"tree return {tree_returns.mean():.3f} vs teacher {teacher_returns.mean():.3f}"
    )
    sizes = {t.agent: (t.node_count, t.max_depth, t.n_leaves) for t in result.policy.trees}
    for agent, (nodes, depth, leaves) in sizes.items():
        print(f"  {agent}: {nodes} nodes, depth {depth}, {leaves} leaves")

    # --- explanations of the medic's tree on the aggregated states
    tree = result.policy.trees[0]
    clf = result.estimators[0]
    X = np.ascontiguousarray(result.data.inputs(result.policy)[:, 0])
    tree.explain(X[:100])  # warm-up
    repeat = 5
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        tree.explain(X)
        best = min(best, time.perf_counter() - t0)
    arrays_us = best / X.shape[0] * 1e6
    best = float("inf")
    for _ in range(3):  # the tree's shared-condition cache is warm after the first pass
        t0 = time.perf_counter()
        explanations = list(tree.explain(X))
        best = min(best, time.perf_counter() - t0)
        assert len(explanations) == X.shape[0]
        del explanations
    objects_us = best / X.shape[0] * 1e6
    single = [X[i : i + 1] for i in range(min(args.n_single, X.shape[0]))]
    clf.predict_proba(single[0])  # warm-up
    proba_us = _per_call_us(clf.predict_proba, single, repeat=3)
    path_us = _per_call_us(clf.decision_path, single, repeat=3)
    one_us = _per_call_us(tree.explain_one, [x[0] for x in single], repeat=3)
    print(f"explain {X.shape[0]} states (medic tree, depth {tree.max_depth}):")
    print(f"  batched arrays            {arrays_us:8.3f} µs/state")
    print(f"  batched + Explanation objs {objects_us:7.3f} µs/state")
    print(f"  explain_one per state     {one_us:8.3f} µs/state")
    print(f"  sklearn predict_proba x1  {proba_us:8.3f} µs/state")
    print(f"  sklearn decision_path x1  {path_us:8.3f} µs/state")
    print(
        f"  speed-up vs per-state predict_proba: {proba_us / arrays_us:.0f}x (arrays), "
        f"{proba_us / objects_us:.0f}x (objects)"
    )
    print(
        json.dumps(
            {
                "benchmark": "distill",
                "teacher": teacher_name,
                "env": teacher.env_id,
                "iterations": args.iterations,
                "distill_wall_s": round(distill_s, 3),
                "viper_wall_s": round(viper_s, 3),
                "fidelity": round(result.heldout_fidelity, 4),
                "tree_return": round(float(tree_returns.mean()), 4),
                "teacher_return": round(float(teacher_returns.mean()), 4),
                "tree_sizes": {
                    a: {"nodes": n, "depth": d, "leaves": lv} for a, (n, d, lv) in sizes.items()
                },
                "n_states": int(X.shape[0]),
                "explain_batched_us_per_state": round(arrays_us, 4),
                "explain_objects_us_per_state": round(objects_us, 4),
                "explain_one_us_per_state": round(one_us, 4),
                "sklearn_predict_proba_single_us_per_state": round(proba_us, 4),
                "sklearn_decision_path_single_us_per_state": round(path_us, 4),
                "speedup_batched_vs_predict_proba": round(proba_us / arrays_us, 1),
                "speedup_objects_vs_predict_proba": round(proba_us / objects_us, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
