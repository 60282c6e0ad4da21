"""An alarm rule's decisions, whatever the model: the first alarm of each episode (a sticky
decision), the confusion counts of first alarms against the episodes' labels and their rates,
and online, step by step, the same bookkeeping (StickyAlarms). Replay, the evaluation, the
comparison and the online step count them here."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scores import CRITERIA
from .calibration import AlarmRule, first_flagged

__all__ = ["Risk", "StickyAlarms", "confusion", "first_flagged", "rates"]


def confusion(alarmed: np.ndarray, unsafe: np.ndarray) -> dict[str, int]:
    """TP, FP, FN and TN of episodes that alarmed (`alarmed`) against their labels."""
    alarmed, unsafe = np.asarray(alarmed, dtype=bool), np.asarray(unsafe, dtype=bool)
    return {
        "TP": int((alarmed & unsafe).sum()),
        "FP": int((alarmed & ~unsafe).sum()),
        "FN": int((~alarmed & unsafe).sum()),
        "TN": int((~alarmed & ~unsafe).sum()),
    }


def rates(counts: dict) -> dict[str, float]:
    """Recall (of the unsafe episodes) and false-alarm rate (of the safe ones) of confusion
    counts; 0 where a class has no episode."""
    return {
        "recall": counts["TP"] / max(1, counts["TP"] + counts["FN"]),
        "fp_rate": counts["FP"] / max(1, counts["FP"] + counts["TN"]),
    }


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
