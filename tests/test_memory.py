"""The student's internal model (trees/memory.py) on a hand-built teacher tree."""

from __future__ import annotations

import json

import numpy as np
import pytest

from eaa_cli.errors import NotFittedError
from eaa_cli.trees.memory import UNDECIDED, InternalModel, render_internal_text
from eaa_cli.trees.paths import TreeArrays


@pytest.fixture()
def tree() -> TreeArrays:
    """node 0: a <= 0.5 ? 1 : 2; node 1: leaf x; node 2: b <= 0.5 ? 3 : 4; 3: leaf y; 4: leaf z."""
    return TreeArrays(
        feature=[0, -2, 1, -2, -2],
        threshold=[0.5, -2.0, 0.5, -2.0, -2.0],
        children_left=[1, -1, 3, -1, -1],
        children_right=[2, -1, 4, -1, -1],
        value=[[0.4, 0.4, 0.2], [0.9, 0.1, 0.0], [0.1, 0.5, 0.4], [0.2, 0.8, 0.0], [0.0, 0.3, 0.7]],
        n_node_samples=[10, 4, 6, 3, 3],
        classes=[0, 1, 2],
        feature_names=["a", "b", "c"],
        action_names=["x", "y", "z"],
        agent="medic",
    )


def test_queries_before_fit_raise_and_an_empty_model_is_undecided() -> None:
    model = InternalModel(n_features=3)
    with pytest.raises(NotFittedError):
        model.decide_one([0.0, 0.0, 0.0])
    model.fit([])
    assert model.decide_one([0.0, 0.0, 0.0]) == (UNDECIDED, -1, -1)
    assert model.decide(np.zeros((2, 3)))[0].tolist() == [UNDECIDED, UNDECIDED]
    assert model.n_nodes == 0


def test_one_path_keeps_only_the_received_directions(tree: TreeArrays) -> None:
    model = InternalModel(n_features=3).fit([tree.explain_one([1.0, 0.0, 0.0])])
    assert model.n_nodes == 3  # nodes 0, 2 and leaf 3
    assert model.decide_one([1.0, 0.0, 0.0]) == (1, 3, 0)
    assert model.decide_one([0.0, 0.0, 0.0])[0] == UNDECIDED  # left of the root never received
    assert model.decide_one([1.0, 1.0, 0.0])[0] == UNDECIDED  # right of node 2 never received


def test_a_path_received_once_answers_a_different_state_on_the_same_branch(
    tree: TreeArrays,
) -> None:
    model = InternalModel(n_features=3).fit([tree.explain_one([1.0, 0.0, 0.0])])
    # a different state: other values, an untested feature far off, same tests passed
    assert model.decide_one([0.51, 0.5, 123.0])[:2] == (1, 3)


def test_merging_paths_grows_the_union_until_it_equals_the_tree(tree: TreeArrays) -> None:
    model = InternalModel(n_features=3).fit([tree.explain_one([1.0, 0.0, 0.0])])
    model.add(tree.explain_one([0.0, 0.0, 0.0]))
    assert model.n_nodes == 4
    assert model.decide_one([0.2, 9.0, 0.0])[0] == 0
    model.add(tree.explain_one([1.0, 1.0, 0.0]))
    assert model.n_nodes == 5 == tree.node_count
    X = np.random.default_rng(0).uniform(-1, 2, size=(200, 3))
    assert model.decide(X)[0].tolist() == tree.predict(X).tolist()


def test_the_last_received_action_decides_a_leaf_and_duplicates_share_an_id(
    tree: TreeArrays,
) -> None:
    path = tree.explain_one([1.0, 0.0, 0.0])
    model = InternalModel(n_features=3).fit([])
    assert model.add(path) == 0
    assert model.add(path) == 0  # identical (path, action): same id, count 2
    assert model.add(path, action=2) == 1  # same leaf, another advised action overwrites
    assert model.decide_one([1.0, 0.0, 0.0]) == (2, 3, 1)
    assert model.n_received_ == 3 and model.n_explanations == 2 and model.n_nodes == 3
    assert model.to_dict()["explanations"][0]["count"] == 2


def test_batched_decisions_equal_one_state_decisions(tree: TreeArrays) -> None:
    model = InternalModel(n_features=3).fit(
        [tree.explain_one([1.0, 0.0, 0.0]), tree.explain_one([0.0, 0.0, 0.0])]
    )
    X = np.random.default_rng(1).uniform(-1, 2, size=(300, 3)).astype(np.float32)
    actions, leaves = model.decide(X)
    one = [model.decide_one(x) for x in X]
    assert actions.tolist() == [a for a, _, _ in one]
    assert leaves.tolist() == [leaf for _, leaf, _ in one]
    assert (actions == UNDECIDED).any() and (actions != UNDECIDED).any()


def test_boundary_values_go_left_as_in_the_tree(tree: TreeArrays) -> None:
    model = InternalModel(n_features=3).fit([tree.explain_one([0.5, 0.0, 0.0])])
    assert model.decide_one([0.5, 0.0, 0.0])[0] == 0  # x <= t goes left
    above = np.nextafter(np.float32(0.5), np.float32(1))  # float32 on every numpy
    assert model.decide_one([above, 0.0, 0.0])[0] == UNDECIDED


def test_json_round_trip_keeps_decisions(tree: TreeArrays) -> None:
    model = InternalModel(n_features=3, agent="medic").fit(
        [tree.explain_one([1.0, 0.0, 0.0]), tree.explain_one([1.0, 1.0, 0.0])]
    )
    doc = json.loads(json.dumps(model.to_dict()))
    again = InternalModel.from_dict(doc)
    X = np.random.default_rng(2).uniform(-1, 2, size=(100, 3))
    assert again.decide(X)[0].tolist() == model.decide(X)[0].tolist()
    assert again.to_dict() == model.to_dict()
    assert again.n_nodes == 4 and again.agent == "medic"


def test_a_path_from_another_tree_is_refused(tree: TreeArrays) -> None:
    other = TreeArrays(
        feature=[2, -2, -2],
        threshold=[0.5, -2.0, -2.0],
        children_left=[1, -1, -1],
        children_right=[2, -1, -1],
        value=[[0.5, 0.5, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        n_node_samples=[2, 1, 1],
        classes=[0, 1, 2],
        feature_names=["a", "b", "c"],
        action_names=["x", "y", "z"],
    )
    model = InternalModel(n_features=3).fit([tree.explain_one([1.0, 0.0, 0.0])])
    with pytest.raises(ValueError, match="node 0 tests feature"):
        model.add(other.explain_one([0.0, 0.0, 0.0]))


def test_render_shows_undecided_branches(tree: TreeArrays) -> None:
    model = InternalModel(n_features=3).fit([tree.explain_one([1.0, 0.0, 0.0])])
    text = render_internal_text(model, action_names=["x", "y", "z"])
    assert text.splitlines() == [
        "|--- a <= 0.5",
        "|   |--- (undecided)",
        "|--- a > 0.5",
        "|   |--- b <= 0.5",
        "|   |   |--- → y (explanation 0)",
        "|   |--- b > 0.5",
        "|   |   |--- (undecided)",
    ]
