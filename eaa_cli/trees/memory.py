"""The student's internal model: the union of the explanations (decision paths) it received.

Paper §III-C and DESIGN.md §5.3: every explanation is a root-to-leaf path of the teacher's tree.
The internal model merges the received paths keyed by teacher-tree node id. At a split only the
child in a received direction exists; a query that reaches a missing child is *undecided*
(:data:`UNDECIDED`); a leaf returns the advised action stored with the last path that reached it
(the original overwrote earlier leaf values the same way, spec/usar_original.md §5.3). Because a
split tests one feature, a path received once answers every state that passes the same tests,
also states the student never visited (generalisation).

Reads: :class:`eaa_cli.trees.paths.Explanation` objects. Writes: nothing; :meth:`to_dict` gives the
``internal_model.json`` document of a ``run`` artefact.

Notes
-----
Comparisons are made as the teacher tree makes them (``paths.py``): the state is cast to float32,
then compared with the float64 threshold, ``x <= t`` going left. Identical (path, action) pairs are
stored once, with a receive count; their id is the order of first arrival, so ids are stable and
small (a reuse event names the id whose action the leaf holds).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eaa_cli.errors import NotFittedError
from eaa_cli.trees.paths import Explanation

__all__ = ["UNDECIDED", "INTERNAL_MODEL_SCHEMA", "InternalModel", "render_internal_text"]

logger = logging.getLogger(__name__)

UNDECIDED = -1
"""Action returned for a state the internal model cannot decide."""

INTERNAL_MODEL_SCHEMA = "eaa.internal_model.v1"
"""``schema`` field of :meth:`InternalModel.to_dict`."""

_MISSING = -2  # child id of a direction never received

_Compiled = tuple[
    NDArray[np.int64],
    NDArray[np.float64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.int64],
    int,
]
# the stored tree as arrays: (feature, threshold, left, right, action) per node, and the depth


class InternalModel:
    """A partial copy of the teacher's tree, grown from received explanations (one agent).

    Follow sklearn: :meth:`fit` (replace the content) and :meth:`add` (merge one more path) return
    the model / the stored id; queries before the first ``fit`` or ``add`` raise
    :class:`NotFittedError`. An empty fitted model answers :data:`UNDECIDED` everywhere.

    Parameters
    ----------
    n_features : length of the tree input vectors the paths test
    agent : the agent the model belongs to, if any
    """

    def __init__(self, *, n_features: int, agent: str | None = None) -> None:
        self.n_features = int(n_features)
        self.agent = agent
        self._fitted = False
        self._reset()

    def _reset(self) -> None:
        self._split: dict[int, tuple[int, float, str]] = {}  # node -> (feature, threshold, name)
        self._left: dict[int, int] = {}
        self._right: dict[int, int] = {}
        self._leaf: dict[int, int] = {}  # leaf node -> action
        self._leaf_id: dict[int, int] = {}  # leaf node -> id of the explanation that set it
        self._depth: dict[int, int] = {}
        self._keys: dict[tuple[tuple[int, ...], int], int] = {}
        self._explanations: list[dict[str, Any]] = []
        self._path_names: dict[int, tuple[str, ...]] = {}  # explanation id -> tested features
        self.n_received_ = 0
        self._arrays: _Compiled | None = None

    # --- learning -----------------------------------------------------------------------------

    def fit(
        self, explanations: Iterable[Explanation], actions: Iterable[int] | None = None
    ) -> InternalModel:
        """Replace the content by the union of ``explanations`` (merged in order); returns self.

        ``actions`` are the advised actions stored at the leaves (default: each leaf's action).
        """
        self._reset()
        self._fitted = True
        explanations = list(explanations)
        acts = [None] * len(explanations) if actions is None else list(actions)
        if len(acts) != len(explanations):
            raise ValueError(f"{len(acts)} actions for {len(explanations)} explanations")
        for explanation, action in zip(explanations, acts, strict=True):
            self.add(explanation, action)
        return self

    def add(self, explanation: Explanation, action: int | None = None) -> int:
        """Merge one received path; returns its stored id (same id for an identical path/action).

        Parameters
        ----------
        explanation : a decision path of the teacher's tree (root first)
        action : the advised action stored at the leaf (default ``explanation.leaf_action``)

        Raises
        ------
        ValueError : the path contradicts the stored one at some node (a different tree).
        """
        self._fitted = True
        act = int(explanation.leaf_action if action is None else action)
        nodes = explanation.node_ids
        key = (nodes, act)
        self.n_received_ += 1
        known = self._keys.get(key)
        if known is not None:
            self._explanations[known]["count"] += 1
            self._leaf[nodes[-1]] = act  # the last received path decides the leaf
            self._leaf_id[nodes[-1]] = known
            return known
        if nodes[0] != 0:
            raise ValueError(f"a path must start at the root node 0; got {nodes[0]}")
        for depth, cond in enumerate(explanation.conditions):
            node = cond.node_id
            known_split = self._split.get(node)
            if known_split is None:
                if node in self._leaf:
                    raise ValueError(f"node {node} is a leaf in the model but a split in the path")
                self._split[node] = (
                    int(cond.feature_idx),
                    float(cond.threshold),
                    cond.feature_name,
                )
                self._depth[node] = depth
            elif known_split[0] != cond.feature_idx or known_split[1] != cond.threshold:
                raise ValueError(
                    f"node {node} tests feature {cond.feature_idx} <= {cond.threshold} in the path "
                    f"but feature {known_split[0]} <= {known_split[1]} in the model"
                )
            child = nodes[depth + 1]
            side = self._left if cond.op == "<=" else self._right
            if side.get(node, child) != child:
                raise ValueError(
                    f"node {node} has child {side[node]} in the model, {child} in path"
                )
            side[node] = child
        leaf = nodes[-1]
        if leaf in self._split:
            raise ValueError(f"node {leaf} is a split in the model but a leaf in the path")
        self._leaf[leaf] = act
        self._depth[leaf] = len(explanation.conditions)
        new_id = len(self._explanations)
        self._keys[key] = new_id
        self._leaf_id[leaf] = new_id
        self._explanations.append(
            {
                "id": new_id,
                "node_ids": list(nodes),
                "ops": [c.op for c in explanation.conditions],
                "action": act,
                "action_name": explanation.leaf_action_name if action is None else None,
                "count": 1,
            }
        )
        self._arrays = None
        return new_id

    # --- structure ----------------------------------------------------------------------------

    def _check_fitted(self) -> None:
        if not self._fitted:
            raise NotFittedError(
                "this InternalModel has no explanations yet; call fit() or add() first"
            )

    @property
    def n_nodes(self) -> int:
        """Size: stored splits plus leaves (0 when nothing was received)."""
        return len(self._split) + len(self._leaf)

    @property
    def n_leaves(self) -> int:
        """Stored leaves."""
        return len(self._leaf)

    @property
    def n_explanations(self) -> int:
        """Distinct (path, action) pairs stored."""
        return len(self._explanations)

    @property
    def max_depth(self) -> int:
        """Depth of the deepest stored node (0 for a root leaf or an empty model)."""
        return max(self._depth.values(), default=0)

    # --- queries ------------------------------------------------------------------------------

    def decide_one(self, x: NDArray[np.number[Any]] | Sequence[float]) -> tuple[int, int, int]:
        """Decide one state ``(n_features,)``: ``(action, leaf node, explanation id)``.

        Returns ``(UNDECIDED, -1, -1)`` when the walk reaches a direction never received.
        """
        self._check_fitted()
        if not self._leaf:
            return UNDECIDED, -1, -1
        values = np.asarray(x, dtype=np.float32).reshape(-1).tolist()
        split, left, right = self._split, self._left, self._right
        node = 0
        while True:
            leaf_action = self._leaf.get(node)
            if leaf_action is not None:
                return leaf_action, node, self._leaf_id[node]
            test = split.get(node)
            if test is None:
                return UNDECIDED, -1, -1
            nxt = (left if values[test[0]] <= test[1] else right).get(node)
            if nxt is None:
                return UNDECIDED, -1, -1
            node = nxt

    def path_feature_names(self, explanation_id: int) -> tuple[str, ...]:
        """Names of the features tested on stored explanation ``explanation_id``'s path."""
        names = self._path_names.get(explanation_id)
        if names is None:  # a stored path's nodes and their splits never change
            nodes = self._explanations[explanation_id]["node_ids"]
            names = self._path_names[explanation_id] = tuple(self._split[n][2] for n in nodes[:-1])
        return names

    def explanation_at(self, leaf: int) -> int:
        """Id of the stored explanation that set leaf node ``leaf`` (a node :meth:`decide`
        returns)."""
        return self._leaf_id[int(leaf)]

    def _compile(self) -> _Compiled:
        if self._arrays is None:
            ids = list(self._split) + list(self._leaf)
            size = max(ids) + 2  # + a sink node (undecided) at index size - 1
            sink = size - 1
            idx = np.arange(size)
            feature = np.zeros(size, dtype=np.int64)
            threshold = np.full(size, np.inf)
            left = idx.copy()  # leaves and the sink loop onto themselves
            right = idx.copy()
            action = np.full(size, UNDECIDED, dtype=np.int64)
            for node in range(size - 1):
                if node in self._split:
                    f, t, _ = self._split[node]
                    feature[node], threshold[node] = f, t
                    left[node] = self._left.get(node, sink)
                    right[node] = self._right.get(node, sink)
                elif node in self._leaf:
                    action[node] = self._leaf[node]
                else:
                    left[node] = right[node] = sink
            self._arrays = (feature, threshold, left, right, action, self.max_depth)
        return self._arrays

    def decide(self, X: NDArray[np.number[Any]]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Decide a batch ``(n, n_features)``: actions (``UNDECIDED`` = -1) and leaf nodes (-1).

        One vectorised walk, one numpy step per stored level.
        """
        self._check_fitted()
        X32 = np.asarray(X, dtype=np.float32)
        if X32.ndim != 2 or X32.shape[1] != self.n_features:
            raise ValueError(f"expected states of shape (n, {self.n_features}); got {X32.shape}")
        n = X32.shape[0]
        if not self._leaf:
            return np.full(n, UNDECIDED, np.int64), np.full(n, -1, np.int64)
        feature, threshold, left, right, action, depth = self._compile()
        rows = np.arange(n)
        node = np.zeros(n, dtype=np.int64)
        for _ in range(depth):
            go_left = X32[rows, feature[node]] <= threshold[node]
            node = np.where(go_left, left[node], right[node])
        actions = action[node]
        return actions, np.where(actions == UNDECIDED, -1, node)

    # --- serialisation ------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values (sorted by node id); :meth:`from_dict` inverts it."""
        nodes = []
        for node in sorted(set(self._split) | set(self._leaf)):
            if node in self._split:
                f, t, name = self._split[node]
                nodes.append(
                    {
                        "node_id": node,
                        "depth": self._depth[node],
                        "feature_idx": f,
                        "feature_name": name,
                        "threshold": t,
                        "left": self._left.get(node),
                        "right": self._right.get(node),
                    }
                )
            else:
                nodes.append(
                    {
                        "node_id": node,
                        "depth": self._depth[node],
                        "action": self._leaf[node],
                        "explanation_id": self._leaf_id[node],
                    }
                )
        return {
            "schema": INTERNAL_MODEL_SCHEMA,
            "agent": self.agent,
            "n_features": self.n_features,
            "n_nodes": self.n_nodes,
            "n_received": self.n_received_,
            "nodes": nodes,
            "explanations": [dict(e) for e in self._explanations],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> InternalModel:
        """Rebuild from :meth:`to_dict` output (``ValueError`` if it is not an internal model)."""
        if data.get("schema") != INTERNAL_MODEL_SCHEMA:
            raise ValueError(f"not an eaa internal model (schema {data.get('schema')!r})")
        model = cls(n_features=int(data["n_features"]), agent=data.get("agent"))
        model._fitted = True
        for rec in data["nodes"]:
            node = int(rec["node_id"])
            model._depth[node] = int(rec["depth"])
            if "feature_idx" in rec:
                model._split[node] = (
                    int(rec["feature_idx"]),
                    float(rec["threshold"]),
                    str(rec["feature_name"]),
                )
                if rec["left"] is not None:
                    model._left[node] = int(rec["left"])
                if rec["right"] is not None:
                    model._right[node] = int(rec["right"])
            else:
                model._leaf[node] = int(rec["action"])
                model._leaf_id[node] = int(rec["explanation_id"])
        for e in data["explanations"]:
            model._explanations.append(dict(e))
            model._keys[(tuple(e["node_ids"]), int(e["action"]))] = int(e["id"])
        model.n_received_ = int(data.get("n_received", len(model._explanations)))
        return model

    def __repr__(self) -> str:
        return (
            f"InternalModel(agent={self.agent!r}, nodes={self.n_nodes}, "
            f"explanations={self.n_explanations})"
        )


def render_internal_text(
    model: InternalModel, *, action_names: Sequence[str] | None = None, precision: int = 4
) -> str:
    """The reconstructed tree as indented rules; a never-received branch reads ``(undecided)``.

    Examples
    --------
    ``|--- room 2: victim seen <= 0.5`` / ``|   |--- → up (explanation 0)`` /
    ``|--- room 2: victim seen > 0.5`` / ``|   |--- (undecided)``
    """
    if not model.n_nodes:
        return "(empty: no explanation received)"
    d = model.to_dict()
    by_id = {rec["node_id"]: rec for rec in d["nodes"]}
    lines: list[str] = []

    def name_of(a: int) -> str:
        return (
            action_names[a] if action_names is not None and 0 <= a < len(action_names) else str(a)
        )

    def walk(node: int | None, indent: int) -> None:
        pad = "|   " * indent
        if node is None or node not in by_id:
            lines.append(f"{pad}|--- (undecided)")
            return
        rec = by_id[node]
        if "action" in rec:
            lines.append(
                f"{pad}|--- → {name_of(rec['action'])} (explanation {rec['explanation_id']})"
            )
            return
        thr = f"{rec['threshold']:.{precision}g}"
        lines.append(f"{pad}|--- {rec['feature_name']} <= {thr}")
        walk(rec["left"], indent + 1)
        lines.append(f"{pad}|--- {rec['feature_name']} > {thr}")
        walk(rec["right"], indent + 1)

    walk(0, 0)
    return "\n".join(lines)
