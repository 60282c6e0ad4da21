"""The monitor step by step, for a live agent: same numbers as replay, microseconds per step.

Each tree keeps its current root-to-leaf path. When a step changes one feature (a new abstract
state for presence features, any seen state for frequency), only trees whose path tests that
feature can move, and they are re-walked from the first node that tests it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .abstraction import UNSEEN
from .calibration import AlarmRule
from .features import PRESENCE
from .monitor import CRITERIA, SafetyMonitor, Z


@dataclass(frozen=True)
class Risk:
    t: int
    p: float
    sigma: float
    low: float
    up: float
    unseen: int  # unseen abstract states so far in this episode
    alarm: bool  # the monitor's rule fires at t (or unseen, if so configured)
    first_alarm_step: int | None  # the rule's first alarm so far (sticky decision)
    alarms: dict[str, bool]  # criterion -> its value crosses the rule's threshold at t
    first_alarm: dict[str, int | None]  # criterion -> first such step so far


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
        self._t = 0
        self._unseen = 0
        self._first_alarm: dict[str, int | None] = dict.fromkeys(CRITERIA)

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
        values = {"upper": p + half, "probability": p, "lower": p - half}
        alarms = {}
        for criterion in CRITERIA:
            alarm = bool(self.rule.fires(values[criterion])) or (
                self.alarm_on_unseen and self._unseen > 0
            )
            alarms[criterion] = alarm
            if alarm and self._first_alarm[criterion] is None:
                self._first_alarm[criterion] = self._t
        statistic = self.rule.statistic
        risk = Risk(
            self._t,
            p,
            sigma,
            p - half,
            p + half,
            self._unseen,
            alarms[statistic],
            self._first_alarm[statistic],
            alarms,
            dict(self._first_alarm),
        )
        self._t += 1
        return risk

    def _rewalk(self, feature: int) -> None:
        for tree, first in enumerate(self._first_test):
            position = first.get(feature)
            if position is None:
                continue
            path = self._paths[tree]
            leaf, tail = self._ensemble.leaf_from(tree, path[position][0], self._features)
            self._set_path(tree, path[:position] + tail, leaf)
