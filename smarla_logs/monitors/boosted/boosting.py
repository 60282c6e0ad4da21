"""Gradient-boosted trees stored as flat arrays, walked by one numpy routine (the definition).

A fitted HistGradientBoostingClassifier (binary) is reduced to its trees' numeric splits: per
tree, per node, the feature, the threshold (`x <= threshold` goes left, as in sklearn), the two
children and the leaf value. Trees are padded to one node count and stacked; a leaf points to
itself, so walking every tree `max_depth` levels lands each on its leaf. The raw score is the
baseline plus the leaf values added tree by tree (sklearn's order), and P(unsafe) its logistic.

Replay (many rows) and the online monitor (one row) call the same `probability`, so they give
bit-identical numbers (the leaves are the same whichever way they are found, and the sums the
same additions); they agree with sklearn's predict_proba to rounding (tests). Many rows go to
scikit-learn's compiled tree predictor (compiled_trees.py), which finds the same leaves and
adds them in the same order: the same bits, 2-10x faster than the walk (deep trees gain most).
"""

from __future__ import annotations

import numpy as np
from scipy.special import expit

_CHUNK_ROWS = 8192
# Up to this many rows of trees at least this deep (the online step), leaves by pointer
# doubling: one row of 85 trees 24 levels deep 55 us against the walk's 137 (a tree 5 levels
# deep costs either about the same, 37 us).
_DOUBLING_ROWS, _DOUBLING_DEPTH = 4, 8
# scikit-learn's compiled predictor (the same scores) from this many rows x levels on: it
# costs ~9 us a tree per call, the walk ~11 ns a row a tree a level (85 trees 24 levels deep:
# even at 32 rows; 200 of depth 5: at ~200), so the online step's one row stays with numpy.
_COMPILED_ROW_LEVELS = 1024
_NOT_YET = object()


class BoostedTrees:
    def __init__(
        self,
        feature: np.ndarray,
        threshold: np.ndarray,
        left: np.ndarray,
        right: np.ndarray,
        value: np.ndarray,
        baseline: float,
        max_depth: int,
    ):
        self.feature = feature  # (trees, nodes) int64
        self.threshold = threshold  # (trees, nodes) float64
        self.left, self.right = left, right  # (trees, nodes) int64; a leaf points to itself
        self.value = value  # (trees, nodes) float64, the leaf values
        self.baseline = float(baseline)
        self.max_depth = int(max_depth)
        n_trees, n_nodes = feature.shape
        # Flat views: node j of tree i is entry i * n_nodes + j.
        self._base = np.arange(n_trees, dtype=np.int64) * n_nodes
        self._feature = feature.ravel()
        self._threshold = threshold.ravel()
        self._left = (left + self._base[:, None]).ravel()
        self._right = (right + self._base[:, None]).ravel()
        self._value = value.ravel()
        self._compiled_trees = _NOT_YET
        self._compiled_from_rows = -(-_COMPILED_ROW_LEVELS // max(self.max_depth, 1))

    @property
    def n_trees(self) -> int:
        return self.feature.shape[0]

    @classmethod
    def from_sklearn(cls, model, raw_thresholds=None) -> BoostedTrees:
        """The trees of a fitted binary model; `raw_thresholds(features, thresholds)` maps
        splits fitted on transformed rows back to the features' own values
        (boost_fit.QuantileBins)."""
        if list(model.classes_) != [False, True]:
            raise ValueError(f"classes must be [False, True], got {model.classes_}")
        trees = [predictors[0].nodes for predictors in model._predictors]
        if any(tree["is_categorical"].any() for tree in trees):
            raise ValueError("categorical splits are not supported")
        n_nodes = max(len(tree) for tree in trees)
        shape = (len(trees), n_nodes)
        feature = np.zeros(shape, dtype=np.int64)
        threshold = np.zeros(shape)
        own = np.broadcast_to(np.arange(n_nodes), shape)
        left, right = own.copy(), own.copy()
        value = np.zeros(shape)
        depth = 0
        for i, tree in enumerate(trees):
            n = len(tree)
            inner = tree["is_leaf"] == 0
            feature[i, :n] = np.where(inner, tree["feature_idx"], 0)
            splits = tree["num_threshold"]
            if raw_thresholds is not None:
                splits = splits.copy()
                splits[inner] = raw_thresholds(tree["feature_idx"][inner], splits[inner])
            threshold[i, :n] = np.where(inner, splits, 0.0)
            left[i, :n] = np.where(inner, tree["left"], np.arange(n))
            right[i, :n] = np.where(inner, tree["right"], np.arange(n))
            value[i, :n] = np.where(inner, 0.0, tree["value"])
            depth = max(depth, int(tree["depth"].max()))
        baseline = float(np.asarray(model._baseline_prediction).ravel()[0])
        return cls(feature, threshold, left, right, value, baseline, depth)

    def raw_scores(self, rows: np.ndarray) -> np.ndarray:
        rows = np.asarray(rows, dtype=np.float64)
        if len(rows) >= self._compiled_from_rows and self._compiled() is not None:
            return self._compiled().raw_scores(rows)
        return self._walked(rows)

    def walked_raw_scores(self, rows: np.ndarray) -> np.ndarray:
        """The numpy walk, the definition of the scores (the compiled predictor gives the
        same bits; tests compare the two)."""
        return self._walked(np.asarray(rows, dtype=np.float64))

    def _walked(self, rows: np.ndarray) -> np.ndarray:
        if len(rows) <= _CHUNK_ROWS:  # the online step's row: the chunk itself, no copy loop
            return self._raw_chunk(rows)
        out = np.empty(len(rows))
        for start in range(0, len(rows), _CHUNK_ROWS):
            out[start : start + _CHUNK_ROWS] = self._raw_chunk(rows[start : start + _CHUNK_ROWS])
        return out

    def __getstate__(self) -> dict:
        # Sent to another process (replay --jobs, Ray), the compiled predictor is left behind
        # and built there on first use: the sentinel is this process's object, and unpickled
        # it would be taken for a predictor.
        state = dict(self.__dict__)
        state["_compiled_trees"] = None
        state["_compiled_pending"] = True
        return state

    def __setstate__(self, state: dict) -> None:
        if state.pop("_compiled_pending", False):
            state["_compiled_trees"] = _NOT_YET
        self.__dict__.update(state)

    def _compiled(self):
        """scikit-learn's compiled predictor on these trees (compiled_trees.py), built on
        first use; None where the arrays are not trees it follows as the walk does."""
        if self._compiled_trees is _NOT_YET:
            from .compiled_trees import compile_trees

            self._compiled_trees = compile_trees(self)
        return self._compiled_trees

    def _raw_chunk(self, rows: np.ndarray) -> np.ndarray:
        n_rows = len(rows)
        few_deep = n_rows <= _DOUBLING_ROWS and self.max_depth >= _DOUBLING_DEPTH
        leaf = self._leaves_by_doubling(rows) if few_deep else self._walk(rows)
        leaves = self._value[leaf]
        # The baseline first, then each tree in order: the same additions for every caller.
        scores = np.concatenate([np.full((n_rows, 1), self.baseline), leaves], axis=1)
        return np.cumsum(scores, axis=1)[:, -1]

    def _walk(self, rows: np.ndarray) -> np.ndarray:
        """(rows, trees) leaf of each tree: every tree walked one level at a time."""
        n_rows, n_features = rows.shape
        node = np.broadcast_to(self._base, (n_rows, self.n_trees))
        row_base = (np.arange(n_rows, dtype=np.int64) * n_features)[:, None]
        flat_rows = rows.ravel()
        for _ in range(self.max_depth):
            x = flat_rows[row_base + self._feature[node]]
            node = np.where(x <= self._threshold[node], self._left[node], self._right[node])
        return node

    def _leaves_by_doubling(self, rows: np.ndarray) -> np.ndarray:
        """The same leaves for a few rows (the online step): every node's next node for the
        row at once, then the next-node map composed with itself until it spans the deepest
        path (a leaf is its own next node), so the cost grows with log(depth), not depth:
        deep trees (scikit-learn's defaults grow them 15-25 levels deep) stay cheap online."""
        doublings = max(self.max_depth - 1, 0).bit_length()  # 2**doublings >= max_depth
        leaves = np.empty((len(rows), self.n_trees), dtype=np.int64)
        for i, row in enumerate(rows):
            successor = np.where(row[self._feature] <= self._threshold, self._left, self._right)
            for _ in range(doublings):
                successor = successor[successor]
            leaves[i] = successor[self._base]
        return leaves

    def probability(self, rows: np.ndarray) -> np.ndarray:
        """P(unsafe) per row (rows: (n, features))."""
        return expit(self.raw_scores(rows))

    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {
            f"{prefix}feature": self.feature,
            f"{prefix}threshold": self.threshold,
            f"{prefix}left": self.left,
            f"{prefix}right": self.right,
            f"{prefix}value": self.value,
            f"{prefix}scalars": np.array([self.baseline, self.max_depth], dtype=np.float64),
        }

    @classmethod
    def from_arrays(cls, arrays: dict, prefix: str) -> BoostedTrees:
        baseline, depth = arrays[f"{prefix}scalars"]
        parts = [arrays[f"{prefix}{name}"] for name in ("feature", "threshold", "left", "right")]
        value = arrays[f"{prefix}value"]
        if len({part.shape for part in [*parts, value]}) != 1:
            raise ValueError("boosted tree arrays disagree in shape")
        if value.ndim != 2:
            raise ValueError("boosted tree arrays must be (trees, nodes)")
        n_nodes = value.shape[1]
        if not 0 <= depth <= n_nodes:  # the walk runs `depth` levels: bound it by the nodes
            raise ValueError(f"boosted tree depth {depth} impossible with {n_nodes} nodes")
        for name, part in zip(("left", "right"), parts[2:], strict=True):
            if part.size and (part.min() < 0 or part.max() >= n_nodes):
                raise ValueError(f"boosted tree {name} children out of range")
        if parts[0].size and parts[0].min() < 0:
            raise ValueError("boosted trees test a negative feature index")
        if not (np.isfinite(parts[1]).all() and np.isfinite(value).all()):
            raise ValueError("boosted tree thresholds and values must be finite")
        if not np.isfinite(baseline):
            raise ValueError("boosted tree baseline must be finite")
        return cls(
            parts[0].astype(np.int64),
            parts[1].astype(np.float64),
            parts[2].astype(np.int64),
            parts[3].astype(np.int64),
            value.astype(np.float64),
            float(baseline),
            int(depth),
        )
