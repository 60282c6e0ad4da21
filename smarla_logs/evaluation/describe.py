"""A monitor and its rule in words, the same in every report: model, design, the guarantee."""

from __future__ import annotations

import math

from ..monitors import SMARLA, AlarmRule, Monitor

MODEL_NAMES = {SMARLA: "SMARLA", "hybrid": "hybrid", "step": "step classifier"}


def model_name(monitor: Monitor) -> str:
    return MODEL_NAMES.get(monitor.info.model, monitor.info.model)


def design_text(monitor: Monitor) -> str:
    """The design, with its level where it reads abstract states (SMARLA's says it itself)."""
    design = monitor.design
    if monitor.n_states and monitor.info.model != SMARLA:
        design += f", d={monitor.info.d:.4g} ({monitor.n_states} abstract states)"
    return design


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
    return (
        f"A new safe episode, drawn like the {rule.calibration_safe} safe calibration episodes "
        f"(which the model never saw), alarms with probability at most {budget}: over many "
        f"safe episodes, at most about {budget} of them ever alarm. Nothing is promised about "
        f"how many unsafe episodes it catches, nor how early.{caught}"
    )
