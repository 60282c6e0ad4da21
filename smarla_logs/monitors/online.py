"""The monitor step by step, for a live agent: same numbers as replay, microseconds per step.

Each tree keeps its current root-to-leaf path. When a step changes one feature (a new abstract
state for presence features, any seen state for frequency), only trees whose path tests that
feature can move, and they are re-walked from the first node that tests it (SMARLA).
The hybrid's features change every step, so OnlineBoostedMonitor builds the step's row and walks
every tree with the routine replay uses. StickyAlarms is the rule's bookkeeping for both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .abstraction import UNSEEN
from .base import CRITERIA, Z
from .calibration import AlarmRule
from .features import PRESENCE

if TYPE_CHECKING:
    from .hybrid import BoostedMonitor
    from .smarla import SafetyMonitor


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


class StickyAlarms:
    """Per episode: whether the rule fires at each step, and the first step it fired."""

    def __init__(self, rule: AlarmRule, alarm_on_unseen: bool):
        self.rule, self.alarm_on_unseen = rule, alarm_on_unseen
        self.t = 0
        self.first_alarm: dict[str, int | None] = dict.fromkeys(CRITERIA)

    def risk(
        self, p: float, sigma: float, low: float, up: float, *, unseen: int, extra=None
    ) -> Risk:
        values = {"upper": up, "probability": p, "lower": low} | (extra or {})
        alarms = {}
        for criterion in dict.fromkeys([*CRITERIA, self.rule.statistic]):
            alarm = bool(self.rule.fires(values[criterion])) or (
                self.alarm_on_unseen and unseen > 0
            )
            alarms[criterion] = alarm
            if alarm and self.first_alarm.get(criterion) is None:
                self.first_alarm[criterion] = self.t
        statistic = self.rule.statistic
        risk = Risk(
            self.t,
            p,
            sigma,
            low,
            up,
            unseen,
            alarms[statistic],
            self.first_alarm.get(statistic),
            alarms,
            dict(self.first_alarm),
        )
        self.t += 1
        return risk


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


class OnlineBoostedMonitor:
    """The hybrid (or step) monitor step by step: the features row of this step, one call to
    the same tree evaluation replay uses (bit-identical P)."""

    def __init__(
        self, monitor: BoostedMonitor, threshold: float | None = None, alarm_on_unseen: bool = False
    ):
        self.monitor = monitor
        self.rule = monitor.rule if threshold is None else AlarmRule.fixed(threshold)
        self.alarm_on_unseen = alarm_on_unseen
        self._features = monitor.online_features()
        self.start_episode()

    def start_episode(self) -> None:
        self._features.start_episode()
        self._unseen = 0
        self._alarms = StickyAlarms(self.rule, self.alarm_on_unseen)

    def step(self, q_values: np.ndarray) -> Risk:
        abstraction = self.monitor.abstraction
        state = UNSEEN if abstraction is None else abstraction.state_of(q_values)
        if abstraction is not None and state == UNSEEN:
            self._unseen += 1
        row = self._features.row(q_values, state)
        p = float(self.monitor.trees.probability(row[None, :])[0])
        extra = None  # the rule's own statistic, only when it reads one (a sort per step)
        if self.rule.statistic not in CRITERIA:
            statistics = self.monitor.rule_statistics(np.array([p]), np.asarray(q_values)[None, :])
            extra = {self.rule.statistic: float(statistics[self.rule.statistic][0])}
        return self._alarms.risk(p, 0.0, p, p, unseen=self._unseen, extra=extra)
