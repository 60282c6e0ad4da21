"""Boosted trees as stored arrays (boosting.BoostedTrees) checked before use, in time and memory
bounded by what the training settings can grow.

A file's trees are trusted only as far as scikit-learn could have built them with the
settings the monitor was fitted with: at most `max_iter` trees, `max_leaf_nodes` leaves and
`max_depth` levels each, so at most 2 * leaves - 1 nodes. The sizes are checked from the
arrays' shapes alone (`check_tree_shapes`, before the arrays are even read: a 20-million-node
chain is refused from its npy header); the structure after (`check_trees`): every tree a
binary tree from its root, children after their parent (the order sklearn numbers them in, so
no cycle), no node reached twice, every node not reached padding, a leaf pointing to itself
on both sides, the stated depth the true one, features in range and every number finite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...base.imports import import_from_the_top

NAMES = ("feature", "threshold", "left", "right", "value", "scalars")
INDEX_ARRAYS = ("feature", "left", "right")  # int64 as written; the rest float64


@dataclass(frozen=True)
class TreeLimits:
    """The most trees, leaves per tree and levels per tree a fit with some settings grows."""

    trees: int
    leaves: int
    depth: int

    @property
    def nodes(self) -> int:
        return 2 * self.leaves - 1  # a binary tree of `leaves` leaves

    @classmethod
    def of_settings(cls, settings: dict) -> TreeLimits:
        """From HistGradientBoostingClassifier's settings (its own defaults for those left
        out), so the bound follows the settings the fit used, not a guess."""
        # scikit-learn here, not at the top: --help describes the model without it
        import_from_the_top("sklearn")  # a file's first use of it, deep in a command's stack
        from sklearn.ensemble import HistGradientBoostingClassifier

        params = HistGradientBoostingClassifier(**settings).get_params()
        leaves, depth = params["max_leaf_nodes"], params["max_depth"]
        if leaves is None and depth is None:
            raise ValueError("settings that bound neither leaves nor depth give no tree limits")
        if leaves is None:
            leaves = 2**depth
        if depth is None:
            depth = leaves - 1  # a chain: one leaf split off per level
        return cls(int(params["max_iter"]), int(leaves), int(min(depth, leaves - 1)))


def check_tree_shapes(shapes: dict[str, tuple], limits: TreeLimits) -> None:
    """The (trees, nodes) shape every node array shares, within `limits`; `shapes` by name
    (NAMES), from the arrays or from their npy headers before reading them."""
    missing = [name for name in NAMES if name not in shapes]
    if missing:
        raise ValueError(f"the boosted trees lack their {', '.join(missing)} array(s)")
    node_shapes = {tuple(shapes[name]) for name in NAMES if name != "scalars"}
    if len(node_shapes) != 1:
        raise ValueError("boosted tree arrays disagree in shape")
    (shape,) = node_shapes
    if len(shape) != 2 or shape[0] < 1 or shape[1] < 1:
        raise ValueError(f"boosted tree arrays must be (trees, nodes), got shape {shape}")
    n_trees, n_nodes = shape
    if n_trees > limits.trees:
        raise ValueError(f"{n_trees} boosted trees, more than the fit's {limits.trees} rounds")
    if n_nodes > limits.nodes:
        raise ValueError(
            f"trees of {n_nodes} nodes, more than the {limits.nodes} the fit's "
            f"{limits.leaves} leaves per tree allow"
        )
    if tuple(shapes["scalars"]) != (2,):
        raise ValueError("the boosted trees' scalars must be (baseline, depth)")


def check_trees(arrays: dict[str, np.ndarray], prefix: str, *, limits: TreeLimits, n_features: int):
    """Raises ValueError unless the arrays under `prefix` are trees the fit could have grown
    (the module's docstring); everything vectorised over all trees at once, in at most
    `limits.depth` rounds."""
    parts = {name: arrays.get(prefix + name) for name in NAMES}
    check_tree_shapes(
        {name: part.shape for name, part in parts.items() if part is not None}, limits
    )
    for name, part in parts.items():
        kind = "i" if name in INDEX_ARRAYS else "f"
        if part.dtype.kind != kind or part.dtype.itemsize != 8:
            wanted = "int64" if kind == "i" else "float64"
            raise ValueError(f"boosted tree {name} must be {wanted}, got {part.dtype}")
    feature, threshold, left, right, value = (parts[name] for name in NAMES[:5])
    baseline, stated_depth = parts["scalars"]
    if not (np.isfinite(threshold).all() and np.isfinite(value).all() and np.isfinite(baseline)):
        raise ValueError("boosted tree thresholds, values and baseline must be finite")
    # Any partial sum of leaf values is at most this: finite, so no score overflows.
    with np.errstate(over="ignore"):
        reach = abs(float(baseline)) + float(np.abs(value).max(axis=1).sum())
    if not np.isfinite(reach):
        raise ValueError("boosted tree values too large: their sum overflows")
    n_trees, n_nodes = feature.shape
    own = np.broadcast_to(np.arange(n_nodes), feature.shape)
    inner = left != own
    if (inner != (right != own)).any():
        raise ValueError("a boosted tree node points to itself on one side only")
    for children in (left[inner], right[inner]):
        # After their parent (so no cycle, no self-loop) and inside the tree.
        if (children <= own[inner]).any() or (children >= n_nodes).any():
            raise ValueError("a boosted tree child points backwards or out of range")
    if (left[inner] == right[inner]).any():
        raise ValueError("a boosted tree node has the same child on both sides")
    if (feature[inner] < 0).any() or (feature[inner] >= n_features).any():
        raise ValueError("boosted trees test features the monitor does not have")
    tree = np.broadcast_to(np.arange(n_trees)[:, None], feature.shape)[inner]
    flat = np.concatenate([tree * n_nodes + left[inner], tree * n_nodes + right[inner]])
    if (np.bincount(flat, minlength=n_trees * n_nodes) > 1).any():
        raise ValueError("a boosted tree node has two parents")
    if feature[~inner].any() or threshold[~inner].any():
        raise ValueError("a boosted tree leaf carries a split")
    if value[inner].any():
        raise ValueError("boosted tree values must sit on leaves only")
    depth = _depths(left, right, inner, limits.depth)
    reached = depth >= 0
    if inner[~reached].any() or value[~reached].any():
        raise ValueError("a boosted tree holds nodes its root does not reach")
    true_depth = int(depth.max())
    if stated_depth != true_depth:
        raise ValueError(f"boosted trees: stated depth {stated_depth:g}, true depth {true_depth}")


def _depths(left, right, inner, most: int) -> np.ndarray:
    """(trees, nodes) depth of each node from its tree's root, -1 where none reaches it;
    refuses trees deeper than `most` (one round per level, so at most `most` + 1 rounds)."""
    n_trees, _ = left.shape
    depth = np.full(left.shape, -1, dtype=np.int64)
    trees = np.arange(n_trees)
    nodes = np.zeros(n_trees, dtype=np.int64)  # the level being visited: every root
    level = 0
    while True:
        depth[trees, nodes] = level
        splits = inner[trees, nodes]
        trees, nodes = trees[splits], nodes[splits]
        if not len(trees):
            return depth
        if level == most:
            raise ValueError(f"a boosted tree is deeper than the fit's {most} levels")
        children = np.concatenate([left[trees, nodes], right[trees, nodes]])
        trees, nodes, level = np.concatenate([trees, trees]), children, level + 1
