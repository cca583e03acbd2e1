"""Explanations from tree arrays: hand-computed toy paths, and equality with sklearn trees."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from sklearn.tree import DecisionTreeClassifier

from eaa_cli.trees.paths import (
    Condition,
    Explanation,
    TreeArrays,
    TreePolicy,
    input_feature_names,
    masked_greedy,
    plot_tree,
    render_text,
    render_tree_text,
    tree_inputs,
)

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "usar_legacy_viper"
ACTIONS = ("up", "right", "down", "left", "triage", "dig")
FEATURES = ("room 0: victim seen", "room 0: rubble seen", "room 2: victim seen")


def toy_tree() -> TreeArrays:
    """Root: x1 <= 0.5 ? (node 1: x2 <= 0.5 ? leaf 2 : leaf 3) : leaf 4; classes {0, 4, 5}."""
    return TreeArrays(
        feature=[1, 2, -2, -2, -2],
        threshold=[0.5, 0.5, -2.0, -2.0, -2.0],
        children_left=[1, 2, -1, -1, -1],
        children_right=[4, 3, -1, -1, -1],
        value=[
            [0.4, 0.4, 0.2],
            [0.6, 0.4, 0.0],
            [0.9, 0.1, 0.0],
            [0.03, 0.97, 0.0],
            [0.0, 0.0, 1.0],
        ],
        n_node_samples=[10, 6, 3, 3, 4],
        classes=[0, 4, 5],
        feature_names=FEATURES,
        action_names=ACTIONS,
        agent="medic",
    )


def fitted(
    seed: int = 0, n: int = 4000, n_features: int = 16
) -> tuple[DecisionTreeClassifier, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = (rng.random((n, n_features)) < 0.3).astype(np.float32)
    X[:, -1] = rng.random(n).astype(np.float32)  # one continuous feature: non-0.5 thresholds
    y = (2 * X[:, 0] + X[:, 3] + 3 * X[:, 5] * X[:, 7] + (X[:, -1] > 0.7)).astype(int) % 6
    noisy = rng.random(n) < 0.1
    y[noisy] = rng.integers(0, 6, size=int(noisy.sum()))
    clf = DecisionTreeClassifier(random_state=seed).fit(X, y)
    return clf, X


def boundary_states(clf: DecisionTreeClassifier, n_features: int, seed: int = 1) -> np.ndarray:
    """Random states plus states sitting exactly on, and a hair either side of, every threshold."""
    rng = np.random.default_rng(seed)
    X = rng.random((600, n_features))
    t = clf.tree_
    internal = np.flatnonzero(t.children_left >= 0)
    rows = []
    for node in internal:
        for delta in (0.0, 1e-9, -1e-9, 1e-7, -1e-7):
            x = rng.random(n_features)
            x[t.feature[node]] = t.threshold[node] + delta
            rows.append(x)
    return np.concatenate([X, np.asarray(rows)])


# --- toy tree, hand-computed ----------------------------------------------------------------------


def test_toy_tree_structure() -> None:
    tree = toy_tree()
    assert (tree.node_count, tree.max_depth, tree.n_leaves) == (5, 2, 3)
    assert tree.features_used == (1, 2)


def test_toy_tree_predictions() -> None:
    tree = toy_tree()
    X = np.array([[0, 0, 0], [0, 0, 1], [0, 1, 0], [1, 0, 1]], dtype=np.float32)
    assert tree.apply(X).tolist() == [2, 3, 4, 3]
    assert tree.predict(X).tolist() == [0, 4, 5, 4]
    probs = tree.action_probs(X)
    assert probs.shape == (4, 6)
    np.testing.assert_allclose(probs[0], [0.9, 0, 0, 0, 0.1, 0])
    np.testing.assert_allclose(probs[2], [0, 0, 0, 0, 0, 1.0])
    np.testing.assert_allclose(tree.predict_proba(X)[1], [0.03, 0.97, 0.0])


def test_toy_tree_explanation() -> None:
    tree = toy_tree()
    expl = tree.explain_one(np.array([1.0, 0.0, 1.0]))
    assert expl.conditions == (
        Condition(1, "room 0: rubble seen", "<=", 0.5, 0.0, 0),
        Condition(2, "room 2: victim seen", ">", 0.5, 1.0, 1),
    )
    assert (expl.leaf_id, expl.leaf_action, expl.leaf_action_name) == (3, 4, "triage")
    assert expl.confidence == pytest.approx(0.97)
    assert expl.agent == "medic"
    assert expl.node_ids == (0, 1, 3)
    assert expl.render_text() == (
        "room 0: rubble seen <= 0.5 AND room 2: victim seen > 0.5 → triage (0.97)"
    )
    assert expl.to_dict()["conditions"][1] == {
        "feature_idx": 2,
        "feature_name": "room 2: victim seen",
        "op": ">",
        "threshold": 0.5,
        "value": 1.0,
    }


def test_batched_explanation_arrays() -> None:
    tree = toy_tree()
    batch = tree.explain(np.array([[0, 0, 0], [0, 1, 0]], dtype=np.float32))
    assert batch.nodes.tolist() == [[0, 1, 2], [0, 4, -1]]
    assert batch.path_length.tolist() == [2, 1]
    assert batch.leaf.tolist() == [2, 4]
    assert batch.leaf_action.tolist() == [0, 5]
    np.testing.assert_allclose(batch.confidence, [0.9, 1.0])
    assert [e.render_text() for e in batch] == [
        "room 0: rubble seen <= 0.5 AND room 2: victim seen <= 0.5 → up (0.90)",
        "room 0: rubble seen > 0.5 → dig (1.00)",
    ]


def test_single_leaf_tree_renders_always() -> None:
    leaf = TreeArrays(
        feature=[-2],
        threshold=[-2.0],
        children_left=[-1],
        children_right=[-1],
        value=[[1.0]],
        n_node_samples=[5],
        classes=[4],
        feature_names=FEATURES,
        action_names=ACTIONS,
    )
    expl = leaf.explain_one(np.zeros(3))
    assert expl.conditions == () and expl.leaf_id == 0 and leaf.max_depth == 0
    assert render_text(expl) == "(always) → triage (1.00)"


def test_float32_comparison_on_boundary() -> None:
    """0.1 in float32 is 0.10000000149...; 0.1000000016 exceeds it in float64 but rounds onto it."""
    thr = float(np.float32(0.1))
    tree = TreeArrays(
        feature=[0, -2, -2],
        threshold=[thr, -2.0, -2.0],
        children_left=[1, -1, -1],
        children_right=[2, -1, -1],
        value=[[0.5, 0.5], [1.0, 0.0], [0.0, 1.0]],
        n_node_samples=[2, 1, 1],
        classes=[0, 1],
        feature_names=FEATURES,
        action_names=ACTIONS,
    )
    x = np.array([0.1000000016, 0.0, 0.0])
    assert x[0] > thr and float(np.float32(x[0])) <= thr
    assert tree.apply(x[None]).tolist() == [1]  # left, as sklearn (float32) decides
    assert tree.leaf_of(x) == 1
    assert tree.explain_one(x).conditions[0].op == "<="


def test_rejects_nan_and_bad_shapes() -> None:
    tree = toy_tree()
    with pytest.raises(ValueError, match="NaN"):
        tree.apply(np.array([[np.nan, 0, 0]]))
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        tree.apply(np.zeros((2, 4)))


def test_masked_greedy_and_fallback() -> None:
    probs = np.array([[0.1, 0.6, 0.3], [0.5, 0.0, 0.5], [1.0, 0.0, 0.0], [0.2, 0.4, 0.4]])
    masks = np.array([[1, 0, 1], [1, 1, 1], [0, 1, 1], [1, 1, 1]])
    # row 0: best available is 2; row 1: tie -> lowest index; row 2: no available mass -> first
    # available (1); row 3: tie between 1 and 2 -> 1
    assert masked_greedy(probs, masks).tolist() == [2, 0, 1, 1]


def test_tree_inputs_modes() -> None:
    obs = np.array([[1.0, 0.0], [0.0, 1.0]], dtype=np.float32)
    assert tree_inputs(obs, None, 0, n_actions=3, mode="obs").tolist() == obs.tolist()
    x = tree_inputs(obs, np.array([2, -1]), 4, n_actions=3, mode="obs+last_action+step")
    assert x.tolist() == [[1, 0, 0, 0, 1, 4], [0, 1, 0, 0, 0, 4]]
    assert input_feature_names(("a", "b"), ("l", "r", "s"), "obs+last_action") == (
        "a",
        "b",
        "last action: l",
        "last action: r",
        "last action: s",
    )
    with pytest.raises(ValueError, match="input mode"):
        tree_inputs(obs, None, 0, n_actions=3, mode="history")


def test_one_step_inputs_equal_the_stacked_path() -> None:
    rng = np.random.default_rng(0)
    for mode in ("obs+last_action", "obs+last_action+step"):
        for _ in range(50):
            obs = rng.random((3, 5)).astype(np.float32)
            prev = None if rng.random() < 0.2 else rng.integers(-1, 4, size=3)
            step = int(rng.integers(0, 100))
            one = tree_inputs(obs, prev, step, n_actions=4, mode=mode)
            stacked = tree_inputs(
                obs[None],
                None if prev is None else prev[None],
                np.array([step]),
                n_actions=4,
                mode=mode,
            )[0]
            assert one.dtype == np.float32 and one.tobytes() == stacked.tobytes()


# --- fitted sklearn trees -------------------------------------------------------------------------


def test_paths_equal_sklearn_decision_path() -> None:
    clf, X = fitted()
    tree = TreeArrays.from_sklearn(
        clf, feature_names=[f"f{i}" for i in range(16)], action_names=ACTIONS
    )
    assert tree.node_count > 100  # a real tree, not a stump
    states = boundary_states(clf, 16)
    batch = tree.explain(states)
    indicator = clf.decision_path(states.astype(np.float32))
    for i in range(states.shape[0]):
        expected = indicator.indices[indicator.indptr[i] : indicator.indptr[i + 1]].tolist()
        expl = batch[i]
        assert list(expl.node_ids) == expected, i
        assert expl.holds(states[i])
        assert tree.explain_one(states[i]) == expl  # the one-state Python walk agrees
        names = tuple(c.feature_name for c in expl.conditions)
        assert tree.tested_feature_names(states[i]) == names  # first walk, then remembered
        assert tree.tested_feature_names(states[i]) == names
        for cond in expl.conditions:  # the observed value is the float32 the tree compared
            assert cond.value == float(np.float32(states[i, cond.feature_idx]))
    np.testing.assert_array_equal(batch.leaf, clf.apply(states.astype(np.float32)))
    assert (tree.max_depth, tree.n_leaves) == (clf.get_depth(), clf.get_n_leaves())


def test_batched_predictions_equal_sklearn() -> None:
    clf, _ = fitted(seed=3)
    tree = TreeArrays.from_sklearn(
        clf, feature_names=[f"f{i}" for i in range(16)], action_names=ACTIONS
    )
    states = boundary_states(clf, 16, seed=4)
    np.testing.assert_array_equal(tree.predict(states), clf.predict(states))
    np.testing.assert_allclose(tree.predict_proba(states), clf.predict_proba(states))
    one = [tree.leaf_of(s) for s in states[:200]]
    np.testing.assert_array_equal(one, clf.apply(states[:200].astype(np.float32)))


def test_json_and_pickle_predict_the_same() -> None:
    clfs = [fitted(seed=s)[0] for s in (5, 6)]
    names = [f"f{i}" for i in range(16)]
    policy = TreePolicy(
        [
            TreeArrays.from_sklearn(c, feature_names=names, action_names=ACTIONS, agent=a)
            for c, a in zip(clfs, ("medic", "engineer"), strict=True)
        ],
        ("medic", "engineer"),
    )
    restored = TreePolicy.from_dict(json.loads(json.dumps(policy.to_dict())))
    unpickled = pickle.loads(pickle.dumps(clfs))
    states = boundary_states(clfs[0], 16, seed=7)
    for i in range(2):
        tree = restored.tree(i)
        np.testing.assert_array_equal(tree.predict(states), unpickled[i].predict(states))
        np.testing.assert_array_equal(tree.threshold, clfs[i].tree_.threshold)  # exact floats
    assert restored.agents == ("medic", "engineer") and restored.input_mode == "obs"


def test_tree_policy_acts_masked() -> None:
    policy = TreePolicy([toy_tree(), toy_tree()], ("medic", "engineer"))
    obs = np.array([[0, 0, 1], [0, 0, 1]], dtype=np.float32)  # both reach leaf 3 (triage 0.97)
    masks = np.array([[1, 1, 1, 1, 1, 0], [1, 1, 1, 1, 0, 1]], dtype=np.int8)
    # the engineer cannot triage: its best available action is up (0.03)
    assert policy.act(obs, masks).tolist() == [4, 0]
    assert [e.leaf_action_name for e in policy.explain(obs)] == ["triage", "triage"]


def test_render_tree_text_and_png(tmp_path: Path) -> None:
    text = render_tree_text(toy_tree())
    assert text.splitlines() == [
        "|--- room 0: rubble seen <= 0.5",
        "|   |--- room 2: victim seen <= 0.5",
        "|   |   |--- → up (0.90, 3 samples)",
        "|   |--- room 2: victim seen > 0.5",
        "|   |   |--- → triage (0.97, 3 samples)",
        "|--- room 0: rubble seen > 0.5",
        "|   |--- → dig (1.00, 4 samples)",
    ]
    out = plot_tree(toy_tree(), tmp_path / "t.png", title="toy")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_explanation_render_function() -> None:
    c = Condition(8, "room 2: victim seen", ">", 0.5, 1.0, 0)
    assert render_text(Explanation((c,), 2, 4, "triage", 0.974)) == (
        "room 2: victim seen > 0.5 → triage (0.97)"
    )


@pytest.mark.skipif(not REFERENCE.exists(), reason="reference data not available")
def test_paths_on_the_authors_viper_data() -> None:
    """Trees fitted on the original 4-room VIPER dataset: every path equals sklearn's."""
    with (REFERENCE / "D_simple_4_room_no_rubble.pkl").open("rb") as fh:
        rows = pickle.load(fh)
    obs = np.array([r[0] for r in rows], dtype=np.float32)  # (352, 2, 16)
    actions = np.array([r[1] for r in rows])
    for i in range(2):
        clf = DecisionTreeClassifier(random_state=0).fit(obs[:, i], actions[:, i])
        tree = TreeArrays.from_sklearn(
            clf, feature_names=[f"f{k}" for k in range(16)], action_names=ACTIONS
        )
        batch = tree.explain(obs[:, i])
        indicator = clf.decision_path(obs[:, i])
        for k in range(obs.shape[0]):
            expected = indicator.indices[indicator.indptr[k] : indicator.indptr[k + 1]].tolist()
            assert list(batch[k].node_ids) == expected
        np.testing.assert_array_equal(tree.predict(obs[:, i]), clf.predict(obs[:, i]))
