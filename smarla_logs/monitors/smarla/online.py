"""SMARLA step by step, for a live agent: same numbers as replay, microseconds per step.

Each tree keeps its current root-to-leaf path. When a step changes one feature (a new abstract
state for presence features, any seen state for frequency), only trees whose path tests that
feature can move, and they are re-walked from the first node that tests it. The rule's
bookkeeping is every model's (rule/decisions.py: StickyAlarms).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..abstraction import UNSEEN
from ..base import Z
from ..rule.calibration import AlarmRule
from ..rule.decisions import Risk, StickyAlarms
from .features import PRESENCE

if TYPE_CHECKING:
    from .model import SafetyMonitor


class OnlineMonitor:
    def __init__(
        self,
        monitor: SafetyMonitor,
        threshold: float | None = None,
        alarm_on_unseen: bool = False,
    ):
        """threshold=None: the monitor's own rule; a number: the paper's fixed threshold."""
        self.monitor = monitor
        self.rule = monitor.rule if threshold is None else AlarmRule.fixed(threshold)
        self.alarm_on_unseen = alarm_on_unseen
        self._ensemble = monitor.ensemble
        self._presence = monitor.info.features == PRESENCE
        self._half_scale = Z / np.sqrt(self._ensemble.n_trees)
        self.start_episode()

    def start_episode(self) -> None:
        ensemble = self._ensemble
        self._features: dict[int, float] = {}
        self._paths: list[list[tuple[int, int]]] = []
        self._first_test: list[dict[int, int]] = []
        self._probs = np.empty(ensemble.n_trees)
        for tree in range(ensemble.n_trees):
            leaf, path = ensemble.leaf_from(tree, 0, self._features)
            self._set_path(tree, path, leaf)
        self._unseen = 0
        self._alarms = StickyAlarms(self.rule, self.alarm_on_unseen)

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

    def step(self, q_values: np.ndarray) -> Risk:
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
        return self._alarms.risk(p, sigma, p - half, p + half, unseen=self._unseen)

    def _rewalk(self, feature: int) -> None:
        for tree, first in enumerate(self._first_test):
            position = first.get(feature)
            if position is None:
                continue
            path = self._paths[tree]
            leaf, tail = self._ensemble.leaf_from(tree, path[position][0], self._features)
            self._set_path(tree, path[:position] + tail, leaf)
