"""Replay a corpus through a monitor: per-step risk table and per-episode first alarms."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..corpus import Corpus
from ..monitors import CRITERIA, AlarmRule, Monitor, RiskCurves, confusion, first_flagged, rates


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


def decision_flags(
    curves: RiskCurves,
    rule: AlarmRule,
    threshold: float,
    alarm_on_unseen: bool,
    *,
    criteria: tuple[str, ...] = CRITERIA,
) -> dict[str, np.ndarray]:
    """Column name -> per-step flags: `alarm` (the monitor's rule), `alarm_CRITERION` (the
    paper's fixed T, for each of `criteria`)."""
    flags = {"alarm": rule_flags(curves, rule, alarm_on_unseen)}
    for criterion in criteria:
        flags[f"alarm_{criterion}"] = alarm_flags(curves, criterion, threshold, alarm_on_unseen)
    return flags


def risk_frame(
    curves: RiskCurves,
    corpus: Corpus,
    rule: AlarmRule,
    *,
    applies: Applies,
    flags: dict[str, np.ndarray],
) -> pd.DataFrame:
    """One row per step; `alarm` is the monitor's rule, `alarm_CRITERION` the paper's fixed
    threshold T on each criterion (SMARLA's); columns that do not apply are left out
    (`flags`: decision_flags' result for applies.criteria)."""
    columns = {
        "episode_id": corpus.episode_id[curves.episode_index],
        "t": curves.t,
        "p": curves.p,
    }
    if applies.bounds:
        columns |= {"sigma": curves.sigma, "low": curves.low, "up": curves.up}
    columns["score"] = curves.value(rule.statistic)
    if applies.unseen:
        columns["unseen"] = curves.unseen
    columns["unsafe"] = corpus.unsafe[curves.episode_index]
    frame = pd.DataFrame(columns)
    for name, values in flags.items():
        frame[name] = values
    return frame


def decision_frame(corpus: Corpus, flags: dict[str, np.ndarray]) -> pd.DataFrame:
    """One row per episode: the first alarm step (sticky) of each of `flags` (decision_flags'
    result: the rule and each criterion)."""
    frame = pd.DataFrame(
        {
            "episode_id": corpus.episode_id,
            "length": corpus.lengths,
            "unsafe": corpus.unsafe,
            "termination": corpus.termination,
            "file": [corpus.files[i] for i in corpus.file_index],
        }
    )
    for name, values in flags.items():
        first = first_alarm_steps(corpus, values)
        frame[name] = pd.array(np.where(first >= 0, first, None), dtype="Int64")
    return frame


def confusion_summary(
    decisions: pd.DataFrame, threshold: float = 0.5, *, rule: AlarmRule | None = None
) -> pd.DataFrame:
    """Per decision: the monitor's rule (`rule`), then the paper's fixed threshold on each
    criterion decisions has a column of (`paper: upper >= 0.5`...; the one the rule itself is,
    when the rule is that fixed threshold, is not repeated): TP/FP/FN/TN, recall,
    false-positive rate, mean alarm step of TPs beside their mean length, their mean steps left
    and share of the episode left at the alarm, and the alarms at t=0 (TP or FP)."""
    rows = []
    unsafe = decisions["unsafe"].to_numpy(bool)
    decided = [("rule", "alarm")]
    twin = paper_twin(rule, threshold)
    for criterion in CRITERIA:
        if f"alarm_{criterion}" in decisions.columns and criterion != twin:
            decided.append((paper_rule_name(criterion, threshold), f"alarm_{criterion}"))
    for name, column in decided:
        alarm = decisions[column].notna().to_numpy()
        counts = confusion(alarm, unsafe)
        steps = decisions.loc[alarm & unsafe, column].astype(float)
        lengths = decisions.loc[alarm & unsafe, "length"].astype(float)
        left = lengths - steps - 1  # steps before the end, as the decision table counts them
        rows.append(
            {
                "criterion": name,
                **counts,
                **rates(counts),
                "mean_alarm_step": float(steps.mean()) if len(steps) else float("nan"),
                "caught_mean_length": float(lengths.mean()) if len(lengths) else float("nan"),
                "mean_steps_left": float(left.mean()) if len(left) else float("nan"),
                "episode_left_pct": float((left / lengths).mean() * 100)
                if len(left)
                else float("nan"),
                "alarms_at_t0": int((decisions[column] == 0).sum()),
            }
        )
    return pd.DataFrame(rows)


def replay(
    monitor: Monitor,
    corpus: Corpus,
    threshold: float = 0.5,
    lag: bool = False,
    *,
    alarm_on_unseen: bool = False,
    rule: AlarmRule | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(risk per step, decisions per episode) by `rule` (default: the monitor's own) and, for
    SMARLA, the paper's fixed threshold T on each criterion; the decisions' training_episode
    marks the episodes the monitor was fitted or calibrated on (by content)."""
    from ..monitors import seen_by

    curves = monitor.risk_curves(corpus, lag=lag)
    rule = rule or monitor.rule
    applies = Applies.of(monitor)
    # The flags once for both tables.
    flags = decision_flags(curves, rule, threshold, alarm_on_unseen, criteria=applies.criteria)
    return (
        risk_frame(curves, corpus, rule, applies=applies, flags=flags),
        seen_by(monitor.info, corpus).mark(decision_frame(corpus, flags)),
    )


def unseen_steps(monitor: Monitor, corpus: Corpus, risk: pd.DataFrame, *, lag: bool) -> int:
    """Steps in abstract states the monitor never saw, from replay's risk table (its states
    transformed once): each episode's running count at its last step. Lagged, step t counts
    steps 0..t-1, so only each last step's own state is looked up."""
    if not monitor.has_unseen:
        return 0
    last = corpus.offsets[1:][corpus.lengths > 0] - 1
    unseen = int(risk["unseen"].to_numpy()[last].sum())
    if lag:
        unseen += int(monitor.unseen_states(corpus.q_values[last]).sum())
    return unseen
