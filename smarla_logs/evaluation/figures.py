"""The data behind every figure of a rule, built once: the PNG plots (plots.py) and the HTML
report draw from it, and tests read it to check that what is drawn is what the rule decides.

Each figure draws the statistic the monitor's rule reads against the rule's own threshold; the
paper's fixed-threshold criteria are added only for SMARLA's monitors, and a line equal to one
already drawn is merged into it (its label names both), never drawn over it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
from sklearn.metrics import roc_auc_score

from ..corpus import Corpus
from ..monitors import AlarmRule, RiskCurves, decision_row, first_flagged
from ..scoring import paper_rule_name
from .decisions import THRESHOLDS

SWEEP_POINTS = 24  # thresholds tried along the rule's statistic in thresholds.png
AUC_STEPS = 40  # steps at which the per-step ROC AUC is measured


@dataclass
class Line:
    label: str
    x: np.ndarray
    y: np.ndarray


@dataclass
class EpisodePanel:
    """One episode's curve of the rule's statistic, its threshold, and its first alarm."""

    role: str
    episode_id: int
    t: np.ndarray
    statistic: str  # what the rule reads
    values: np.ndarray  # that statistic at each step
    threshold: float | None  # None: the rule never alarms (no finite threshold)
    alarm_step: int | None  # the rule's first alarm (sticky decision), None if it never fires
    band: tuple[np.ndarray, np.ndarray] | None = None  # SMARLA's [Low, Up]
    others: list[Line] = field(default_factory=list)  # P(t) beside a bound

    @property
    def alarm_value(self) -> float | None:
        return None if self.alarm_step is None else float(self.values[self.alarm_step])


@dataclass
class Figures:
    risk_examples: list[EpisodePanel]
    f1_curves: list[Line]
    auc_by_step: Line  # x step, y ROC AUC of the running maximum of the rule's statistic
    thresholds_left: list[Line]  # x threshold, y avg % of the episode left after a TP alarm
    thresholds_fp: list[Line]  # x threshold, y false positives
    rule_point: tuple[float, float, int] | None  # (threshold, % left, FP) of the rule itself
    statistic: str


def statistic_label(rule: AlarmRule) -> str:
    return f"{rule.statistic} (the rule's statistic)"


def episode_panel(
    curves: RiskCurves,
    corpus: Corpus,
    episode: int,
    rule: AlarmRule,
    *,
    role: str = "",
    bounds: bool = False,
) -> EpisodePanel:
    part = corpus.episode_slice(episode)
    values = curves.value(rule.statistic)[part]
    fired = np.flatnonzero(rule.fires(values))
    panel = EpisodePanel(
        role=role,
        episode_id=int(corpus.episode_id[episode]),
        t=curves.t[part],
        statistic=rule.statistic,
        values=values,
        threshold=float(rule.threshold) if math.isfinite(rule.threshold) else None,
        alarm_step=int(fired[0]) if len(fired) else None,
    )
    if bounds:
        panel.band = (curves.low[part], curves.up[part])
        if rule.statistic != "probability":
            panel.others.append(Line("P(t)", panel.t, curves.p[part]))
    return panel


def merged(lines: list[Line]) -> list[Line]:
    """Lines in order, each equal to an earlier one (same x and y) merged into it."""
    kept: list[Line] = []
    for line in lines:
        twin = next(
            (
                k
                for k in kept
                if np.array_equal(k.x, line.x) and np.allclose(k.y, line.y, equal_nan=True)
            ),
            None,
        )
        if twin is None:
            kept.append(Line(line.label, np.asarray(line.x), np.asarray(line.y)))
        else:
            twin.label += f" = {line.label}"
    return kept


def f1_lines(
    per_step: pd.DataFrame, rule_label: str, threshold: float, twin: str | None
) -> list[Line]:
    """Per-step macro F1 of each decision in per_step_metrics: the rule's, then the paper's
    (`twin`: the paper's criterion the rule itself is)."""
    lines = []
    for criterion, part in per_step.groupby("criterion", sort=False):
        label = rule_label if criterion == "rule" else paper_rule_name(criterion, threshold)
        if criterion == twin:
            label = f"{rule_label} = {label}"
        lines.append(Line(label, part.t.to_numpy(), part.f1_macro.to_numpy()))
    return merged(lines)


def sweep_thresholds(values: np.ndarray, corpus: Corpus, rule: AlarmRule) -> np.ndarray:
    """Thresholds along the statistic's range of episode maxima (and the rule's own)."""
    maxima = np.maximum.reduceat(values, corpus.offsets[:-1])
    grid = np.quantile(maxima, np.linspace(0, 1, SWEEP_POINTS))
    if math.isfinite(rule.threshold):
        grid = np.append(grid, rule.threshold)
    return np.unique(grid)


def rule_sweep(curves: RiskCurves, corpus: Corpus, rule: AlarmRule) -> tuple[Line, Line]:
    """The rule's statistic at other thresholds (the rule's comparison): % left and FP."""
    values = curves.value(rule.statistic)
    grid = sweep_thresholds(values, corpus, rule)
    left, fp = [], []
    for threshold in grid:
        first = first_flagged(replace(rule, threshold=threshold).fires(values), corpus.offsets)
        row = decision_row(first, corpus.lengths, corpus.unsafe)
        left.append(row["remaining_pct_avg"])
        fp.append(row["FP"])
    label = statistic_label(rule)
    return Line(label, grid, np.array(left, float)), Line(label, grid, np.array(fp, float))


def paper_sweep(table: pd.DataFrame) -> tuple[list[Line], list[Line]]:
    """The paper's Table 1 sweep (SMARLA's): per criterion, % left and FP at each T."""
    left, fp = [], []
    for criterion, part in table.groupby("criterion", sort=False):
        label = f"paper: {criterion} >= T"
        x = part.threshold.to_numpy(float)
        left.append(Line(label, x, part.remaining_pct_avg.to_numpy(float)))
        fp.append(Line(label, x, part.FP.to_numpy(float)))
    return left, fp


def running_max(values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    out = np.empty_like(values, dtype=np.float64)
    for start, stop in zip(offsets[:-1], offsets[1:], strict=True):
        out[start:stop] = np.maximum.accumulate(values[start:stop])
    return out


def auc_by_step(running: np.ndarray, corpus: Corpus, steps: np.ndarray) -> np.ndarray:
    """Per step t: ROC AUC of the running-maximum score between the unsafe and the safe
    episodes still running at t (NaN when one class has none)."""
    lengths = corpus.lengths
    out = np.full(len(steps), np.nan)
    for i, t in enumerate(steps):
        alive = np.flatnonzero(lengths > t)
        labels = corpus.unsafe[alive]
        if labels.all() or not labels.any():
            continue
        out[i] = roc_auc_score(labels, running[corpus.offsets[alive] + t])
    return out


def auc_line(curves: RiskCurves, corpus: Corpus, rule: AlarmRule) -> Line:
    """Per step t (up to the 90th percentile of the lengths): how well the running maximum of
    the rule's statistic so far ranks the unsafe episodes still running above the safe ones
    (ROC AUC; 0.5 is chance, NaN while one class has no episode running)."""
    last = max(1, int(np.percentile(corpus.lengths, 90)))
    steps = np.unique(np.linspace(0, last - 1, AUC_STEPS).astype(int))
    running = running_max(curves.value(rule.statistic), corpus.offsets)
    return Line(statistic_label(rule), steps, auc_by_step(running, corpus, steps))


def build_figures(
    *,
    curves: RiskCurves,
    corpus: Corpus,
    rule: AlarmRule,
    picks: dict[str, int],
    per_step: pd.DataFrame,
    paper_table: pd.DataFrame | None,
    rule_row: dict,
    threshold: float,
    bounds: bool,
    twin: str | None = None,
) -> Figures:
    panels = [
        episode_panel(curves, corpus, episode, rule, role=role, bounds=bounds)
        for role, episode in picks.items()
    ]
    rule_label = f"the monitor's rule: {rule.statistic}"
    left, fp = rule_sweep(curves, corpus, rule)
    lefts, fps = [left], [fp]
    if paper_table is not None:
        more_left, more_fp = paper_sweep(paper_table[paper_table.threshold.isin(THRESHOLDS)])
        lefts += more_left
        fps += more_fp
    point = None
    if math.isfinite(rule.threshold):
        point = (float(rule.threshold), rule_row["remaining_pct_avg"], int(rule_row["FP"]))
    return Figures(
        risk_examples=panels,
        f1_curves=f1_lines(per_step, rule_label, threshold, twin),
        auc_by_step=auc_line(curves, corpus, rule),
        thresholds_left=merged(lefts),
        thresholds_fp=merged(fps),
        rule_point=point,
        statistic=rule.statistic,
    )
