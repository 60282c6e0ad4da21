"""SMARLA step by step, for a live agent: same numbers as replay, microseconds per step.

Each tree keeps its current root-to-leaf path. When a step changes one feature (a new abstract
state for presence features, any seen state for frequency), only trees whose path tests that
feature can move, and they are re-walked from the first node that tests it. The rule's
bookkeeping is every model's (monitors' online.py over this scorer).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..abstraction import UNSEEN
from ..scores import Scores
from .features import PRESENCE
from .settings import Z

if TYPE_CHECKING:
    from .model import SafetyMonitor


class OnlineForest:
    """One episode of the forest step by step: each step's Scores (P, its band, unseen states)."""

    def __init__(self, monitor: SafetyMonitor):
        self.monitor = monitor
        self._ensemble = monitor.ensemble
        self._presence = monitor.features == PRESENCE
        self._half_scale = Z / np.sqrt(self._ensemble.n_trees)
        ensemble = self._ensemble
        self._features: dict[int, float] = {}
        self._paths: list[list[tuple[int, int]]] = []
        self._first_test: list[dict[int, int]] = []
        self._probs = np.empty(ensemble.n_trees)
        for tree in range(ensemble.n_trees):
            leaf, path = ensemble.leaf_from(tree, 0, self._features)
            self._set_path(tree, path, leaf)
        self._unseen = 0

    def _set_path(self, tree: int, path: list[tuple[int, int]], leaf: int) -> None:
        first: dict[int, int] = {}
        for position, (_, feature) in enumerate(path):
            first.setdefault(feature, position)
        if tree < len(self._paths):
            self._paths[tree], self._first_test[tree] = path, first
        else:
            self._paths.append(path)
            self._first_test.append(first)
        self._probs[tree] = self._ensemble.leaf_p[tree][leaf]

    def __call__(self, q_values: np.ndarray) -> Scores:
        state = self.monitor.abstraction.state_of(q_values)
        if state == UNSEEN:
            self._unseen += 1
        else:
            previous = self._features.get(state, 0.0)
            if not (self._presence and previous):
                self._features[state] = 1.0 if self._presence else previous + 1.0
                self._rewalk(state)
        p = float(self._probs.mean())
        sigma = float(self._probs.std())
        half = self._half_scale * sigma
        return Scores(p=p, low=p - half, up=p + half, sigma=sigma, unseen=self._unseen)

    def _rewalk(self, feature: int) -> None:
        for tree, first in enumerate(self._first_test):
            position = first.get(feature)
            if position is None:
                continue
            path = self._paths[tree]
            leaf, tail = self._ensemble.leaf_from(tree, path[position][0], self._features)
            self._set_path(tree, path[:position] + tail, leaf)
