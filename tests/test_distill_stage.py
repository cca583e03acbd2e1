"""The distill stage and its CLI: a tiny COMA teacher distilled end to end; artefacts; errors."""

from __future__ import annotations

import hashlib
import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from eaa_cli.envs import make
from eaa_cli.errors import CorruptArtifactError
from eaa_cli.learners.coma import evaluate as coma_evaluate
from eaa_cli.seeding import child_seed
from eaa_cli.stages.distill import (
    ComaOracle,
    DistillConfig,
    distill,
    load_tree,
    load_tree_estimators,
)
from eaa_cli.stages.import_legacy import ImportLegacyConfig, import_legacy_teacher
from eaa_cli.stages.teachers import load_teacher
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher
from eaa_cli.store import ArtifactStore
from eaa_cli.trees.paths import TreePolicy
from eaa_cli.trees.viper import EVAL_SEED_KEY, collect_teacher_rollouts, evaluate_policy

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "usar_legacy_teachers"
SMALL = DistillConfig(
    iterations=3,
    samples=2000,
    teacher_episodes=20,
    rollouts=20,
    heldout_episodes=20,
    eval_episodes=30,
)


def store_contents(store: Path) -> list[str]:
    return sorted(str(p.relative_to(store)) for p in store.rglob("*") if ".locks" not in p.parts)


@pytest.fixture(scope="module")
def distilled(tmp_path_factory):
    """A 400-episode COMA teacher on the no-rubble 4-room and its distilled trees."""
    root = tmp_path_factory.mktemp("store")
    store = ArtifactStore(root)
    teacher = train_teacher(
        TrainTeacherConfig(
            env="usar-4room-norubble", episodes=400, eval_every=400, eval_episodes=10, seed=1
        ),
        store,
        name="tiny-teacher",
    )
    tree = distill(SMALL, "tiny-teacher", store, name="tiny-tree")
    return root, store, teacher, tree


def test_manifest_contents(distilled) -> None:
    _, store, teacher, tree = distilled
    assert tree.kind == "tree" and tree.stage == "distill"
    assert tree.inputs == [teacher.id]
    assert set(tree.outputs) == {"tree.json", "tree.pkl", "viper_log.json"}
    assert tree.config["env"] == "usar-4room-norubble" and tree.config["iterations"] == 3
    assert tree.config["viper"]["input_mode"] == "obs+last_action+step"
    m = tree.metrics
    for agent in ("medic", "engineer"):
        doc = json.loads(store.file(tree, "tree.json").read_text())["trees"]
        entry = next(t for t in doc if t["agent"] == agent)
        assert m[f"nodes_{agent}"] == entry["node_count"] == len(entry["feature"])
        assert m[f"depth_{agent}"] == entry["max_depth"]
        assert m[f"leaves_{agent}"] == entry["n_leaves"]
        assert 0.0 <= m[f"fidelity_{agent}"] <= 1.0
    assert m["fidelity"] == pytest.approx((m["fidelity_medic"] + m["fidelity_engineer"]) / 2)
    log = json.loads(store.file(tree, "viper_log.json").read_text())
    assert [r["iteration"] for r in log] == [0, 1, 2, 3]
    best = next(r for r in log if r["iteration"] == m["best_iteration"] and r["phase"] == "viper")
    assert best["rollout_return"] == max(r["rollout_return"] for r in log[1:])


def test_returns_are_measured_on_the_same_episodes(distilled) -> None:
    _, store, teacher, tree = distilled
    loaded, learner = load_tree(store, tree.id), load_teacher(store, teacher.id).learner
    env = make("usar-4room-norubble")
    seed = child_seed(SMALL.seed, "evaluate")
    tree_returns = evaluate_policy(env, loaded.policy, n_episodes=30, seed=seed)
    teacher_returns = coma_evaluate(env, learner, n_episodes=30, seed=seed)
    assert tree.metrics["tree_return"] == pytest.approx(tree_returns.mean())
    assert tree.metrics["teacher_return"] == pytest.approx(teacher_returns.mean())


def test_json_and_pickle_give_identical_predictions(distilled) -> None:
    _, store, teacher, tree = distilled
    policy = load_tree(store, tree.id).policy
    estimators = load_tree_estimators(store, tree.id)
    assert list(estimators) == ["medic", "engineer"]
    loaded = load_teacher(store, teacher.id)
    states = collect_teacher_rollouts(
        loaded.make_env(), ComaOracle(loaded.learner), n_episodes=50, seed=9, key="test"
    )
    inputs = states.inputs(policy)
    for i, agent in enumerate(policy.agents):
        x = inputs[:, i]
        np.testing.assert_array_equal(policy.tree(agent).predict(x), estimators[agent].predict(x))
        batch = policy.tree(agent).explain(x)
        indicator = estimators[agent].decision_path(x)
        for k in range(0, x.shape[0], 7):
            expected = indicator.indices[indicator.indptr[k] : indicator.indptr[k + 1]].tolist()
            assert list(batch[k].node_ids) == expected


def test_rerun_reuses_and_rebuild_is_identical(distilled) -> None:
    root, store, _, tree = distilled
    before = store_contents(root)
    again = distill(SMALL, "tiny-teacher", store)
    assert again.id == tree.id and store_contents(root) == before
    rebuilt = distill(SMALL, "tiny-teacher", store, force=True)
    assert rebuilt.id == tree.id
    assert rebuilt.outputs["tree.json"] == tree.outputs["tree.json"]
    assert rebuilt.outputs["viper_log.json"] == tree.outputs["viper_log.json"]
    other = distill(DistillConfig(**{**SMALL.__dict__, "seed": 5}), "tiny-teacher", store)
    assert other.id != tree.id


def test_tree_json_loads_without_pickle(distilled) -> None:
    _, store, _, tree = distilled
    doc = json.loads(store.file(tree, "tree.json").read_text())
    assert doc["env"] == "usar-4room-norubble" and doc["teacher"] == tree.inputs[0]
    policy = TreePolicy.from_dict(doc)
    env = make("usar-4room-norubble")
    assert policy.obs_dim == env.obs_dim
    assert policy.feature_names[: env.obs_dim] == env.feature_names
    assert policy.feature_names[env.obs_dim :][-1] == "steps taken"


def test_coma_oracle_plays_exactly_like_the_teacher(distilled) -> None:
    """Driven through the oracle (query, then record), the teacher's greedy episodes are its own."""
    _, store, teacher, _ = distilled
    loaded = load_teacher(store, teacher.id)
    env = loaded.make_env()
    via_oracle = collect_teacher_rollouts(
        env, ComaOracle(loaded.learner), n_episodes=25, seed=4, key=EVAL_SEED_KEY
    )
    own = coma_evaluate(env, loaded.learner, n_episodes=25, seed=4)
    assert via_oracle.returns.tolist() == own.tolist()
    assert np.all(via_oracle.executed == via_oracle.teacher_actions)


def test_viper_settings_per_mode_and_env() -> None:
    paper = DistillConfig().viper_config(make("usar-4room"))
    assert (paper.n_samples, paper.inputs, paper.legacy) == (10000, "obs+last_action+step", False)
    four = DistillConfig(legacy=True).viper_config(make("usar-4room"))
    # the original: 1000 samples, keep teacher episodes shorter than 15 * 0.6 = 9 steps, obs only
    assert (four.n_samples, four.legacy_max_length, four.legacy_min_return) == (1000, 9, None)
    assert four.inputs == "obs"
    fourteen = DistillConfig(legacy=True).viper_config(make("usar-14room"))
    assert (fourteen.n_samples, fourteen.legacy_max_length) == (200000, None)
    assert fourteen.legacy_min_return == 20.0
    custom = DistillConfig(legacy=True, samples=50, inputs="obs+last_action")
    assert custom.viper_config(make("usar-4room")).n_samples == 50
    assert custom.viper_config(make("usar-4room")).inputs == "obs+last_action"


# --- CLI ---------------------------------------------------------------------------------------


def test_cli_distill_show_evaluate(distilled, cli) -> None:
    root, store, _, _ = distilled
    result = cli(
        "distill",
        "--teacher",
        "tiny-teacher",
        "--iterations",
        "2",
        "--rollouts",
        "10",
        "--samples",
        "500",
        "--eval-episodes",
        "20",
        "--name",
        "cli-tree",
        store=root,
    )
    assert result.exit_code == 0, result.output
    assert "iteration 2/2: fidelity" in result.stderr
    assert "trees per agent" in result.stdout and "tree_return" in result.stdout
    tree_id = store.resolve("cli-tree").id
    shown = cli("trees", "show", "cli-tree", "--agent", "engineer", store=root)
    assert shown.exit_code == 0, shown.output
    assert shown.stdout.startswith(f"engineer (tree {tree_id}, env usar-4room-norubble")
    assert "→" in shown.stdout and "medic" not in shown.stdout.splitlines()[0]
    evaluated = cli("evaluate", "cli-tree", "--episodes", "20", "--json", store=root)
    assert evaluated.exit_code == 0, evaluated.output
    report = json.loads(evaluated.stdout)
    assert report["kind"] == "tree" and report["env"] == "usar-4room-norubble"
    policy = load_tree(store, "cli-tree").policy
    expected = evaluate_policy(
        make("usar-4room-norubble"),
        policy,
        n_episodes=20,
        seed=child_seed(0, "evaluate"),
    )
    assert report["returns"] == expected.tolist()


def test_cli_wiring_passes_options_to_the_stage(distilled, monkeypatch, cli) -> None:
    root, _, _, tree = distilled
    seen = {}

    def fake_distill(config, teacher, store, **kwargs):
        seen.update(config=config, teacher=teacher, name=kwargs["name"], force=kwargs["force"])
        return tree

    monkeypatch.setattr("eaa_cli.stages.distill.distill", fake_distill)
    args = ["--iterations", "4", "--samples", "300", "--max-depth", "6", "--inputs", "obs"]
    args += ["--rollouts", "7", "--eval-episodes", "9", "--legacy", "--seed", "2", "--force"]
    result = cli("distill", "--teacher", "tiny-teacher", *args, "--name", "n1", store=root)
    assert result.exit_code == 0, result.output
    assert seen["config"] == DistillConfig(
        iterations=4,
        samples=300,
        max_depth=6,
        inputs="obs",
        rollouts=7,
        eval_episodes=9,
        legacy=True,
        seed=2,
    )
    assert (seen["teacher"], seen["name"], seen["force"]) == ("tiny-teacher", "n1", True)


def test_cli_trees_show_png(distilled, tmp_path, cli) -> None:
    root, *_ = distilled
    out = tmp_path / "t.png"
    result = cli("trees", "show", "tiny-tree", "--format", "png", "--out", str(out), store=root)
    assert result.exit_code == 0, result.output
    for agent in ("medic", "engineer"):
        assert (tmp_path / f"t-{agent}.png").read_bytes()[:4] == b"\x89PNG"


def _one_line_error(result, message: str) -> None:
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    assert result.stderr.strip() == f"error: {message}"


def test_cli_errors_are_one_line(distilled, cli) -> None:
    root, store, _, tree = distilled
    before = store_contents(root)
    _one_line_error(
        cli("distill", "--teacher", "tiny-tree", store=root),
        f"artefact {tree.id} is a tree, not a teacher; pass a teacher id "
        "(list them with `eaa artifacts list --kind teacher`)",
    )
    _one_line_error(
        cli("distill", "--teacher", "no-such-teacher", store=root),
        f"no artefact 'no-such-teacher' in {root}; list them with `eaa artifacts list`",
    )
    _one_line_error(
        cli("trees", "show", "tiny-teacher", store=root),
        f"artefact {store.resolve('tiny-teacher').id} is a teacher, not a tree; pass a tree id "
        "(list them with `eaa artifacts list --kind tree`)",
    )
    _one_line_error(
        cli("trees", "show", "tiny-tree", "--agent", "medik", store=root),
        "unknown agent 'medik'. Did you mean 'medic'? Valid: medic, engineer",
    )
    usage = cli("distill", "--teacher", "tiny-teacher", "--max-depth", "0", store=root)
    assert usage.exit_code == 2
    assert store_contents(root) == before


def _victim_copy(distilled, tmp_path):
    """A copy of the distilled store to tamper with: (root, store, tree manifest, marker path)."""
    copy = tmp_path / "store"
    shutil.copytree(distilled[0], copy)
    victim = ArtifactStore(copy)
    return copy, victim, victim.resolve("tiny-tree"), tmp_path / "pwned"


def test_tampered_pickle_is_never_unpickled(distilled, tmp_path, cli) -> None:
    # a copy of the store whose tree.pkl now runs code when unpickled
    copy, victim, manifest, marker = _victim_copy(distilled, tmp_path)

    class Evil:
        def __reduce__(self):
            return (Path.write_text, (marker, "x"))

    (victim.path(manifest) / "tree.pkl").write_bytes(pickle.dumps(Evil()))
    fix = f"run `eaa artifacts verify {manifest.id}` and rebuild it with --force"
    message = (
        f"artefact {manifest.id}: tree.pkl does not match its manifest sha256 "
        f"(the file was changed or damaged); {fix}"
    )
    with pytest.raises(CorruptArtifactError, match="tree.pkl does not match"):
        load_tree_estimators(victim, "tiny-tree")
    _one_line_error(cli("evaluate", "tiny-tree", store=copy), message)
    _one_line_error(cli("trees", "show", "tiny-tree", store=copy), message)
    assert not marker.exists()


# --- the authors' teachers (slow) ----------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.skipif(not REFERENCE.exists(), reason="reference teachers not available")
@pytest.mark.parametrize(
    ("subdir", "env_id"),
    [
        ("Simple_4_Room/no_rubble", "usar-4room-norubble"),
        ("Simple_4_Room/seen_rubble", "usar-4room"),
    ],
)
def test_legacy_teachers_distil_to_matching_trees(tmp_path, subdir, env_id) -> None:
    store = ArtifactStore(tmp_path)
    teacher = import_legacy_teacher(
        ImportLegacyConfig(path=REFERENCE / subdir, env=env_id, eval_episodes=10), store
    )
    tree = distill(DistillConfig(), teacher.id, store)
    m = tree.metrics
    assert m["fidelity"] >= 0.95, m
    assert m["tree_return"] >= 0.95 * m["teacher_return"], m


@pytest.mark.parametrize("payload", ["call", "object-scalar"])
def test_a_forged_pickle_is_refused_even_with_a_forged_manifest(distilled, tmp_path, payload):
    """Someone who can write the store swaps tree.pkl and fixes its sha256 and the manifest's
    digest: the restricted unpickler still refuses it, and the marker is never created."""
    import dataclasses

    copy, victim, manifest, marker = _victim_copy(distilled, tmp_path)

    class Evil:
        def __reduce__(self):
            if payload == "call":
                return (Path.write_text, (marker, "x"))
            # a numpy object scalar: its bytes would be read as a pointer
            multiarray = np._core.multiarray if hasattr(np, "_core") else np.core.multiarray
            return (multiarray.scalar, (np.dtype(object), b"\0" * 8))

    data = pickle.dumps({"medic": Evil()})
    (victim.path(manifest) / "tree.pkl").write_bytes(data)
    outputs = dict(manifest.outputs)
    outputs["tree.pkl"] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    forged = dataclasses.replace(manifest, outputs=outputs, names=())
    forged = dataclasses.replace(forged, digest=forged.expected_digest())
    (victim.path(manifest) / "manifest.json").write_text(forged.to_json() + "\n")
    assert victim.verify(manifest.id)[0].ok  # without a signing key the forgery is consistent
    with pytest.raises(CorruptArtifactError, match="tree.pkl holds more than decision trees"):
        load_tree_estimators(victim, "tiny-tree")
    assert not marker.exists()
    signed = ArtifactStore(copy, key="lab-secret")  # a keyed store refuses the manifest itself
    with pytest.raises(CorruptArtifactError, match="not signed"):
        load_tree_estimators(signed, "tiny-tree")
