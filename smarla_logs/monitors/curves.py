"""Per-step classification curves (RQ1, RQ2, RQ4 in operation).

For every t from 0 to the longest episode, every episode is classified by value(t) >= T, where an
episode that already ended keeps its last value (carry-forward). Not sticky: value(t) is
re-thresholded at every t. Metrics follow sklearn.metrics with zero_division=0.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..corpus import Corpus
from .scores import CRITERIA, RiskCurves


def carried_values(values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(episodes, longest) matrix: value of each episode at each t, its last value after it ends."""
    lengths = np.diff(offsets)
    t = np.arange(lengths.max())
    index = offsets[:-1, None] + np.minimum(t[None, :], lengths[:, None] - 1)
    return values[index]


def classification_metrics(predicted: np.ndarray, labels: np.ndarray) -> dict[str, np.ndarray]:
    """Column-wise metrics: predicted is (episodes, times) bool, labels (episodes,) bool.
    Returns per time: accuracy, weighted precision/recall/F1 and macro F1 (binary classes)."""
    labels = labels.astype(bool)[:, None]
    tp = (predicted & labels).sum(axis=0).astype(float)
    fp = (predicted & ~labels).sum(axis=0).astype(float)
    fn = (~predicted & labels).sum(axis=0).astype(float)
    tn = (~predicted & ~labels).sum(axis=0).astype(float)
    n = tp + fp + fn + tn
    # Class "unsafe" (positive) and class "safe" (negative: its TP is our TN).
    per_class = []
    for c_tp, c_fp, c_fn in ((tp, fp, fn), (tn, fn, fp)):
        precision = np.divide(c_tp, c_tp + c_fp, out=np.zeros_like(c_tp), where=c_tp + c_fp > 0)
        recall = np.divide(c_tp, c_tp + c_fn, out=np.zeros_like(c_tp), where=c_tp + c_fn > 0)
        f1 = np.divide(
            2 * precision * recall,
            precision + recall,
            out=np.zeros_like(c_tp),
            where=precision + recall > 0,
        )
        support = c_tp + c_fn
        per_class.append((precision, recall, f1, support))
    (p1, r1, f1_1, s1), (p0, r0, f1_0, s0) = per_class
    weights = (s1 / n, s0 / n)
    return {
        "accuracy": (tp + tn) / n,
        "precision_weighted": weights[0] * p1 + weights[1] * p0,
        "recall_weighted": weights[0] * r1 + weights[1] * r0,
        "f1_weighted": weights[0] * f1_1 + weights[1] * f1_0,
        "f1_macro": (f1_1 + f1_0) / 2,
    }


def per_step_curves(curves: RiskCurves, corpus: Corpus, threshold: float = 0.5) -> pd.DataFrame:
    """Long table: criterion, t, accuracy, precision_weighted, recall_weighted, f1_weighted,
    f1_macro."""
    frames = []
    for criterion in CRITERIA:
        carried = carried_values(curves.value(criterion), corpus.offsets)
        metrics = classification_metrics(carried >= threshold, corpus.unsafe)
        frame = pd.DataFrame({"criterion": criterion, "t": np.arange(carried.shape[1]), **metrics})
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def per_step_rule_curve(curves: RiskCurves, corpus: Corpus, rule) -> pd.DataFrame:
    """per_step_curves' table for the monitor's own rule (criterion "rule"): every episode
    classified at each t by whether the rule fires on its statistic there (carry-forward)."""
    carried = carried_values(curves.value(rule.statistic), corpus.offsets)
    metrics = classification_metrics(rule.fires(carried), corpus.unsafe)
    return pd.DataFrame({"criterion": "rule", "t": np.arange(carried.shape[1]), **metrics})


def plateau_step(f1: np.ndarray, tolerance: float = 0.01) -> int:
    """First t from which the curve stays within `tolerance` of its final value."""
    final = f1[-1]
    outside = np.flatnonzero(np.abs(f1 - final) > tolerance)
    return int(outside[-1] + 1) if len(outside) else 0


def first_step_above(f1: np.ndarray, level: float) -> int | None:
    """First t from which the curve stays at or above `level` (None if it never does)."""
    below = np.flatnonzero(f1 < level)
    if len(below) == 0:
        return 0
    return int(below[-1] + 1) if below[-1] + 1 < len(f1) else None
