"""An alarm rule's decisions, whatever the model: the one home of the numbers every surface
shows of them. From per-step flags, the first alarm of each episode (a sticky decision:
first_flagged); from first alarms, the confusion counts against the episodes' labels, their
rates, and when the caught episodes alarmed (decision_row: the paper's Table 1 row;
summary_row: a row of the summary table, its columns SUMMARY_COLUMNS); online, step by step,
the same bookkeeping (StickyAlarms). Replay, the evaluation, the comparison, the pages, the
terminal and the online step all count them here (numpy only: the frames are scoring's)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scores import CRITERIA
from ..vocabulary import SUMMARY
from .calibration import AlarmRule, first_flagged

__all__ = [
    "SUMMARY_COLUMNS",
    "SUMMARY_NAMES",
    "Risk",
    "StickyAlarms",
    "caught_timing",
    "confusion",
    "decision_row",
    "first_flagged",
    "rates",
    "summary_row",
]

# The summary table's columns (one row per decision: replay's summary, analyse's summary.csv
# and pages, the terminal's table), each with what it holds: the vocabulary's (one name and
# one sentence per statistic, docs/outputs.md's words, which a test holds to these).
SUMMARY_COLUMNS: tuple[tuple[str, str], ...] = tuple((s.key, s.sentence) for s in SUMMARY)
SUMMARY_NAMES = tuple(name for name, _ in SUMMARY_COLUMNS)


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
class CaughtTiming:
    """When each caught unsafe episode (TP) alarmed: its first-alarm step j, its length n,
    the steps left after the alarm n-j-1 and their share of the episode (n-j-1)/n in %."""

    step: np.ndarray
    length: np.ndarray
    left: np.ndarray
    left_pct: np.ndarray


def caught_timing(first_alarm: np.ndarray, lengths: np.ndarray, unsafe: np.ndarray) -> CaughtTiming:
    """The caught unsafe episodes' timing from each episode's first alarm (-1: none)."""
    first_alarm = np.asarray(first_alarm, dtype=np.int64)
    caught = (first_alarm >= 0) & np.asarray(unsafe, dtype=bool)
    length = np.asarray(lengths)[caught].astype(float)
    step = first_alarm[caught].astype(float)
    left = length - step - 1
    return CaughtTiming(step, length, left, left / length * 100)


def _stat(values: np.ndarray, function) -> float:
    return float(function(values)) if len(values) else float("nan")


def decision_row(first_alarm: np.ndarray, lengths: np.ndarray, unsafe: np.ndarray) -> dict:
    """The paper's decision-table row (Table 1, RQ3) of each episode's first alarm (-1: none):
    TP/FP/FN/TN, the unsafe episodes, the caught ones' decision step and remaining steps
    (min, mean, max), the mean share remaining in %, and the alarms at t=0."""
    first_alarm, unsafe = np.asarray(first_alarm, dtype=np.int64), np.asarray(unsafe, dtype=bool)
    caught = caught_timing(first_alarm, lengths, unsafe)
    return {
        **confusion(first_alarm >= 0, unsafe),
        "unsafe": int(unsafe.sum()),
        "decision_min": _stat(caught.step, np.min),
        "decision_avg": _stat(caught.step, np.mean),
        "decision_max": _stat(caught.step, np.max),
        "remaining_min": _stat(caught.left, np.min),
        "remaining_avg": _stat(caught.left, np.mean),
        "remaining_max": _stat(caught.left, np.max),
        "remaining_pct_avg": _stat(caught.left_pct, np.mean),
        # Alarms decided from the start state alone (before the agent has acted).
        "alarms_at_t0": int((first_alarm == 0).sum()),
    }


def summary_row(first_alarm: np.ndarray, lengths: np.ndarray, unsafe: np.ndarray) -> dict:
    """A summary-table row of each episode's first alarm (-1: none): SUMMARY_NAMES but the
    criterion, in their order; the same numbers as decision_row's (mean_alarm_step is its
    decision_avg, mean_steps_left its remaining_avg, episode_left_pct its remaining_pct_avg)."""
    first_alarm, unsafe = np.asarray(first_alarm, dtype=np.int64), np.asarray(unsafe, dtype=bool)
    counts = confusion(first_alarm >= 0, unsafe)
    caught = caught_timing(first_alarm, lengths, unsafe)
    return {
        **counts,
        **rates(counts),
        "mean_alarm_step": _stat(caught.step, np.mean),
        "caught_mean_length": _stat(caught.length, np.mean),
        "mean_steps_left": _stat(caught.left, np.mean),
        "episode_left_pct": _stat(caught.left_pct, np.mean),
        "alarms_at_t0": int((first_alarm == 0).sum()),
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
