"""A monitor and its rule in words, the same in every report: model, design, the statistic
its rule reads, the guarantee, the signals by the case's action names, alarm timing."""

from __future__ import annotations

import math

from ..monitors import AlarmRule, Monitor, percent


def model_name(monitor: Monitor) -> str:
    return monitor.model_label


def design_text(monitor: Monitor) -> str:
    """The design, with its level where it reads abstract states (as its model says it)."""
    return monitor.described_design


def statistic_text(monitor: Monitor, rule: AlarmRule | None = None) -> str:
    """'combined: the mean of two ranks...': the statistic `rule` (default: the monitor's own)
    reads, named and defined in one sentence."""
    statistic = (rule or monitor.rule).statistic
    return f"{statistic}: {monitor.statistic_description(statistic)}"


def signal_name(feature: str, action_names: list[str] | tuple[str, ...]) -> str:
    """A model's feature by the case's names: q_4 -> 'Q(slower)' (others as they are)."""
    if feature.startswith("q_") and feature[2:].isdigit():
        index = int(feature[2:])
        if index < len(action_names):
            return f"Q({action_names[index]})"
    return feature


def signal_gains(monitor: Monitor) -> list[dict]:
    """The boosted model's share of split gain per feature, largest first: the feature's
    file name, its name in the case's words, and the share (empty for a model without)."""
    shares = sorted((monitor.info.feature_importance or {}).items(), key=lambda kv: -kv[1])
    actions = list(monitor.info.action_names)
    return [{"feature": f, "name": signal_name(f, actions), "share": g} for f, g in shares]


def alarm_timing(row: dict) -> str:
    """When the rule's caught unsafe episodes alarm, in words: the mean alarm step out of
    their mean length, the steps before the end and the share of the episode left."""
    if not row.get("TP"):
        return "no unsafe episode caught: no alarm timing"
    length = row["decision_avg"] + row["remaining_avg"] + 1  # each: n = j + (n - j - 1) + 1
    return (
        f"caught unsafe episodes alarm at step {row['decision_avg']:.1f} of their "
        f"{length:.1f} on average: {row['remaining_avg']:.1f} steps before their end, "
        f"{row['remaining_pct_avg']:.0f}% of the episode left"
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


def guarantee_text(rule: AlarmRule) -> str:
    """What the rule promises about false alarms, in plain words."""
    if rule.kind != "calibrated":
        return "A fixed threshold (the paper's rule): nothing bounds how many safe episodes alarm."
    budget = f"{rule.false_alarm_rate:.0%}"
    if math.isinf(rule.threshold):
        return (
            f"It never alarms: {rule.calibration_safe} safe calibration episodes are too few "
            f"for a {budget} budget (the rank the threshold needs does not exist)."
        )
    caught = ""
    if rule.calibration_recall is not None:
        share = f"{rule.calibration_recall:.0%}"
        caught = f" On its calibration episodes it caught {share} of the unsafe ones."
    unpromised = " Nothing is promised about how many unsafe episodes it catches, nor how early."
    if rule.confidence is not None:
        return (
            f"With {percent(rule.confidence)} confidence over the draw of its "
            f"{rule.calibration_safe} safe calibration episodes (which the model never saw), "
            f"this monitor's own false-alarm rate on new safe episodes drawn like them is at "
            f"most {budget}.{unpromised}{caught}"
        )
    return (
        f"A new safe episode, drawn like the {rule.calibration_safe} safe calibration episodes "
        f"(which the model never saw), alarms with probability at most {budget} on average "
        f"over the draw of calibration episodes: an average over the calibration sets one "
        f"might have drawn, so this one monitor's rate may be above it (a monitor fitted with "
        f"--confidence C has it hold for itself with probability C).{unpromised}{caught}"
    )
