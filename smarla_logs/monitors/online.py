"""Any model step by step, for a live agent: its per-episode scorer (`online_scorer`, or the
interface's default) gives each step's Scores, and the rule's sticky alarms (rule/decisions.py:
StickyAlarms, the same bookkeeping as replay) decide; the safety wrapper
(recorders/safety_wrapper.py) runs it."""

from __future__ import annotations

import numpy as np

from .rule.calibration import AlarmRule
from .rule.decisions import Risk, StickyAlarms


class OnlineMonitor:
    """`start_episode()`, then `step(q_values) -> Risk` at every step: the monitor's numbers
    for the episode so far and the rule's decision, sticky from its first alarm."""

    def __init__(self, monitor, rule: AlarmRule, alarm_on_unseen: bool = False):
        self.monitor, self.rule, self.alarm_on_unseen = monitor, rule, alarm_on_unseen
        self.start_episode()

    def start_episode(self) -> None:
        self._score = self.monitor.online_scorer(self.rule.statistic)
        self._alarms = StickyAlarms(self.rule, self.alarm_on_unseen)

    def step(self, q_values: np.ndarray) -> Risk:
        scores = self._score(q_values)
        p = scores.p
        low, up = (p, p) if scores.low is None else (scores.low, scores.up)
        sigma = 0.0 if scores.sigma is None else scores.sigma
        unseen = 0 if scores.unseen is None else scores.unseen
        return self._alarms.risk(p, sigma, low, up, unseen=unseen, extra=scores.extra or None)
