"""Explanations: decision paths of distilled trees, from version-independent arrays.

A distilled tree is kept as plain arrays (:class:`TreeArrays`: ``feature``, ``threshold``,
``children_left``/``children_right``, ``value``, ``n_node_samples``, ``classes``, feature and action
names), read from a fitted scikit-learn ``DecisionTreeClassifier`` or from ``tree.json``. Everything
here is numpy: prediction, the masked greedy tree policy (:class:`TreePolicy`) and explanations need
no sklearn and no pickle.

An explanation (paper §III, DESIGN.md §5.2) is the root-to-leaf path of a state: one
:class:`Condition` ``(feature index, feature name, "<=" or ">", threshold, observed value)`` per
split, then the leaf's action and confidence (the leaf's top class probability).
:meth:`TreeArrays.explain` answers a whole batch of states with one vectorised walk (one numpy step
per tree level), and :func:`render_text` prints a path as ``"room 2: victim seen > 0.5 AND room 2:
rubble seen <= 0.5 → triage (0.97)"``.

Notes
-----
Comparisons are made as sklearn makes them: the observation is cast to float32 first, then compared
with the float64 threshold (``x <= t`` goes left). sklearn's thresholds are float64 midpoints of
float32 values, so comparing a float64 observation directly could flip a boundary case. NaN
observations are rejected. Since sklearn 1.4.1 ``tree_.value`` holds class fractions;
:meth:`TreeArrays.from_sklearn` normalises each row, so the arrays are the same whichever sklearn
wrote them.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "TREE_JSON_SCHEMA",
    "INPUT_MODES",
    "InputMode",
    "tree_inputs",
    "input_feature_names",
    "Condition",
    "Explanation",
    "ExplanationBatch",
    "TreeArrays",
    "TreePolicy",
    "masked_greedy",
    "render_text",
    "render_tree_text",
    "plot_tree",
]

logger = logging.getLogger(__name__)

TREE_JSON_SCHEMA = "eaa.tree.v1"
"""``schema`` field of ``tree.json``."""

_LEAF = -1  # sklearn.tree._tree.TREE_LEAF
_MAX_CACHED_CONDITIONS = 100_000  # shared Condition tuples per tree (bounded for real-valued obs)

InputMode = Literal["obs", "obs+last_action", "obs+last_action+step"]
INPUT_MODES: tuple[str, ...] = ("obs", "obs+last_action", "obs+last_action+step")
"""What a tree reads: the observation only (the original); plus a one-hot of the agent's own
previous executed action (the non-recurrent part of a COMA actor's input); plus the step index."""


def tree_inputs(
    obs: NDArray[np.number[Any]],
    prev_actions: NDArray[np.integer[Any]] | None,
    step: NDArray[np.integer[Any]] | int,
    *,
    n_actions: int,
    mode: str,
) -> NDArray[np.float32]:
    """The tree input vectors for observations, per :data:`INPUT_MODES`.

    Parameters
    ----------
    obs : (..., n_agents, obs_dim) observations
    prev_actions : (..., n_agents) each agent's previous EXECUTED action, -1 at the first step
        (None = first step); used by the ``last_action`` modes
    step : (...) step index within the episode (0 = first); used by the ``step`` mode
    n_actions : size of the action space

    Returns
    -------
    (..., n_agents, n_features) float32: ``obs ++ onehot(prev action) (zeros at the first step) ++
    [step]``.
    """
    if mode not in INPUT_MODES:
        raise ValueError(f"input mode must be one of {', '.join(INPUT_MODES)}; got {mode!r}")
    x = np.asarray(obs, dtype=np.float32)
    if mode == "obs":
        return x
    if x.ndim == 2 and np.ndim(step) == 0:  # one step of one episode: the advising loop's case
        return _step_inputs(x, prev_actions, step, n_actions, mode == "obs+last_action+step")
    parts = [x]
    prev = (
        np.full(x.shape[:-1], -1, dtype=np.int64)
        if prev_actions is None
        else np.asarray(prev_actions, dtype=np.int64)
    )
    onehot = (prev[..., None] == np.arange(n_actions)).astype(np.float32)
    parts.append(onehot)
    if mode == "obs+last_action+step":
        t = np.broadcast_to(np.asarray(step, dtype=np.float32)[..., None], x.shape[:-1])
        parts.append(t[..., None])
    return np.concatenate(parts, axis=-1)


def _step_inputs(
    x: NDArray[np.float32],
    prev_actions: NDArray[np.integer[Any]] | None,
    step: Any,
    n_actions: int,
    with_step: bool,
) -> NDArray[np.float32]:
    """:func:`tree_inputs` of one step ``(n_agents, obs_dim)``, written into one array."""
    n, d = x.shape
    out = np.zeros((n, d + n_actions + int(with_step)), dtype=np.float32)
    out[:, :d] = x
    if prev_actions is not None:
        prev = np.asarray(prev_actions, dtype=np.int64).reshape(n)
        rows = np.flatnonzero((prev >= 0) & (prev < n_actions))
        out[rows, d + prev[rows]] = 1.0
    if with_step:
        out[:, -1] = np.asarray(step, dtype=np.float32)
    return out


def input_feature_names(
    feature_names: Sequence[str], action_names: Sequence[str], mode: str
) -> tuple[str, ...]:
    """Names of the tree input features for ``mode`` (e.g. "last action: up", "steps taken")."""
    if mode not in INPUT_MODES:
        raise ValueError(f"input mode must be one of {', '.join(INPUT_MODES)}; got {mode!r}")
    names = list(feature_names)
    if mode != "obs":
        names += [f"last action: {a}" for a in action_names]
    if mode == "obs+last_action+step":
        names.append("steps taken")
    return tuple(names)


# --------------------------------------------------------------------------------------------------
# Explanation records
# --------------------------------------------------------------------------------------------------


class Condition(NamedTuple):
    """One test on a decision path; :meth:`to_dict` is the event form (``eaa.Explanation.v1``)."""

    feature_idx: int
    """index of the tested observation feature"""
    feature_name: str
    """its human name, e.g. "room 2: victim seen" """
    op: Literal["<=", ">"]
    """"<=" when the state went to the left child, ">" to the right"""
    threshold: float
    """split threshold (float64 midpoint of float32 values, as sklearn stores it)"""
    value: float
    """the state's value of the feature (as float32, the value the tree compared)"""
    node_id: int
    """node index of the split in the teacher tree (the internal model keys on it)"""

    def holds(self, x: NDArray[np.number[Any]]) -> bool:
        """True if observation ``x`` passes this test (float32 comparison, as the tree)."""
        v = float(np.float32(x[self.feature_idx]))
        return v <= self.threshold if self.op == "<=" else v > self.threshold

    def to_dict(self) -> dict[str, Any]:
        """The keys of ``events.Condition``: feature_idx, feature_name, op, threshold, value."""
        return {
            "feature_idx": self.feature_idx,
            "feature_name": self.feature_name,
            "op": self.op,
            "threshold": self.threshold,
            "value": self.value,
        }


class Explanation(NamedTuple):
    """The decision path of one state: conditions root first, then the leaf and its action.

    A named tuple (immutable, cheap to build in bulk), compared by value.
    """

    conditions: tuple[Condition, ...]
    """one test per split on the path, root first (empty if the root is a leaf)"""
    leaf_id: int
    """node index of the leaf reached"""
    leaf_action: int
    """the leaf's top action (lowest index on ties, as sklearn's ``predict``)"""
    leaf_action_name: str
    """its human name"""
    confidence: float
    """the leaf's probability of ``leaf_action`` (its top class fraction)"""
    agent: str | None = None
    """the agent whose tree produced it, when known"""

    @property
    def node_ids(self) -> tuple[int, ...]:
        """Every node on the path, root first, the leaf last."""
        return tuple(c.node_id for c in self.conditions) + (self.leaf_id,)

    def holds(self, x: NDArray[np.number[Any]]) -> bool:
        """True if observation ``x`` satisfies every condition (it would reach the same leaf)."""
        return all(c.holds(x) for c in self.conditions)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values, with the condition keys of the ``eaa.Explanation.v1`` event."""
        return {
            "agent": self.agent,
            "leaf_id": self.leaf_id,
            "conditions": [c.to_dict() for c in self.conditions],
            "leaf_action": self.leaf_action,
            "leaf_action_name": self.leaf_action_name,
            "confidence": self.confidence,
        }

    def render_text(self, *, precision: int = 4) -> str:
        """Shorthand for :func:`render_text`."""
        return render_text(self, precision=precision)


def _fmt_threshold(value: float, precision: int) -> str:
    return f"{value:.{precision}g}"


def render_text(explanation: Explanation, *, precision: int = 4) -> str:
    """One line: ``"room 2: victim seen > 0.5 AND room 2: rubble seen <= 0.5 → triage (0.97)"``.

    Thresholds are printed with ``precision`` significant digits, the confidence with two decimals.
    A path without splits reads ``"(always) → triage (1.00)"``.

    Examples
    --------
    >>> c = Condition(8, "room 2: victim seen", ">", 0.5, 1.0, 0)
    >>> render_text(Explanation((c,), 2, 4, "triage", 0.97))
    'room 2: victim seen > 0.5 → triage (0.97)'
    """
    tests = " AND ".join(
        f"{c.feature_name} {c.op} {_fmt_threshold(c.threshold, precision)}"
        for c in explanation.conditions
    )
    return f"{tests or '(always)'} → {explanation.leaf_action_name} ({explanation.confidence:.2f})"


# --------------------------------------------------------------------------------------------------
# Batched explanations
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExplanationBatch:
    """The decision paths of a batch of states as arrays; index it for :class:`Explanation` objects.

    Attributes
    ----------
    tree : the tree that was walked
    X : (n, n_features) float32 states (as compared)
    nodes : (n, max_depth + 1) int64 node ids along each path, root first, then -1 padding
    path_length : (n,) int64 splits on each path; the leaf is ``nodes[i, path_length[i]]``
    leaf : (n,) int64 leaf ids
    leaf_action : (n,) int64 the leaves' top actions
    confidence : (n,) float64 the leaves' top probabilities
    """

    tree: TreeArrays
    X: NDArray[np.float32]
    nodes: NDArray[np.int64]
    path_length: NDArray[np.int64]
    leaf: NDArray[np.int64]
    leaf_action: NDArray[np.int64]
    confidence: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.leaf.shape[0])

    def __getitem__(self, i: int) -> Explanation:
        n_split = int(self.path_length[i])
        return self.tree._explanation(
            self.nodes[i, : n_split + 1].tolist(), self.X[i].tolist(), n_split
        )

    def __iter__(self) -> Iterator[Explanation]:
        make = self.tree._explanation
        for path, values, n_split in zip(
            self.nodes.tolist(), self.X.tolist(), self.path_length.tolist(), strict=True
        ):
            yield make(path, values, n_split)


# --------------------------------------------------------------------------------------------------
# Tree arrays
# --------------------------------------------------------------------------------------------------


def _as_int_array(values: Any, name: str) -> NDArray[np.int64]:
    arr = np.asarray(values, dtype=np.int64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D; got shape {arr.shape}")
    return arr


class TreeArrays:
    """One fitted decision tree as plain arrays: traversal, prediction and explanations in numpy.

    Build it with :meth:`from_sklearn` or :meth:`from_dict` (the ``tree.json`` form); the
    constructor only checks shapes. Actions are indices into ``action_names``; ``classes`` maps the
    tree's class columns to actions (a tree fitted on data without some action has fewer columns).

    Parameters
    ----------
    feature : (n_nodes,) split feature per node, -2 at leaves
    threshold : (n_nodes,) split threshold per node (float64), x <= t goes left
    children_left, children_right : (n_nodes,) child ids, -1 at leaves
    value : (n_nodes, n_classes) class fractions per node (rows sum to 1)
    n_node_samples : (n_nodes,) training samples reaching each node
    classes : (n_classes,) sorted action index of each class column
    feature_names : one name per observation feature
    action_names : one name per action (``len(action_names)`` = size of the action space)
    agent : the agent the tree acts for, if any
    """

    def __init__(
        self,
        *,
        feature: Sequence[int] | NDArray[np.integer[Any]],
        threshold: Sequence[float] | NDArray[np.floating[Any]],
        children_left: Sequence[int] | NDArray[np.integer[Any]],
        children_right: Sequence[int] | NDArray[np.integer[Any]],
        value: Sequence[Sequence[float]] | NDArray[np.floating[Any]],
        n_node_samples: Sequence[int] | NDArray[np.integer[Any]],
        classes: Sequence[int] | NDArray[np.integer[Any]],
        feature_names: Sequence[str],
        action_names: Sequence[str],
        agent: str | None = None,
    ) -> None:
        self.feature = _as_int_array(feature, "feature")
        self.threshold = np.asarray(threshold, dtype=np.float64)
        self.children_left = _as_int_array(children_left, "children_left")
        self.children_right = _as_int_array(children_right, "children_right")
        self.value = np.asarray(value, dtype=np.float64)
        self.n_node_samples = _as_int_array(n_node_samples, "n_node_samples")
        self.classes = _as_int_array(classes, "classes")
        self.feature_names = tuple(str(n) for n in feature_names)
        self.action_names = tuple(str(n) for n in action_names)
        self.agent = agent
        n_nodes = self.feature.shape[0]
        for name in ("threshold", "children_left", "children_right", "n_node_samples"):
            if getattr(self, name).shape != (n_nodes,):
                raise ValueError(f"{name} must have shape ({n_nodes},)")
        if self.value.shape != (n_nodes, self.classes.shape[0]):
            raise ValueError(f"value must have shape ({n_nodes}, {self.classes.shape[0]})")
        if n_nodes == 0:
            raise ValueError("a tree needs at least one node")
        if self.classes.size and (
            self.classes.min() < 0 or self.classes.max() >= len(self.action_names)
        ):
            raise ValueError(f"classes {self.classes.tolist()} exceed the {self.n_actions} actions")
        internal = self.children_left != _LEAF
        if np.any(self.feature[internal] < 0) or np.any(
            self.feature[internal] >= len(self.feature_names)
        ):
            raise ValueError("split features exceed the feature names")

        # --- derived, for the walk: leaves loop onto themselves, so every state can take the
        # same number of steps (max_depth) without masking
        idx = np.arange(n_nodes)
        self._walk_feature = np.where(internal, self.feature, 0)
        self._walk_left = np.where(internal, self.children_left, idx)
        self._walk_right = np.where(internal, self.children_right, idx)
        self._walk_threshold = np.where(internal, self.threshold, np.inf)
        top = self.value.argmax(axis=1)  # ties -> lowest class index, as sklearn's predict
        self._leaf_action = self.classes[top] if self.classes.size else np.zeros(n_nodes, np.int64)
        self._leaf_confidence = self.value[idx, top]
        full = np.zeros((n_nodes, self.n_actions), dtype=np.float64)
        full[:, self.classes] = self.value
        self._action_value = full
        self._depth = self._node_depths()
        # python lists for the one-state walk used by rollouts (faster than numpy on one row)
        self._feature_list = self.feature.tolist()
        self._threshold_list = self.threshold.tolist()
        self._left_list = self.children_left.tolist()
        self._right_list = self.children_right.tolist()
        self._leaf_action_list = self._leaf_action.tolist()
        self._leaf_confidence_list = self._leaf_confidence.tolist()
        self._conditions: dict[tuple[int, float], Condition] = {}
        self._leaf_tested: dict[int, tuple[str, ...]] = {}

    # --- construction -------------------------------------------------------------------------

    @classmethod
    def from_sklearn(
        cls,
        estimator: Any,
        *,
        feature_names: Sequence[str],
        action_names: Sequence[str],
        agent: str | None = None,
    ) -> TreeArrays:
        """The arrays of a fitted single-output ``DecisionTreeClassifier`` (classes = actions)."""
        t = estimator.tree_
        value = np.asarray(t.value[:, 0, :], dtype=np.float64)
        value = value / np.maximum(value.sum(axis=1, keepdims=True), np.finfo(np.float64).tiny)
        if len(feature_names) != estimator.n_features_in_:
            raise ValueError(
                f"{len(feature_names)} feature names for a tree over {estimator.n_features_in_}"
            )
        return cls(
            feature=t.feature,
            threshold=t.threshold,
            children_left=t.children_left,
            children_right=t.children_right,
            value=value,
            n_node_samples=t.n_node_samples,
            classes=np.asarray(estimator.classes_, dtype=np.int64),
            feature_names=feature_names,
            action_names=action_names,
            agent=agent,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values (a per-agent entry of ``tree.json``); :meth:`from_dict` inverts it."""
        return {
            "agent": self.agent,
            "n_features": self.n_features,
            "feature_names": list(self.feature_names),
            "action_names": list(self.action_names),
            "classes": self.classes.tolist(),
            "feature": self.feature.tolist(),
            "threshold": self.threshold.tolist(),
            "children_left": self.children_left.tolist(),
            "children_right": self.children_right.tolist(),
            "value": self.value.tolist(),
            "n_node_samples": self.n_node_samples.tolist(),
            "node_count": self.node_count,
            "max_depth": self.max_depth,
            "n_leaves": self.n_leaves,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TreeArrays:
        """Rebuild from :meth:`to_dict` output (raises ``KeyError``/``ValueError`` if malformed)."""
        tree = cls(
            feature=data["feature"],
            threshold=data["threshold"],
            children_left=data["children_left"],
            children_right=data["children_right"],
            value=data["value"],
            n_node_samples=data["n_node_samples"],
            classes=data["classes"],
            feature_names=data["feature_names"],
            action_names=data["action_names"],
            agent=data.get("agent"),
        )
        if int(data.get("n_features", tree.n_features)) != tree.n_features:
            raise ValueError("n_features does not match the feature names")
        return tree

    # --- structure ----------------------------------------------------------------------------

    @property
    def n_features(self) -> int:
        """Length of the observations the tree reads."""
        return len(self.feature_names)

    @property
    def n_actions(self) -> int:
        """Size of the action space."""
        return len(self.action_names)

    @property
    def node_count(self) -> int:
        """Number of nodes (splits + leaves)."""
        return int(self.feature.shape[0])

    @property
    def n_leaves(self) -> int:
        """Number of leaves."""
        return int(np.sum(self.children_left == _LEAF))

    @property
    def max_depth(self) -> int:
        """Depth of the deepest leaf (0 for a single-leaf tree), as sklearn's ``get_depth()``."""
        return int(self._depth.max())

    @property
    def features_used(self) -> tuple[int, ...]:
        """Sorted feature indices that appear in some split."""
        return tuple(sorted(set(self.feature[self.children_left != _LEAF].tolist())))

    def _node_depths(self) -> NDArray[np.int64]:
        depth = np.zeros(self.node_count, dtype=np.int64)
        # sklearn numbers children after their parent, but do not rely on it: breadth-first
        frontier = [0]
        while frontier:
            nxt = []
            for node in frontier:
                for child in (self.children_left[node], self.children_right[node]):
                    if child != _LEAF:
                        depth[child] = depth[node] + 1
                        nxt.append(int(child))
            frontier = nxt
        return depth

    # --- batched queries ----------------------------------------------------------------------

    def _check_X(self, X: NDArray[np.number[Any]]) -> NDArray[np.float32]:
        X32 = np.asarray(X, dtype=np.float32)
        if X32.ndim == 1:
            X32 = X32[None, :]
        if X32.ndim != 2 or X32.shape[1] != self.n_features:
            raise ValueError(f"expected states of shape (n, {self.n_features}); got {np.shape(X)}")
        if np.isnan(X32).any():
            raise ValueError(
                "states must not contain NaN (the tree was fitted without missing values)"
            )
        return X32

    def apply(self, X: NDArray[np.number[Any]]) -> NDArray[np.int64]:
        """Leaf id of each state, ``(n, n_features) -> (n,)``, as sklearn's ``apply``."""
        X32 = self._check_X(X)
        rows = np.arange(X32.shape[0])
        node = np.zeros(X32.shape[0], dtype=np.int64)
        for _ in range(self.max_depth):
            go_left = X32[rows, self._walk_feature[node]] <= self._walk_threshold[node]
            node = np.where(go_left, self._walk_left[node], self._walk_right[node])
        return node

    def predict(self, X: NDArray[np.number[Any]]) -> NDArray[np.int64]:
        """The leaves' top actions, ``(n, n_features) -> (n,)`` (equals sklearn's ``predict``)."""
        return self._leaf_action[self.apply(X)]

    def predict_proba(self, X: NDArray[np.number[Any]]) -> NDArray[np.float64]:
        """Class probabilities over ``classes`` (the columns of sklearn's ``predict_proba``)."""
        return self.value[self.apply(X)]

    def action_probs(self, X: NDArray[np.number[Any]]) -> NDArray[np.float64]:
        """Leaf probabilities over all actions, ``(n, n_actions)``; 0 for absent classes."""
        return self._action_value[self.apply(X)]

    def explain(self, X: NDArray[np.number[Any]]) -> ExplanationBatch:
        """The decision paths of a batch of states (one vectorised walk; no sklearn call).

        Returns an :class:`ExplanationBatch`; ``batch[i]`` is the :class:`Explanation` of state i.
        """
        X32 = self._check_X(X)
        n = X32.shape[0]
        rows = np.arange(n)
        depth = self.max_depth
        nodes = np.full((n, depth + 1), -1, dtype=np.int64)
        node = np.zeros(n, dtype=np.int64)
        nodes[:, 0] = 0
        for k in range(depth):
            go_left = X32[rows, self._walk_feature[node]] <= self._walk_threshold[node]
            node = np.where(go_left, self._walk_left[node], self._walk_right[node])
            nodes[:, k + 1] = node
        path_length = self._depth[node]
        # the walk repeats the leaf after reaching it; blank those repeats
        nodes[np.arange(depth + 1)[None, :] > path_length[:, None]] = -1
        return ExplanationBatch(
            tree=self,
            X=X32,
            nodes=nodes,
            path_length=path_length,
            leaf=node,
            leaf_action=self._leaf_action[node],
            confidence=self._leaf_confidence[node],
        )

    def explain_one(self, x: NDArray[np.number[Any]]) -> Explanation:
        """The :class:`Explanation` of one state (``(n_features,)``), walked in Python.

        Same path as :meth:`explain` (float32 comparison); faster for a single state.
        """
        values = np.asarray(x, dtype=np.float32).reshape(-1).tolist()
        if len(values) != self.n_features:
            raise ValueError(f"expected a state of {self.n_features} features; got {np.shape(x)}")
        if any(v != v for v in values):
            raise ValueError("states must not contain NaN (the tree was fitted without NaN)")
        left, right = self._left_list, self._right_list
        feature, threshold = self._feature_list, self._threshold_list
        node = 0
        path = [0]
        while left[node] != _LEAF:
            node = left[node] if values[feature[node]] <= threshold[node] else right[node]
            path.append(node)
        return self._explanation(path, values, len(path) - 1)

    def _explanation(self, path: list[int], values: list[float], n_split: int) -> Explanation:
        """Build the :class:`Explanation` of a walked path (``path[n_split]`` is the leaf)."""
        names, feature = self.feature_names, self._feature_list
        threshold, left = self._threshold_list, self._left_list
        cache = self._conditions
        conditions = []
        new = tuple.__new__  # Condition(...) without the NamedTuple's Python-level __new__
        for k in range(n_split):
            node = path[k]
            f = feature[node]
            # a condition is fixed by (node, observed value): share the immutable tuple between
            # states (USAR features are binary), so bulk explanations allocate little
            cond = cache.get((node, values[f]))
            if cond is None:
                op = "<=" if path[k + 1] == left[node] else ">"
                cond = new(Condition, (f, names[f], op, threshold[node], values[f], node))
                if len(cache) < _MAX_CACHED_CONDITIONS:
                    cache[(node, values[f])] = cond
            conditions.append(cond)
        leaf = path[n_split]
        action = self._leaf_action_list[leaf]
        return new(
            Explanation,
            (
                tuple(conditions),
                leaf,
                action,
                self.action_names[action],
                self._leaf_confidence_list[leaf],
                self.agent,
            ),
        )

    # --- one state, for rollouts ----------------------------------------------------------------

    def leaf_of(self, x: NDArray[np.number[Any]]) -> int:
        """Leaf id of one state ``(n_features,)``, walked in Python (fast for a single row)."""
        values = np.asarray(x, dtype=np.float32).tolist()  # float32 values, compared as sklearn
        left, right = self._left_list, self._right_list
        feature, threshold = self._feature_list, self._threshold_list
        node = 0
        while left[node] != _LEAF:
            node = left[node] if values[feature[node]] <= threshold[node] else right[node]
        return node

    def tested_feature_names(self, x: NDArray[np.number[Any]]) -> tuple[str, ...]:
        """Names of the features the decision path of one state tests, root first: the
        ``feature_name`` of each of ``explain_one(x).conditions``."""
        leaf = self.leaf_of(x)
        names = self._leaf_tested.get(leaf)
        if names is None:  # a leaf's path is unique: walk it once
            names = tuple(c.feature_name for c in self.explain_one(x).conditions)
            self._leaf_tested[leaf] = names
        return names

    def action_probs_one(self, x: NDArray[np.number[Any]]) -> NDArray[np.float64]:
        """Leaf probabilities of one state over the whole action space, ``(n_actions,)``."""
        probs: NDArray[np.float64] = self._action_value[self.leaf_of(x)]
        return probs

    def __repr__(self) -> str:
        return (
            f"TreeArrays(agent={self.agent!r}, nodes={self.node_count}, depth={self.max_depth}, "
            f"leaves={self.n_leaves})"
        )


def masked_greedy(
    probs: NDArray[np.floating[Any]], masks: NDArray[np.integer[Any]]
) -> NDArray[np.int64]:
    """The tree policy's action: the top leaf probability among the AVAILABLE actions.

    Ties go to the lowest action index. Fallback: when the leaf gives probability 0 to every
    available action (its classes are all unavailable here), the lowest-index available action is
    taken. The original instead sampled uniformly over all actions, available or not
    (spec/usar_original.md §4.2); a greedy, always-legal fallback keeps evaluation deterministic and
    legal.

    Parameters
    ----------
    probs : (..., n_actions) leaf probabilities over the action space
    masks : (..., n_actions) availability, 1 = available (at least one per row)
    """
    avail = np.asarray(masks) > 0
    # unavailable entries get -1, so an all-zero available row falls back to its first available
    # action
    scores: NDArray[np.floating[Any]] = np.where(avail, probs, -1.0)
    best: NDArray[np.intp] = scores.argmax(axis=-1)
    return best.astype(np.int64)


# --------------------------------------------------------------------------------------------------
# Per-agent tree policy
# --------------------------------------------------------------------------------------------------


class TreePolicy:
    """One tree per agent, acting greedily among the available actions (the distilled teacher).

    A tree reads the agent's observation, optionally extended by its previous executed action and
    the step index (``input_mode``, :data:`INPUT_MODES`); :meth:`inputs` builds those vectors, so
    callers only track each agent's previous executed action (-1 at the first step) and the step
    index.

    Parameters
    ----------
    trees : one :class:`TreeArrays` per agent, in agent order (index 0 = first agent)
    agents : agent names, same order
    input_mode : what the trees read (default: the observation only)
    """

    def __init__(
        self, trees: Sequence[TreeArrays], agents: Sequence[str], *, input_mode: str = "obs"
    ) -> None:
        if len(trees) != len(agents) or not trees:
            raise ValueError(f"need one tree per agent; got {len(trees)} for {list(agents)}")
        if input_mode not in INPUT_MODES:
            raise ValueError(
                f"input_mode must be one of {', '.join(INPUT_MODES)}; got {input_mode!r}"
            )
        self.trees = tuple(trees)
        self.agents = tuple(agents)
        self.input_mode = input_mode
        first = self.trees[0]
        for tree in self.trees:
            if tree.n_features != first.n_features or tree.n_actions != first.n_actions:
                raise ValueError("every agent's tree must read the same features and actions")
        extra = {
            "obs": 0,
            "obs+last_action": first.n_actions,
            "obs+last_action+step": first.n_actions + 1,
        }
        self.obs_dim = first.n_features - extra[input_mode]
        """length of the env observation (the first ``obs_dim`` tree inputs)"""
        if self.obs_dim < 1:
            raise ValueError(f"trees of {first.n_features} features cannot read {input_mode!r}")

    @property
    def n_agents(self) -> int:
        """Number of agents (trees)."""
        return len(self.trees)

    @property
    def n_features(self) -> int:
        """Length of the tree input vectors (``obs_dim`` plus the history features)."""
        return self.trees[0].n_features

    @property
    def n_actions(self) -> int:
        """Size of the action space."""
        return self.trees[0].n_actions

    @property
    def feature_names(self) -> tuple[str, ...]:
        """Names of the tree inputs (shared by the agents' trees)."""
        return self.trees[0].feature_names

    @property
    def obs_feature_names(self) -> tuple[str, ...]:
        """Names of the env observation features (the first ``obs_dim`` inputs)."""
        return self.trees[0].feature_names[: self.obs_dim]

    @property
    def action_names(self) -> tuple[str, ...]:
        """Action names (shared by the agents' trees)."""
        return self.trees[0].action_names

    def tree(self, agent: str | int) -> TreeArrays:
        """The tree of ``agent`` (name or index); ``KeyError`` for an unknown name."""
        if isinstance(agent, str):
            if agent not in self.agents:
                raise KeyError(agent)
            return self.trees[self.agents.index(agent)]
        return self.trees[agent]

    def inputs(
        self,
        obs: NDArray[np.number[Any]],
        prev_actions: NDArray[np.integer[Any]] | None = None,
        step: NDArray[np.integer[Any]] | int = 0,
    ) -> NDArray[np.float32]:
        """Tree input vectors, ``(..., n_agents, obs_dim) -> (..., n_agents, n_features)``.

        ``prev_actions`` (``(..., n_agents)``, -1 = none) and ``step`` are ignored in the ``"obs"``
        mode; see :func:`tree_inputs`.
        """
        return tree_inputs(obs, prev_actions, step, n_actions=self.n_actions, mode=self.input_mode)

    def action_probs(self, inputs: NDArray[np.number[Any]]) -> NDArray[np.float64]:
        """Joint-step leaf probabilities, ``(n_agents, n_features) -> (n_agents, n_actions)``."""
        return np.stack([t.action_probs_one(inputs[i]) for i, t in enumerate(self.trees)])

    def act_inputs(
        self, inputs: NDArray[np.number[Any]], masks: NDArray[np.integer[Any]]
    ) -> NDArray[np.int64]:
        """Greedy masked actions from a joint step's tree inputs (see :func:`masked_greedy`)."""
        return masked_greedy(self.action_probs(inputs), masks)

    def act(
        self,
        obs: NDArray[np.number[Any]],
        masks: NDArray[np.integer[Any]],
        prev_actions: NDArray[np.integer[Any]] | None = None,
        step: int = 0,
    ) -> NDArray[np.int64]:
        """Greedy masked actions of one joint step ``obs (n_agents, obs_dim)``."""
        return self.act_inputs(self.inputs(obs, prev_actions, step), masks)

    def explain(
        self,
        obs: NDArray[np.number[Any]],
        prev_actions: NDArray[np.integer[Any]] | None = None,
        step: int = 0,
    ) -> list[Explanation]:
        """One :class:`Explanation` per agent for one joint observation ``(n_agents, obs_dim)``."""
        x = self.inputs(obs, prev_actions, step)
        return [t.explain_one(x[i]) for i, t in enumerate(self.trees)]

    def to_dict(self) -> dict[str, Any]:
        """The ``tree.json`` document (without stage metadata)."""
        return {
            "schema": TREE_JSON_SCHEMA,
            "agents": list(self.agents),
            "input_mode": self.input_mode,
            "obs_dim": self.obs_dim,
            "feature_names": list(self.feature_names),
            "action_names": list(self.action_names),
            "trees": [t.to_dict() for t in self.trees],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TreePolicy:
        """Rebuild from :meth:`to_dict` output; ``ValueError`` if the document is not a tree."""
        if data.get("schema") != TREE_JSON_SCHEMA:
            raise ValueError(f"not an eaa tree document (schema {data.get('schema')!r})")
        trees = [TreeArrays.from_dict(t) for t in data["trees"]]
        return cls(trees, data["agents"], input_mode=data.get("input_mode", "obs"))

    def save_json(self, path: str | Path, **extra: Any) -> None:
        """Write ``tree.json`` (``extra`` keys, such as the env id, are stored beside the trees)."""
        doc = {**extra, **self.to_dict()}
        Path(path).write_text(json.dumps(doc, indent=1, sort_keys=True))

    @classmethod
    def load_json(cls, path: str | Path) -> TreePolicy:
        """Read ``tree.json`` written by :meth:`save_json`."""
        return cls.from_dict(json.loads(Path(path).read_text()))


# --------------------------------------------------------------------------------------------------
# Rendering whole trees
# --------------------------------------------------------------------------------------------------


def render_tree_text(tree: TreeArrays, *, precision: int = 4) -> str:
    """The whole tree as indented rules with feature and action names (like ``export_text``).

    Each leaf line shows its action, confidence and training-sample count::

        |--- room 2: victim seen <= 0.5
        |   |--- → up (0.91, 120 samples)
    """
    lines: list[str] = []

    def walk(node: int, indent: int) -> None:
        pad = "|   " * indent
        if tree.children_left[node] == _LEAF:
            action = int(tree._leaf_action[node])
            lines.append(
                f"{pad}|--- → {tree.action_names[action]} ({tree._leaf_confidence[node]:.2f}, "
                f"{int(tree.n_node_samples[node])} samples)"
            )
            return
        name = tree.feature_names[int(tree.feature[node])]
        thr = _fmt_threshold(float(tree.threshold[node]), precision)
        lines.append(f"{pad}|--- {name} <= {thr}")
        walk(int(tree.children_left[node]), indent + 1)
        lines.append(f"{pad}|--- {name} > {thr}")
        walk(int(tree.children_right[node]), indent + 1)

    walk(0, 0)
    return "\n".join(lines)


def plot_tree(
    tree: TreeArrays, path: str | Path, *, title: str | None = None, dpi: int = 120
) -> Path:
    """Draw the tree with feature and action names into an image file (PNG, PDF, ... by suffix).

    Drawn from the arrays with matplotlib (Agg backend), so no sklearn estimator is needed. Leaves
    are spread left to right in path order; a split box reads ``feature <= threshold``, its left
    edge is the "yes" branch.
    """
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    # --- layout: leaves get consecutive x positions, splits sit above the middle of their children
    x_pos = np.zeros(tree.node_count)
    next_leaf = [0.0]

    def place(node: int) -> float:
        left, right = int(tree.children_left[node]), int(tree.children_right[node])
        if left == _LEAF:
            x_pos[node] = next_leaf[0]
            next_leaf[0] += 1.0
        else:
            x_pos[node] = 0.5 * (place(left) + place(right))
        return float(x_pos[node])

    place(0)
    n_leaves, depth = max(tree.n_leaves, 1), max(tree.max_depth, 1)
    fig = Figure(figsize=(min(max(2.2 * n_leaves, 6.0), 160.0), 1.6 * (depth + 1) + 1.0))
    ax = fig.subplots()
    for node in range(tree.node_count):
        x, y = x_pos[node], -float(tree._depth[node])
        left = int(tree.children_left[node])
        if left == _LEAF:
            action = int(tree._leaf_action[node])
            label = f"{tree.action_names[action]}\n{tree._leaf_confidence[node]:.2f}"
            label += f"\nn={int(tree.n_node_samples[node])}"
            color = "#d9ead3"
        else:
            label = (
                f"{tree.feature_names[int(tree.feature[node])]}\n"
                f"<= {_fmt_threshold(float(tree.threshold[node]), 4)}"
            )
            color = "#cfe2f3"
            for child, text in ((left, "yes"), (int(tree.children_right[node]), "no")):
                cx, cy = x_pos[child], -float(tree._depth[child])
                ax.plot([x, cx], [y, cy], color="#888888", linewidth=0.8, zorder=1)
                ax.text(0.5 * (x + cx), 0.5 * (y + cy), text, fontsize=6, color="#555555")
        ax.text(
            x,
            y,
            label,
            ha="center",
            va="center",
            fontsize=7,
            zorder=2,
            bbox={"boxstyle": "round", "facecolor": color, "edgecolor": "#666666"},
        )
    ax.set_xlim(-1.0, n_leaves)
    ax.set_ylim(-depth - 0.6, 0.6)
    ax.axis("off")
    if title:
        ax.set_title(title)
    out = Path(path)
    fig.savefig(out, dpi=dpi, bbox_inches="tight")
    return out
