"""Warnings about an alarm rule that cannot mean what it says, instead of silent failure."""

from __future__ import annotations

import numpy as np

from ..corpus import Corpus
from .base import RiskCurves
from .calibration import DEFAULT_FALSE_ALARM_RATE, FIXED, AlarmRule, too_few_for_budget


def t0_alarm_share(curves: RiskCurves, corpus: Corpus, rule: AlarmRule) -> float:
    """Share of the safe episodes whose rule already fires at t=0."""
    first_steps = corpus.offsets[:-1]
    fires = rule.fires(curves.value(rule.statistic)[first_steps])
    safe = ~corpus.unsafe
    return float(fires[safe].mean()) if safe.any() else 0.0


def rule_warnings(rule: AlarmRule, curves: RiskCurves, corpus: Corpus, where: str) -> list[str]:
    """Plain-language warnings for this rule on these episodes (`where` names them)."""
    budget = rule.false_alarm_rate if rule.kind != FIXED else DEFAULT_FALSE_ALARM_RATE
    warnings = []
    share = t0_alarm_share(curves, corpus, rule)
    # A calibrated rule keeps the budget in expectation; on n safe episodes its share moves by
    # about sqrt(A(1-A)/n), so only a share beyond two of those says its first alarms are
    # a storm rather than noise (a fixed rule promises nothing: the budget itself is the line).
    allowed = budget
    n_safe = int((~corpus.unsafe).sum())
    if rule.kind != FIXED and n_safe:
        allowed = budget + 2 * np.sqrt(budget * (1 - budget) / n_safe)
    if share > allowed:
        warnings.append(
            f"the rule ({rule.describe()}) alarms at t=0 on {share:.0%} of the safe {where}, "
            f"more than the {budget:.0%} budget"
            + ("" if allowed == budget else f" plus noise ({allowed:.1%})")
            + ": its first alarms say nothing about the episode"
            + (
                " (the paper's fixed threshold; drop --threshold for a calibrated one)"
                if rule.kind == FIXED
                else ""
            )
        )
    if rule.kind != FIXED and too_few_for_budget(rule.calibration_safe, budget):
        needed = int(np.ceil(1 / budget - 1))
        warnings.append(
            f"only {rule.calibration_safe} safe calibration episodes: a {budget:.0%} budget "
            f"needs at least {needed}, so the rule never alarms; record more episodes or raise "
            "--false-alarm-rate"
        )
    return warnings
