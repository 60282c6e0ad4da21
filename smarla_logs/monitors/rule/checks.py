"""Warnings about an alarm rule that cannot mean what it says, instead of silent failure."""

from __future__ import annotations

import numpy as np

from ...base.words import Named, Worded
from ...corpus import Corpus
from ..scores import RiskCurves
from ..vocabulary import rate_text
from .calibration import (
    DEFAULT_FALSE_ALARM_RATE,
    FIXED,
    AlarmRule,
    episodes_needed,
    false_alarm_quantile,
    percent,
    too_few_for_budget,
)

# Below this share of unsafe calibration episodes caught, the rule's recall is warned of.
LOW_RECALL = 0.5
# The confidence at which a marginal rule's calibration size is judged: with fewer safe
# calibration episodes than a 90%-confident rule needs, the budget is a promise on average only.
SIZE_CONFIDENCE = 0.9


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
            + ("" if allowed == budget else f" plus noise ({rate_text(allowed)})")
            + ": its first alarms say nothing about the episode"
            + (
                Worded(
                    " (the paper's fixed threshold; drop ",
                    Named("threshold"),
                    " for a calibrated one)",
                )
                if rule.kind == FIXED
                else ""
            )
        )
    if rule.kind == FIXED:
        return warnings
    return warnings + calibration_warnings(rule)


def calibration_warnings(rule: AlarmRule) -> list[str]:
    """What the calibration itself says about a calibrated rule: a set too small for the
    budget (no threshold, or one whose rate is a loose draw), a rule that misses most unsafe
    calibration episodes."""
    budget, n_safe, confidence = rule.false_alarm_rate, rule.calibration_safe, rule.confidence
    if too_few_for_budget(n_safe, budget, confidence):
        needed = episodes_needed(budget, confidence)
        which = "" if confidence is None else f" at {percent(confidence)} confidence"
        return [
            Worded(
                f"only {n_safe} safe calibration episodes: a {rate_text(budget)} budget{which} "
                f"needs at least {needed}, so the rule never alarms; record more episodes or "
                "raise ",
                Named("false_alarm_rate"),
            )
        ]
    warnings = []
    sure = episodes_needed(budget, SIZE_CONFIDENCE)
    if confidence is None and n_safe < sure:
        tail = false_alarm_quantile(n_safe, budget, None, SIZE_CONFIDENCE)
        warnings.append(
            Worded(
                f"only {n_safe} safe calibration episodes: the {rate_text(budget)} budget holds on "
                "average over calibration draws, and one monitor in ten calibrated on so few "
                f"has a false-alarm rate above {rate_text(tail)}; {sure} would let ",
                Named("confidence", SIZE_CONFIDENCE),
                " promise the budget for this monitor",
            )
        )
    recall = rule.calibration_recall
    if recall is not None and recall < LOW_RECALL:
        unsafe = rule.calibration_episodes - n_safe
        warnings.append(
            f"the rule catches {recall:.0%} of the {unsafe} unsafe calibration episodes "
            f"(under {LOW_RECALL:.0%}): at a {rate_text(budget)} budget it misses most of "
            "them; more training episodes, a larger budget or another model may help"
        )
    return warnings
