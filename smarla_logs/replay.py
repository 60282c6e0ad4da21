"""Replay a corpus through a monitor: per-step risk table and per-episode first alarms."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .corpus import Corpus
from .monitor import CRITERIA, RiskCurves, SafetyMonitor


def alarm_flags(
    curves: RiskCurves, criterion: str, threshold: float, alarm_on_unseen: bool = False
) -> np.ndarray:
    flags = curves.value(criterion) >= threshold
    if alarm_on_unseen:
        flags |= curves.unseen > 0
    return flags


def first_alarm_steps(curves: RiskCurves, corpus: Corpus, flags: np.ndarray) -> np.ndarray:
    """Per episode the first step whose flag is set, -1 where none is (sticky decision)."""
    first = np.full(corpus.n_episodes, -1, dtype=np.int64)
    hits = np.flatnonzero(flags)
    if len(hits):
        episodes = curves.episode_index[hits]
        unique, index = np.unique(episodes, return_index=True)  # hits are in step order
        first[unique] = curves.t[hits[index]]
    return first


def pick_examples(
    corpus: Corpus, curves: RiskCurves, threshold: float, missed_unsafe_if_none_caught: bool = True
) -> tuple[list[int], list[str]]:
    """The paper's example episodes (upper criterion): an unsafe one the monitor caught (else,
    if allowed, any unsafe one), a false positive and a quiet safe one, each as available."""
    first = first_alarm_steps(curves, corpus, alarm_flags(curves, "upper", threshold))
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


def risk_frame(
    curves: RiskCurves, corpus: Corpus, threshold: float, alarm_on_unseen: bool = False
) -> pd.DataFrame:
    frame = pd.DataFrame(
        {
            "episode_id": corpus.episode_id[curves.episode_index],
            "t": curves.t,
            "p": curves.p,
            "sigma": curves.sigma,
            "low": curves.low,
            "up": curves.up,
            "unseen": curves.unseen,
            "unsafe": corpus.unsafe[curves.episode_index],
        }
    )
    for criterion in CRITERIA:
        frame[f"alarm_{criterion}"] = alarm_flags(curves, criterion, threshold, alarm_on_unseen)
    return frame


def decision_frame(
    curves: RiskCurves, corpus: Corpus, threshold: float, alarm_on_unseen: bool = False
) -> pd.DataFrame:
    frame = pd.DataFrame(
        {
            "episode_id": corpus.episode_id,
            "length": corpus.lengths,
            "unsafe": corpus.unsafe,
            "termination": corpus.termination,
            "file": [corpus.files[i] for i in corpus.file_index],
        }
    )
    for criterion in CRITERIA:
        first = first_alarm_steps(
            curves, corpus, alarm_flags(curves, criterion, threshold, alarm_on_unseen)
        )
        frame[f"alarm_{criterion}"] = pd.array(np.where(first >= 0, first, None), dtype="Int64")
    return frame


def confusion_summary(decisions: pd.DataFrame) -> pd.DataFrame:
    """Per criterion TP/FP/FN/TN, recall, false-positive rate and mean alarm step of TPs."""
    rows = []
    unsafe = decisions["unsafe"].to_numpy(bool)
    for criterion in CRITERIA:
        alarm = decisions[f"alarm_{criterion}"].notna().to_numpy()
        tp, fp = int((alarm & unsafe).sum()), int((alarm & ~unsafe).sum())
        fn, tn = int((~alarm & unsafe).sum()), int((~alarm & ~unsafe).sum())
        steps = decisions.loc[alarm & unsafe, f"alarm_{criterion}"].astype(float)
        rows.append(
            {
                "criterion": criterion,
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
    monitor: SafetyMonitor,
    corpus: Corpus,
    threshold: float = 0.5,
    lag: bool = False,
    alarm_on_unseen: bool = False,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    curves = monitor.risk_curves(corpus, lag=lag)
    return (
        risk_frame(curves, corpus, threshold, alarm_on_unseen),
        decision_frame(curves, corpus, threshold, alarm_on_unseen),
    )
