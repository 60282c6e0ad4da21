"""Exact replay of presence prefixes through a forest, one new abstract state at a time.

Within an episode a presence prefix grows by one feature at each novel step, and a tree's leaf
can change only if its current path tests that feature: the path went left there (the feature
was absent, presence thresholds lie in [0, 1)), and now goes right, from where we walk down
again. Everything else keeps its leaf. Rows are processed by their rank within the episode
(every episode's first novel state, then every second one, ...), each rank vectorised over
episodes and trees, so no row is ever rebuilt or passed to sklearn. The leaves are sklearn's
own (the same arrays `apply` walks), so probabilities equal the batched path's exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .forest import TreeEnsemble


@dataclass
class FlatForest:
    """Every tree's nodes in one numbering: children, feature tested, the unsafe probability
    at leaves, the tree of each node, and pre-order intervals (ancestor tests in O(1))."""

    left: np.ndarray  # -1 at leaves
    right: np.ndarray
    feature: np.ndarray
    leaf_p: np.ndarray
    tree_of: np.ndarray
    roots: np.ndarray  # (trees,)
    order: np.ndarray  # pre-order position within its tree
    size: np.ndarray  # nodes in the subtree
    depth: np.ndarray
    nodes_by_feature: np.ndarray  # internal nodes, grouped by the feature they test
    feature_start: np.ndarray  # (n_features + 1,) slice bounds into nodes_by_feature

    @classmethod
    def of(cls, ensemble: TreeEnsemble) -> FlatForest | None:
        """None when some threshold is outside [0, 1) (not a presence forest)."""
        counts = np.array([len(left) for left in ensemble.left])
        base = np.concatenate([[0], np.cumsum(counts)[:-1]])
        left = np.concatenate(
            [np.where(c >= 0, c + b, -1) for c, b in zip(ensemble.left, base, strict=True)]
        )
        right = np.concatenate(
            [np.where(c >= 0, c + b, -1) for c, b in zip(ensemble.right, base, strict=True)]
        )
        feature = np.concatenate(ensemble.feature).astype(np.int64)
        threshold = np.concatenate(ensemble.threshold)
        internal = left >= 0
        if np.any((threshold[internal] < 0) | (threshold[internal] >= 1)):
            return None
        n = len(left)
        tree_of = np.repeat(np.arange(len(counts)), counts)
        depth = np.zeros(n, dtype=np.int64)
        levels = [base]
        while True:  # top-down, one depth at a time
            frontier = levels[-1]
            frontier = frontier[left[frontier] >= 0]
            if not len(frontier):
                break
            children = np.concatenate([left[frontier], right[frontier]])
            depth[left[frontier]] = depth[frontier] + 1
            depth[right[frontier]] = depth[frontier] + 1
            levels.append(children)
        size = np.ones(n, dtype=np.int64)
        for nodes in reversed(levels):  # bottom-up
            inner = nodes[left[nodes] >= 0]
            size[inner] = 1 + size[left[inner]] + size[right[inner]]
        order = np.zeros(n, dtype=np.int64)
        for nodes in levels:  # pre-order: node, its left subtree, its right subtree
            inner = nodes[left[nodes] >= 0]
            order[left[inner]] = order[inner] + 1
            order[right[inner]] = order[inner] + 1 + size[left[inner]]
        tested = np.flatnonzero(internal)
        by_feature = tested[np.argsort(feature[tested], kind="stable")]
        feature_start = np.searchsorted(
            feature[by_feature], np.arange(ensemble.n_features + 1), side="left"
        )
        leaf_p = np.concatenate(ensemble.leaf_p)
        return cls(
            left, right, feature, leaf_p, tree_of, base, order, size, depth, by_feature,
            feature_start,
        )  # fmt: skip


def presence_tree_probabilities(
    flat: FlatForest,
    added: np.ndarray,
    episode: np.ndarray,
    rank: np.ndarray,
) -> np.ndarray:
    """Per presence row (rows in episode order; row r adds feature `added[r]` to row r-1 of the
    same episode, or to the empty prefix when rank[r] == 0): (rows + 1, trees) unsafe
    probability, the last row the empty prefix's."""
    n_rows, n_trees = len(added), len(flat.roots)
    empty = _descend(flat, flat.roots, lambda nodes, _: np.zeros(len(nodes), dtype=bool), None)
    # Leaves per row, and the empty prefix's as the last row (row -1 of the caller's index).
    leaves = np.empty((n_rows + 1, n_trees), dtype=np.int32)
    leaves[-1] = empty
    # Presence lookups during descents: (episode, feature) -> rank at which it appears.
    n_features = len(flat.feature_start) - 1
    keys = episode.astype(np.int64) * n_features + added
    key_order = np.argsort(keys, kind="stable")
    sorted_keys, sorted_rank = keys[key_order], rank[key_order]
    by_rank = np.argsort(rank, kind="stable")  # rows of each rank, in row order
    rank_bounds = np.searchsorted(rank[by_rank], np.arange(int(rank.max()) + 2 if n_rows else 0))
    for level in range(len(rank_bounds) - 1):
        rows = by_rank[rank_bounds[level] : rank_bounds[level + 1]]
        # The parent prefix: the row before in the same episode, or the empty prefix (-1).
        current = leaves[rows - 1 if level else np.full(len(rows), -1)]
        feature = added[rows]
        starts, stops = flat.feature_start[feature], flat.feature_start[feature + 1]
        counts = stops - starts
        total = int(counts.sum())
        if total:
            which = np.repeat(np.arange(len(rows)), counts)
            nodes = flat.nodes_by_feature[
                np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(total)
            ]
            trees = flat.tree_of[nodes]
            leaf = current[which, trees]
            on_path = (flat.order[leaf] > flat.order[nodes]) & (
                flat.order[leaf] < flat.order[nodes] + flat.size[nodes]
            )
            which, nodes, trees = which[on_path], nodes[on_path], trees[on_path]
            # The shallowest such node decides: below it the whole walk changes.
            pick = np.lexsort((flat.depth[nodes], trees, which))
            which, nodes, trees = which[pick], nodes[pick], trees[pick]
            first = np.ones(len(which), dtype=bool)
            first[1:] = (which[1:] != which[:-1]) | (trees[1:] != trees[:-1])
            which, nodes, trees = which[first], nodes[first], trees[first]

            def present(walk_nodes, walk_rows, level=level, rows=rows):
                wanted = (
                    episode[rows[walk_rows]].astype(np.int64) * n_features
                    + flat.feature[walk_nodes]
                )
                at = np.minimum(np.searchsorted(sorted_keys, wanted), len(sorted_keys) - 1)
                return (sorted_keys[at] == wanted) & (sorted_rank[at] <= level)

            current[which, trees] = _descend(flat, flat.right[nodes], present, which)
        leaves[rows] = current
    return flat.leaf_p[leaves]


def _descend(flat: FlatForest, nodes: np.ndarray, present, rows) -> np.ndarray:
    """Walks every start node down to its leaf; present(nodes, rows) says, per walk, whether
    the feature its node tests is in its row's prefix (right) or not (left)."""
    nodes = nodes.copy()
    active = np.flatnonzero(flat.left[nodes] >= 0)
    while len(active):
        at = nodes[active]
        go_right = present(at, rows[active] if rows is not None else active)
        nodes[active] = np.where(go_right, flat.right[at], flat.left[at])
        active = active[flat.left[nodes[active]] >= 0]
    return nodes
