"""The boosted model step by step: its features change every step, so the step's row is built
and every tree walked with the routine replay uses (bit-identical P)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..abstraction import UNSEEN
from ..rule.calibration import AlarmRule
from ..rule.decisions import Risk, StickyAlarms
from ..settings import CRITERIA

if TYPE_CHECKING:
    from .model import BoostedMonitor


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
