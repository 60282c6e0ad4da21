"""A monitor and its rule in words, the same in every report: model, design, the statistic
its rule reads, the guarantee, the signals by the case's action names, alarm timing."""

from __future__ import annotations

import math

from ..monitors import (
    AlarmRule,
    Monitor,
    rate_text,
    reads_text,
    signal_name,
    timing_text,
)

__all__ = [
    "alarm_timing",
    "design_text",
    "first_step_text",
    "guarantee_text",
    "model_name",
    "monitor_text",
    "reads_sentence",
    "sentence_case",
    "signal_gains",
    "signal_name",  # the vocabulary's: a feature by the case's action names
]


def model_name(monitor: Monitor) -> str:
    return monitor.model_label


def design_text(monitor: Monitor) -> str:
    """The design, with its level where it reads abstract states (as its model says it)."""
    return monitor.described_design


def reads_sentence(monitor: Monitor, rule: AlarmRule | None = None) -> str:
    """'the rule reads combined: the mean of two ranks...': as the terminal, inspect, the
    pages and the recordings say it."""
    statistic = (rule or monitor.rule).statistic
    return reads_text(statistic, monitor.statistic_description(statistic))


def signal_gains(monitor: Monitor) -> list[dict]:
    """The boosted model's share of split gain per feature, largest first: the feature's
    file name, its name in the case's words, and the share (empty for a model without)."""
    shares = sorted((monitor.info.feature_importance or {}).items(), key=lambda kv: -kv[1])
    actions = list(monitor.info.action_names)
    return [{"feature": f, "name": signal_name(f, actions), "share": g} for f, g in shares]


def alarm_timing(row: dict) -> str:
    """When the rule's caught unsafe episodes alarm, in words (a decision table's row: the
    same statistics as the summary's, by the same names)."""
    length = row["decision_avg"] + row["remaining_avg"] + 1  # each: n = j + (n - j - 1) + 1
    return timing_text(
        {
            "TP": row.get("TP", 0),
            "mean_alarm_step": row["decision_avg"],
            "caught_mean_length": length,
            "mean_steps_left": row["remaining_avg"],
            "episode_left_pct": row["remaining_pct_avg"],
        }
    )


def first_step_text(at_start: int, alarms: int) -> str:
    """The alarms that fire at t=0, counted and explained ('' when none do)."""
    if not at_start:
        return ""
    return (
        f"{at_start} of {alarms} alarms fire at the first step (t=0): decided from the start "
        "state alone (its Q-values), before the agent has acted; the outcome is read from "
        "where the episode starts"
    )


def monitor_text(monitor: Monitor) -> str:
    """'hybrid monitor (boosted trees on ...)': what every title and table names."""
    return f"{model_name(monitor)} monitor ({design_text(monitor)})"


def sentence_case(text: str) -> str:
    """A sentence that starts a line: its first letter upper-case."""
    return text[:1].upper() + text[1:]


def guarantee_text(rule: AlarmRule) -> str:
    """What the rule promises about false alarms (the promise every surface states, the
    rule's own), then what it does not promise and what it did on its calibration episodes."""
    promise = rule.guarantee()
    text = f"{sentence_case(promise)}."
    if rule.kind != "calibrated" or math.isinf(rule.threshold):
        return text
    text += " Nothing is promised about how many unsafe episodes it catches, nor how early."
    if rule.calibration_recall is not None:
        text += (
            f" On its calibration episodes it caught {rate_text(rule.calibration_recall)} of "
            "the unsafe ones."
        )
    return text
