"""Exact per-tree unsafe probabilities of a random forest, fast, and stored without pickle.

A fitted RandomForestClassifier is reduced to its trees' node arrays. Batch evaluation rebuilds
sklearn's own Cython `Tree` objects from those arrays and calls `Tree.apply` once per tree on a
whole matrix, so leaves (and so probabilities) are exactly sklearn's; the step-by-step online
path walks the same arrays in Python and only re-walks trees whose path tests the feature that
just changed.

A file's trees are trusted only as far as a fit could have grown them (ForestLimits): a tree
fitted on R rows has at most R leaves (each holds a sample), so 2R - 1 nodes and depth R - 1;
on presence features (0/1) a path tests each feature once, so depth <= features; and never
more than MAX_TREE_NODES nodes, MAX_TREE_DEPTH levels, MAX_FOREST_NODES in all (the stated
limit of files written before forest_rows was recorded; genuine forests on the sample logs
reach 681 nodes and depth 63). Node counts are checked from the npy headers before any array
is read (check_forest_shapes), stated depths before any tree is walked, and each walk stops at
its stated depth: a consistent 1,000,000-node chain is refused in milliseconds, and the online
step's cost is at most trees x depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from ...base.imports import import_from_the_top
from ..monitor_file import LayoutError

_NODE_FIELDS = (
    "left_child",
    "right_child",
    "feature",
    "threshold",
    "impurity",
    "n_node_samples",
    "weighted_n_node_samples",
    "missing_go_to_left",
)


MAX_TREE_DEPTH = 1024
MAX_TREE_NODES = 1 << 20
MAX_FOREST_NODES = 1 << 22  # every tree's nodes together: 256 MiB of node records


@dataclass(frozen=True)
class ForestLimits:
    """The most nodes per tree and levels per tree a fit on `rows` rows grows."""

    nodes: int
    depth: int

    @classmethod
    def of(cls, rows: int | None, n_features: int, presence: bool) -> ForestLimits:
        """rows: the forest's training rows (None: a file from before they were recorded)."""
        nodes, depth = MAX_TREE_NODES, MAX_TREE_DEPTH
        if rows is not None:
            if not isinstance(rows, int) or isinstance(rows, bool) or rows < 1:
                raise ValueError(f"forest_rows must be a positive whole number, got {rows!r}")
            nodes, depth = min(nodes, 2 * rows - 1), min(depth, rows - 1)
        if presence:
            depth = min(depth, n_features)
        return cls(nodes, max(depth, 0))


def check_forest_shapes(shapes: dict[str, tuple], n_trees: int, limits: ForestLimits) -> None:
    """Every tree's node and value arrays' shapes (from their npy headers, before they are
    read) within `limits`, and all trees' nodes within MAX_FOREST_NODES."""
    _check_tree_count(n_trees)
    total = 0
    for i in range(n_trees):
        nodes = shapes.get(f"tree{i}_nodes")
        if nodes is None or f"tree{i}_values" not in shapes:
            raise ValueError(f"tree {i} lacks its node or value array")
        if len(nodes) != 1 or not 1 <= nodes[0] <= limits.nodes:
            raise ValueError(
                f"tree {i}: {nodes} nodes, outside the 1 to {limits.nodes} a fit grows"
            )
        if tuple(shapes[f"tree{i}_values"]) != (nodes[0], 1, 2):
            raise ValueError(f"tree {i}: values must be shape ({nodes[0]}, 1, 2)")
        total += nodes[0]
    if total > MAX_FOREST_NODES:
        raise ValueError(f"{total} nodes in all, over the {MAX_FOREST_NODES} a forest may hold")
    if tuple(shapes.get("tree_max_depth", ())) != (n_trees,):
        raise ValueError("tree_max_depth does not hold one depth per tree")


def _check_tree_count(n_trees) -> None:
    if not isinstance(n_trees, int) or isinstance(n_trees, bool) or not 0 < n_trees <= 100_000:
        raise ValueError(f"impossible tree count {n_trees!r}")


def _sklearn_node_dtype() -> np.dtype:
    # scikit-learn here, not at the top: --help describes the model without it
    import_from_the_top("sklearn")  # a file's first use of it, deep in a command's stack
    from sklearn.tree._tree import Tree

    return Tree(1, np.array([2], dtype=np.intp), 1).__getstate__()["nodes"].dtype


def validate_tree(
    nodes: np.ndarray, values: np.ndarray, max_depth: int, n_features: int, *, name: str
) -> None:
    """Raises ValueError unless the arrays are a tree sklearn could have built: children
    after their parent (so no cycle) and in range, both or neither, features in range, finite
    thresholds, (nodes, 1, 2) finite non-negative class weights, the stated depth true."""
    n = len(nodes)
    if nodes.ndim != 1 or n == 0:
        raise ValueError(f"{name}: no nodes")
    if values.shape != (n, 1, 2) or not np.isfinite(values).all() or (values < 0).any():
        raise ValueError(f"{name}: values must be finite, non-negative, shape ({n}, 1, 2)")
    left, right = nodes["left_child"], nodes["right_child"]
    inner = left != -1
    index = np.arange(n)
    if not np.array_equal(inner, right != -1):
        raise ValueError(f"{name}: a node has one child")
    for children in (left[inner], right[inner]):
        if (children <= index[inner]).any() or (children >= n).any():
            raise ValueError(f"{name}: a child points backwards or out of range")
    if (nodes["feature"][inner] < 0).any() or (nodes["feature"][inner] >= n_features).any():
        raise ValueError(f"{name}: a split tests a feature the monitor does not have")
    if not np.isfinite(nodes["threshold"][inner]).all():
        raise ValueError(f"{name}: a split threshold is not finite")
    if (values[~inner].sum(axis=2) <= 0).any():
        raise ValueError(f"{name}: a leaf holds no samples")
    parents = np.bincount(np.concatenate([left[inner], right[inner]]), minlength=n)
    if parents[0] or (parents[1:] != 1).any():
        raise ValueError(f"{name}: a node is not reached exactly once from the root")
    depth = np.zeros(n, dtype=np.int64)
    level = np.array([0])
    rounds = 0
    while True:  # level by level from the root: at most as many rounds as the stated depth
        level = level[inner[level]]
        if not len(level):
            break
        if rounds == max_depth:
            raise ValueError(f"{name}: deeper than its stated depth {max_depth}")
        rounds += 1
        children = np.concatenate([left[level], right[level]])
        depth[children] = np.concatenate([depth[level], depth[level]]) + 1
        level = children
    if depth.max() != max_depth:
        raise ValueError(f"{name}: stated depth {max_depth}, true depth {depth.max()}")


@dataclass
class TreeArrays:
    nodes: np.ndarray  # sklearn's structured node array
    values: np.ndarray  # (nodes, 1, classes) as sklearn stores them
    max_depth: int

    @property
    def unsafe_probability(self) -> np.ndarray:
        """Per node: the tree's predict_proba for the unsafe class (column 1) at that leaf."""
        v = self.values[:, 0, :]
        return v[:, 1] / v.sum(axis=1)


class TreeEnsemble:
    def __init__(self, trees: list[TreeArrays], n_features: int, rows: int | None = None):
        self.trees = trees
        self.n_features = n_features
        self.rows = rows  # the training rows (None: a file from before they were recorded)
        self.depth = [t.max_depth for t in trees]
        self._sk_trees = [self._as_sklearn(t) for t in trees]
        self.leaf_p = [t.unsafe_probability for t in trees]
        self.left = [t.nodes["left_child"] for t in trees]
        self.right = [t.nodes["right_child"] for t in trees]
        self.feature = [t.nodes["feature"] for t in trees]
        self.threshold = [t.nodes["threshold"] for t in trees]

    @property
    def n_trees(self) -> int:
        return len(self.trees)

    @classmethod
    def from_sklearn(cls, forest, rows: int | None = None) -> TreeEnsemble:
        if list(forest.classes_) != [False, True]:
            raise ValueError(f"forest classes must be [False, True], got {forest.classes_}")
        trees = []
        for estimator in forest.estimators_:
            state = estimator.tree_.__getstate__()
            trees.append(
                TreeArrays(state["nodes"].copy(), state["values"].copy(), int(state["max_depth"]))
            )
        return cls(trees, forest.n_features_in_, rows)

    def _as_sklearn(self, arrays: TreeArrays):
        # scikit-learn here, not at the top: --help describes the model without it
        from sklearn.tree._tree import Tree

        tree = Tree(self.n_features, np.array([2], dtype=np.intp), 1)
        tree.__setstate__(
            {
                "max_depth": arrays.max_depth,
                "node_count": len(arrays.nodes),
                "nodes": arrays.nodes,
                "values": arrays.values,
            }
        )
        return tree

    def tree_probabilities(self, matrix: sparse.csr_matrix | np.ndarray) -> np.ndarray:
        """(rows, trees) unsafe probability of every tree for every row."""
        if sparse.issparse(matrix):
            matrix = sparse.csr_matrix(matrix, dtype=np.float32)
            matrix.sort_indices()
        else:
            matrix = np.ascontiguousarray(matrix, dtype=np.float32)
        out = np.empty((matrix.shape[0], self.n_trees))
        for i, tree in enumerate(self._sk_trees):
            out[:, i] = self.leaf_p[i][tree.apply(matrix)]
        return out

    # -- online ---------------------------------------------------------------------------
    def leaf_from(self, tree: int, node: int, features: dict[int, float]) -> tuple[int, list]:
        """Walks tree `tree` from `node` with sparse features; returns the leaf and the path
        (node, feature) pairs it tested."""
        left, right = self.left[tree], self.right[tree]
        feature, threshold = self.feature[tree], self.threshold[tree]
        path = []
        for _ in range(self.depth[tree] + 1):  # the checked depth bounds every walk
            if left[node] == -1:
                break
            f = int(feature[node])
            path.append((node, f))
            node = int(left[node] if features.get(f, 0.0) <= threshold[node] else right[node])
        return node, path

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = {}
        for i, tree in enumerate(self.trees):
            arrays[f"tree{i}_nodes"] = _zero_padded(tree.nodes)
            arrays[f"tree{i}_values"] = tree.values
        arrays["tree_max_depth"] = np.array([t.max_depth for t in self.trees], dtype=np.int64)
        return arrays

    @classmethod
    def from_arrays(
        cls, arrays, n_trees: int, n_features: int, *, limits: ForestLimits, rows: int | None
    ) -> TreeEnsemble:
        """Trees from a file, each validated first: sklearn's Cython walk trusts its arrays,
        and a child out of range crashes the process, a cycle never ends; a tree past
        `limits` is refused before it is walked."""
        _check_tree_count(n_trees)
        if not isinstance(n_features, int) or n_features < 1:
            raise ValueError(f"impossible feature count {n_features!r}")
        depths = np.asarray(arrays["tree_max_depth"])
        if depths.shape != (n_trees,) or depths.dtype.kind != "i":
            raise ValueError("tree_max_depth does not hold one depth per tree")
        if (depths < 0).any() or (depths > limits.depth).any():
            raise ValueError(
                f"a tree of stated depth {int(depths.max())}, deeper than the {limits.depth} "
                "levels a fit on these rows and features grows"
            )
        shapes = {name: np.shape(arrays[name]) for name in arrays if name.startswith("tree")}
        check_forest_shapes(shapes, n_trees, limits)
        trees = []
        for i in range(n_trees):
            nodes, values = arrays[f"tree{i}_nodes"], arrays[f"tree{i}_values"]
            if nodes.dtype != _sklearn_node_dtype():
                raise LayoutError(f"tree {i} is not in this scikit-learn's node layout")
            validate_tree(nodes, values, int(depths[i]), n_features, name=f"tree {i}")
            trees.append(TreeArrays(nodes, values, int(depths[i])))
        return cls(trees, n_features, rows)


def _zero_padded(nodes: np.ndarray) -> np.ndarray:
    """The node records with their padding bytes zeroed: sklearn leaves the bytes between a
    record's fields uninitialised, so the same forest would be written as different files."""
    clean = np.zeros(nodes.shape, dtype=nodes.dtype)
    for name in nodes.dtype.names:
        clean[name] = nodes[name]
    return clean
