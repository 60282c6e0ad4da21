"""Choosing the abstraction level by calibrated early warning, not by whole-episode F1.

Hold-out F1 over whole episodes cannot see what the monitor does early in an episode (it ties at
1.000 across levels on some agents, or prefers a level whose every prefix alarms). Here each
level is fitted on the fit part of the training split and calibrated to the false-alarm budget
on the calibration part (SafetyMonitor.fit, or BoostedMonitor.fit with the hybrid's model
alone); its score is what that rule does on the unsafe calibration episodes, which set nothing
in it: recall at the budget first, then the mean share of the episode left at the alarm
(within one percentage point counts as a tie), then the coarser level. The test set is never
looked at.

Levels are steered by vocabulary size (geometric from 100 to 100,000 abstract states, capped at
the number of distinct Q-vectors), widened by factors of 3 while the best level sits at an edge
of the range and beats the level next to it (a tie says the level does not matter there), then
refined by geometric midpoints around the best. The levels of the coarse and the fine stage
run as tasks of the open backend (smarla_logs.backends), with the same results.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from ..abstraction import level_for_state_count
from ..backends import current
from ..calibration import DEFAULT_FALSE_ALARM_RATE
from ..corpus import Corpus
from ..errors import MonitorError
from ..hybrid import BoostedMonitor
from ..monitor import SafetyMonitor
from ..step_features import HYBRID

SMARLA = "smarla"
MODELS = (SMARLA, HYBRID)

MIN_STATES, MAX_STATES, COARSE_POINTS = 100, 100_000, 7
WIDEN_FACTOR, MAX_WIDENINGS = 3, 3
LEAD_TOLERANCE_PCT = 1.0


@dataclass
class WarningTrial:
    d: float
    n_states: int
    recall: float  # unsafe calibration episodes caught by the calibrated rule
    remaining_pct: float  # mean % of a caught episode left at its alarm (0 when none caught)
    threshold: float | None  # the calibrated threshold (None: never alarms)
    holdout_macro_f1: float  # the paper's score, for comparison (NaN for the hybrid)
    stage: str  # "coarse", "widened" or "fine"


@dataclass
class WarningLevelSearch:
    chosen_d: float
    false_alarm_rate: float
    trials: list[WarningTrial] = field(default_factory=list)
    at_edge: bool = False  # the chosen level is the coarsest or finest one tried

    @property
    def chosen(self) -> WarningTrial:
        return next(t for t in self.trials if t.d == self.chosen_d)

    def to_dict(self) -> dict:
        return {
            "method": "calibrated",
            "chosen_d": self.chosen_d,
            "false_alarm_rate": self.false_alarm_rate,
            "at_edge": self.at_edge,
            "trials": [asdict(t) for t in self.trials],
        }


def fit_calibrated(
    corpus: Corpus,
    d: float,
    model: str = SMARLA,
    features: str = "presence",
    n_trees: int = 100,
    seed: int = 0,
    false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
    train_on: str = "episodes",
    choose: bool = True,
):
    """A monitor of either model, fitted and calibrated on the same split (choose: see
    BoostedMonitor.fit)."""
    if model == SMARLA:
        return SafetyMonitor.fit(
            corpus,
            d,
            features,
            n_trees=n_trees,
            seed=seed,
            train_on=train_on,
            false_alarm_rate=false_alarm_rate,
        )
    if model == HYBRID:
        return BoostedMonitor.fit(
            corpus, d, HYBRID, seed=seed, false_alarm_rate=false_alarm_rate, choose=choose
        )
    raise MonitorError(f"model must be one of {MODELS}, got {model!r}")


def score_level(
    corpus: Corpus,
    d: float,
    features: str,
    n_trees: int,
    seed: int,
    rate: float,
    train_on: str,
    stage: str,
    model: str = SMARLA,
) -> WarningTrial:
    monitor = fit_calibrated(
        corpus, d, model, features, n_trees, seed, rate, train_on, choose=False
    )
    rule = monitor.rule
    f1 = monitor.info.holdout_report.get("macro avg", {}).get("f1-score", float("nan"))
    return WarningTrial(
        float(d),
        monitor.n_states,
        float(rule.calibration_recall or 0.0),
        float(rule.calibration_remaining_pct or 0.0),
        rule.to_dict()["threshold"],
        float(f1),
        stage,
    )


def _score_task(corpus: Corpus, level: tuple) -> WarningTrial:
    d, stage, (features, n_trees, seed, rate, train_on, model) = level
    return score_level(corpus, d, features, n_trees, seed, rate, train_on, stage, model)


def best_trial(trials: list[WarningTrial]) -> WarningTrial:
    """Recall first, then lead time (ties within LEAD_TOLERANCE_PCT), then the coarser level."""
    top_recall = max(t.recall for t in trials)
    recalled = [t for t in trials if t.recall == top_recall]
    top_lead = max(t.remaining_pct for t in recalled)
    early = [t for t in recalled if t.remaining_pct >= top_lead - LEAD_TOLERANCE_PCT]
    return min(early, key=lambda t: t.n_states)


def search_warning_levels(
    corpus: Corpus,
    features: str = "presence",
    n_trees: int = 100,
    seed: int = 0,
    false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
    train_on: str = "episodes",
    on_trial: Callable[[WarningTrial], None] | None = None,
    model: str = SMARLA,
) -> WarningLevelSearch:
    report = on_trial or (lambda trial: None)
    distinct = len(np.unique(corpus.q_values, axis=0))
    ceiling = max(2, distinct)
    tried: dict[int, WarningTrial] = {}  # by target vocabulary size

    options = (features, n_trees, seed, false_alarm_rate, train_on, model)

    def trials_at(targets: list[int], stage: str) -> None:
        """The levels of one stage, independent of each other: one backend task each."""
        todo = [target for target in dict.fromkeys(targets) if target not in tried]
        levels = [(level_for_state_count(corpus.q_values, t), stage, options) for t in todo]
        trials = current().map(_score_task, levels, shared=corpus)
        for target, trial in zip(todo, trials, strict=True):
            tried[target] = trial
            report(trial)

    def trial_at(target: int, stage: str) -> WarningTrial:
        trials_at([target], stage)
        return tried[target]

    top = min(MAX_STATES, ceiling)
    coarse = np.unique(np.geomspace(min(MIN_STATES, top), top, COARSE_POINTS).astype(int))
    trials_at([int(target) for target in coarse], "coarse")
    for _ in range(MAX_WIDENINGS):
        best = best_trial(list(tried.values()))
        targets = sorted(tried)
        best_target = next(k for k in targets if tried[k] is best)
        if len(targets) < 2:
            break
        if best_target == targets[-1] and targets[-1] < ceiling:
            if _tied(best, tried[targets[-2]]):
                break
            trial_at(min(ceiling, targets[-1] * WIDEN_FACTOR), "widened")
        elif best_target == targets[0] and targets[0] > 2:
            if _tied(best, tried[targets[1]]):
                break
            trial_at(max(2, targets[0] // WIDEN_FACTOR), "widened")
        else:
            break
    targets = sorted(tried)
    best = best_trial(list(tried.values()))
    position = next(i for i, k in enumerate(targets) if tried[k] is best)
    middles = [
        int(round(np.sqrt(targets[position] * targets[neighbour])))
        for neighbour in (position - 1, position + 1)
        if 0 <= neighbour < len(targets)
    ]
    trials_at(middles, "fine")
    trials = sorted(tried.values(), key=lambda t: t.n_states)
    best = best_trial(trials)
    # At an edge, and better than the next level inward: a level beyond might be better still.
    # (Tied with it, as when no level matters, nothing points outward.)
    at_edge = False
    for edge, inward in ((0, 1), (-1, -2)):
        if best is trials[edge] and len(trials) > 1:
            at_edge = not _tied(best, trials[inward])
    return WarningLevelSearch(best.d, false_alarm_rate, trials, at_edge)


def _tied(a: WarningTrial, b: WarningTrial) -> bool:
    return a.recall == b.recall and abs(a.remaining_pct - b.remaining_pct) <= LEAD_TOLERANCE_PCT
