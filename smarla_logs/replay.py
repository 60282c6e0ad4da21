"""Replay a corpus through a monitor: per-step risk table and per-episode first alarms."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .corpus import Corpus
from .monitors import CRITERIA, AlarmRule, Monitor, RiskCurves, first_flagged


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


def decision_flags(
    curves: RiskCurves, rule: AlarmRule, threshold: float, alarm_on_unseen: bool
) -> dict[str, np.ndarray]:
    """Column name -> per-step flags: `alarm` (the monitor's rule), `alarm_CRITERION` (fixed T)."""
    flags = {"alarm": rule_flags(curves, rule, alarm_on_unseen)}
    for criterion in CRITERIA:
        flags[f"alarm_{criterion}"] = alarm_flags(curves, criterion, threshold, alarm_on_unseen)
    return flags


def risk_frame(
    curves: RiskCurves,
    corpus: Corpus,
    rule: AlarmRule,
    threshold: float = 0.5,
    alarm_on_unseen: bool = False,
    *,
    flags: dict[str, np.ndarray] | None = None,
) -> pd.DataFrame:
    """One row per step; `alarm` is the monitor's rule, `alarm_CRITERION` the paper's fixed
    threshold T on each criterion (`flags`: decision_flags' result, when known)."""
    frame = pd.DataFrame(
        {
            "episode_id": corpus.episode_id[curves.episode_index],
            "t": curves.t,
            "p": curves.p,
            "sigma": curves.sigma,
            "low": curves.low,
            "up": curves.up,
            "score": curves.value(rule.statistic),
            "unseen": curves.unseen,
            "unsafe": corpus.unsafe[curves.episode_index],
        }
    )
    if flags is None:
        flags = decision_flags(curves, rule, threshold, alarm_on_unseen)
    for name, values in flags.items():
        frame[name] = values
    return frame


def decision_frame(
    curves: RiskCurves,
    corpus: Corpus,
    rule: AlarmRule,
    threshold: float = 0.5,
    alarm_on_unseen: bool = False,
    *,
    flags: dict[str, np.ndarray] | None = None,
) -> pd.DataFrame:
    """One row per episode: the first alarm step (sticky) of the rule and of each criterion
    (`flags`: decision_flags' result, when known)."""
    frame = pd.DataFrame(
        {
            "episode_id": corpus.episode_id,
            "length": corpus.lengths,
            "unsafe": corpus.unsafe,
            "termination": corpus.termination,
            "file": [corpus.files[i] for i in corpus.file_index],
        }
    )
    if flags is None:
        flags = decision_flags(curves, rule, threshold, alarm_on_unseen)
    for name, values in flags.items():
        first = first_alarm_steps(corpus, values)
        frame[name] = pd.array(np.where(first >= 0, first, None), dtype="Int64")
    return frame


def confusion_summary(decisions: pd.DataFrame) -> pd.DataFrame:
    """Per decision (the monitor's rule, then each criterion at the fixed threshold):
    TP/FP/FN/TN, recall, false-positive rate and mean alarm step of TPs."""
    rows = []
    unsafe = decisions["unsafe"].to_numpy(bool)
    for name, column in [("rule", "alarm")] + [(c, f"alarm_{c}") for c in CRITERIA]:
        alarm = decisions[column].notna().to_numpy()
        tp, fp = int((alarm & unsafe).sum()), int((alarm & ~unsafe).sum())
        fn, tn = int((~alarm & unsafe).sum()), int((~alarm & ~unsafe).sum())
        steps = decisions.loc[alarm & unsafe, column].astype(float)
        rows.append(
            {
                "criterion": name,
                "TP": tp,
                "FP": fp,
                "FN": fn,
                "TN": tn,
                "recall": tp / max(1, tp + fn),
                "fp_rate": fp / max(1, fp + tn),
                "mean_alarm_step": float(steps.mean()) if len(steps) else float("nan"),
            }
        )
    return pd.DataFrame(rows)


def replay(
    monitor: Monitor,
    corpus: Corpus,
    threshold: float = 0.5,
    lag: bool = False,
    alarm_on_unseen: bool = False,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    curves = monitor.risk_curves(corpus, lag=lag)
    rule = monitor.rule
    flags = decision_flags(curves, rule, threshold, alarm_on_unseen)  # once for both tables
    return (
        risk_frame(curves, corpus, rule, threshold, alarm_on_unseen, flags=flags),
        decision_frame(curves, corpus, rule, threshold, alarm_on_unseen, flags=flags),
    )
