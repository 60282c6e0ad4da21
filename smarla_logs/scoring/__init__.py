"""Scoring a monitor's alarms, what replay, the evaluation and viz share: which outputs apply to
a monitor, the per-step flags of a rule or of the paper's fixed threshold, each episode's first
alarm (a sticky decision), the example episodes, and the summary table of first alarms (one
row per decision: the monitors' summary_row, columns SUMMARY_NAMES). The row's numbers are
computed in one place, monitors/rule/decisions.py; replay's own frames are pipeline/replay's."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..corpus import Corpus
from ..monitors import (
    CRITERIA,
    SUMMARY_NAMES,
    AlarmRule,
    Monitor,
    RiskCurves,
    first_flagged,
    summary_row,
)


@dataclass(frozen=True)
class Applies:
    """Which of a monitor's outputs mean something for it, as its model says: the paper's
    fixed-threshold criteria (SMARLA's), the bounds (a model with a spread: a boosted model's
    would equal P), unseen abstract states (a design that reads abstract states)."""

    criteria: tuple[str, ...]  # the paper's fixed-T criteria (alarm_CRITERION columns)
    bounds: bool  # sigma, low, up
    unseen: bool

    @classmethod
    def of(cls, monitor: Monitor) -> Applies:
        return cls(monitor.paper_criteria, monitor.has_bounds, monitor.has_unseen)


def paper_rule_name(criterion: str, threshold: float) -> str:
    """How a table row of the paper's fixed-threshold rule is named (never just 'upper')."""
    return f"paper: {criterion} >= {threshold:g}"


def paper_twin(rule: AlarmRule | None, threshold: float) -> str | None:
    """The paper's criterion at T that `rule` is (a fixed rule), else None: its row or line
    would repeat the rule's."""
    if rule is None:
        return None
    return next((c for c in CRITERIA if rule == AlarmRule.fixed(threshold, c)), None)


def as_rule(rule: AlarmRule | float) -> AlarmRule:
    """A bare number is the paper's fixed threshold."""
    return rule if isinstance(rule, AlarmRule) else AlarmRule.fixed(float(rule))


def alarm_flags(
    curves: RiskCurves,
    criterion: str,
    rule: AlarmRule | float,
    alarm_on_unseen: bool = False,
) -> np.ndarray:
    """Per step: does `criterion`'s value cross the rule's threshold (the rule's strictness)."""
    flags = as_rule(rule).fires(curves.value(criterion))
    if alarm_on_unseen:
        flags |= curves.unseen > 0
    return flags


def rule_flags(curves: RiskCurves, rule: AlarmRule, alarm_on_unseen: bool = False) -> np.ndarray:
    """Per step: does the monitor's own rule fire."""
    return alarm_flags(curves, rule.statistic, rule, alarm_on_unseen)


def first_alarm_steps(corpus: Corpus, flags: np.ndarray) -> np.ndarray:
    """Per episode the first step whose flag is set, -1 where none is (sticky decision);
    flags are per step of `corpus`, in its order, as every monitor's risk curves are."""
    return first_flagged(flags, corpus.offsets)


def pick_examples(
    corpus: Corpus,
    curves: RiskCurves,
    rule: AlarmRule | float,
    missed_unsafe_if_none_caught: bool = True,
) -> tuple[list[int], list[str]]:
    """The paper's example episodes (by the rule, or the upper criterion at a fixed threshold):
    an unsafe one the monitor caught (else, if allowed, any unsafe one), a false positive and a
    quiet safe one, each as available."""
    rule = as_rule(rule)
    first = first_alarm_steps(corpus, rule_flags(curves, rule))
    caught = np.flatnonzero(corpus.unsafe & (first >= 0))
    options = [
        ("unsafe", caught),
        ("unsafe", np.flatnonzero(corpus.unsafe) if missed_unsafe_if_none_caught else caught),
        ("false positive", np.flatnonzero(~corpus.unsafe & (first >= 0))),
        ("safe", np.flatnonzero(~corpus.unsafe & (first < 0))),
    ]
    indices, roles = [], []
    for role, candidates in options:
        if role in roles or not len(candidates):
            continue
        indices.append(int(candidates[0]))
        roles.append(role)
    return indices, roles


def confusion_summary(
    decisions: pd.DataFrame, threshold: float = 0.5, *, rule: AlarmRule | None = None
) -> pd.DataFrame:
    """Per decision: the monitor's rule (`rule`), then the paper's fixed threshold on each
    criterion decisions has a column of (`paper: upper >= 0.5`...; the one the rule itself is,
    when the rule is that fixed threshold, is not repeated): the columns SUMMARY_NAMES
    (monitors/rule/decisions.py says what each holds), one summary_row each."""
    unsafe = decisions["unsafe"].to_numpy(bool)
    lengths = decisions["length"].to_numpy(np.int64)
    decided = [("rule", "alarm")]
    twin = paper_twin(rule, threshold)
    for criterion in CRITERIA:
        if f"alarm_{criterion}" in decisions.columns and criterion != twin:
            decided.append((paper_rule_name(criterion, threshold), f"alarm_{criterion}"))
    rows = []
    for name, column in decided:
        first = decisions[column].astype("Int64").fillna(-1).to_numpy(np.int64)
        rows.append({"criterion": name, **summary_row(first, lengths, unsafe)})
    return pd.DataFrame(rows, columns=list(SUMMARY_NAMES))
