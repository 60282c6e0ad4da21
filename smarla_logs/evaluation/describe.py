"""A monitor and its rule in words, the same in every report: model, design, the guarantee."""

from __future__ import annotations

import math

from ..monitors import AlarmRule, Monitor, percent


def model_name(monitor: Monitor) -> str:
    return monitor.model_label


def design_text(monitor: Monitor) -> str:
    """The design, with its level where it reads abstract states (as its model says it)."""
    return monitor.described_design


def monitor_text(monitor: Monitor) -> str:
    """'hybrid monitor (step features + -q_max)': what every title and table names."""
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
        f"over the draw of calibration episodes (the marginal rule: this monitor's own rate "
        f"may be above it; --confidence C bounds it).{unpromised}{caught}"
    )
