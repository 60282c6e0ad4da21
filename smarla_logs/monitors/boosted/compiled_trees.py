"""The stored boosted trees evaluated by scikit-learn's compiled tree predictor, bit for bit.

BoostedTrees' numpy walk is the definition: every tree is walked `max_depth` levels from its
root (`x <= threshold` goes left, so NaN goes right; a node pointing to itself stays), and the
value of the node it ends on is added to the raw score, the baseline first, then tree by tree.
This module hands the same nodes to scikit-learn's `TreePredictor` (a C loop per tree over the
rows) with the same meaning: a node that points to itself, or that the walk reaches only after
`max_depth` levels, is a leaf; missing values go right; the leaf values are added to the
baseline tree by tree, the additions the walk makes in the same order. So the raw scores, and
P, are the walk's to the last bit (tests/test_compiled_trees.py).

Only trees (each node reached from the root at most once) are compiled. Arrays that are not
(a forged file's cycles or shared children) stay with the walk, whose fixed number of levels
ends every path; `compile_trees` says None for them.
"""

from __future__ import annotations

import numpy as np

# Rows per pass over the trees (a chunk is read by every tree in turn). On a 190k-step sample
# corpus 4k rows, 16k and all at once were within 10% of each other (16k the best), 1k 25%
# slower.
_CHUNK_ROWS = 16384


class CompiledTrees:
    """One scikit-learn TreePredictor per tree, summed in the walk's order."""

    def __init__(self, predictors: list, baseline: float, n_features: int):
        self._predictors = predictors
        self._baseline = float(baseline)
        self._n_features = n_features  # the row length every tested feature fits in
        self._no_categories = np.zeros((0, 8), dtype=np.uint32)
        self._feature_map = np.zeros(max(n_features, 1), dtype=np.uint32)

    def raw_scores(self, rows: np.ndarray) -> np.ndarray:
        """The baseline plus each tree's leaf value, added tree by tree, per row."""
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] < self._n_features:
            raise ValueError(
                f"rows of shape {rows.shape} lack features the trees test "
                f"({self._n_features} needed)"
            )
        out = np.empty(len(rows))
        for start in range(0, len(rows), _CHUNK_ROWS):
            chunk = rows[start : start + _CHUNK_ROWS]
            scores = np.full(len(chunk), self._baseline)
            for predictor in self._predictors:
                scores += predictor.predict(chunk, self._no_categories, self._feature_map, 1)
            out[start : start + _CHUNK_ROWS] = scores
        return out


def compile_trees(trees) -> CompiledTrees | None:
    """`trees` (a BoostedTrees) for scikit-learn's predictor; None where the stored arrays are
    not trees the predictor can follow as the walk does."""
    from sklearn.ensemble._hist_gradient_boosting.common import PREDICTOR_RECORD_DTYPE
    from sklearn.ensemble._hist_gradient_boosting.predictor import TreePredictor

    leaf, reached = _leaves_of_the_walk(trees.left, trees.right, trees.max_depth)
    if leaf is None:
        return None
    inner = reached & ~leaf
    tested = trees.feature[inner]
    if tested.size and tested.min() < 0:
        return None
    no_categories = np.zeros((0, 8), dtype=np.uint32)
    predictors = []
    for i in range(trees.n_trees):
        nodes = np.zeros(trees.feature.shape[1], dtype=PREDICTOR_RECORD_DTYPE)
        split = inner[i]
        nodes["is_leaf"] = ~split
        nodes["value"] = np.where(split, 0.0, trees.value[i])
        nodes["feature_idx"] = np.where(split, trees.feature[i], 0)
        nodes["num_threshold"] = np.where(split, trees.threshold[i], 0.0)
        nodes["missing_go_to_left"] = 0  # the walk's `nan <= threshold` is False: right
        nodes["left"] = np.where(split, trees.left[i], 0)
        nodes["right"] = np.where(split, trees.right[i], 0)
        predictors.append(TreePredictor(nodes, no_categories, no_categories))
    n_features = int(tested.max()) + 1 if tested.size else 0
    return CompiledTrees(predictors, trees.baseline, n_features)


def _leaves_of_the_walk(left: np.ndarray, right: np.ndarray, max_depth: int):
    """(leaf, reached), both (trees, nodes): the nodes the walk from each root reaches, and
    those it ends on (a node pointing to itself, or one reached at level `max_depth`);
    (None, None) when some node is reached twice (not a tree) or a root does not exist."""
    n_trees, n_nodes = left.shape
    if n_trees and not n_nodes:
        return None, None
    reached = np.zeros((n_trees, n_nodes), dtype=bool)
    leaf = np.zeros((n_trees, n_nodes), dtype=bool)
    tree = np.arange(n_trees)
    node = np.zeros(n_trees, dtype=np.int64)
    for level in range(max_depth + 1):
        if not len(node):
            break
        # Nodes reached twice (shared children, a cycle, a one-sided self-loop): not a tree.
        flat = tree * n_nodes + node
        if reached[tree, node].any() or len(np.unique(flat)) != len(flat):
            return None, None
        reached[tree, node] = True
        ends = (left[tree, node] == node) & (right[tree, node] == node)
        if level == max_depth:
            ends[:] = True
        leaf[tree[ends], node[ends]] = True
        tree, node = tree[~ends], node[~ends]
        children = np.concatenate([left[tree, node], right[tree, node]])
        tree, node = np.concatenate([tree, tree]), children
    return leaf, reached
