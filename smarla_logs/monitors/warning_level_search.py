"""Choosing the abstraction level by calibrated early warning, not by whole-episode F1.

Hold-out F1 over whole episodes cannot see what the monitor does early in an episode (it ties at
1.000 across levels on some agents, or prefers a level whose every prefix alarms). Here each
level is fitted on the fit part of the training split and calibrated to the false-alarm budget
on the calibration part (the hybrid: its model alone, no design choice); its score is what
that rule does on the unsafe calibration episodes, which set nothing in it: recall at the
budget first, then the mean share of the episode left at the alarm (within one percentage
point counts as a tie), then the coarser level. The test set is never looked at. A model with a
`level_probe` (the hybrid) judges each level by its probe, a cheaper fit on the same split,
and fits the chosen level's monitor alone in full (the probe's `monitor_at`).

Levels are steered by vocabulary size (geometric from 100 to 100,000 abstract states, capped at
the number of distinct Q-vectors). The coarsest, the middle and the finest of those are tried
first, the others only where those three do not all tie (a tie says the level does not matter:
the coarsest is chosen, as it would be among ties); the range is widened by factors of 3 while
the best level sits at an edge of it and beats the level next to it, then refined by geometric
midpoints between the best and each neighbour it does not tie with. The levels of each stage
run as tasks of the open backend (smarla_logs.io.backends), with the same results.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ..base.callbacks import ignore
from ..base.errors import SettingsError
from ..corpus import Corpus
from ..io.backends import current
from .abstraction import coarse_state_counts, distinct_rows, level_for_state_count
from .holdout import holdout_f1
from .interface import Monitor, Progress, fit_at_level
from .registry import PAPER_MODEL, model_class, registered
from .settings import Params

WIDEN_FACTOR, MAX_WIDENINGS = 3, 3
SCREEN_POINTS = 3  # the coarse levels tried before the others (screen_state_counts)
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
    monitor: Monitor | None = field(default=None, repr=False)  # the chosen level's, fitted

    @property
    def chosen(self) -> WarningTrial:
        return next(t for t in self.trials if t.d == self.chosen_d)

    def to_dict(self) -> dict:
        rate, at_edge = self.false_alarm_rate, self.at_edge
        return search_record("calibrated", self, false_alarm_rate=rate, at_edge=at_edge)


def search_record(method: str, search, **fields) -> dict:
    """A level search (either method's) as its JSON outputs give it: the method, the chosen
    level, the method's own `fields`, then every trial."""
    trials = [asdict(t) for t in search.trials]
    return {"method": method, "chosen_d": search.chosen_d, **fields, "trials": trials}


def rule_trial(rule, d: float, *, n_states: int, f1: float, stage: str) -> WarningTrial:
    """What a calibrated rule does on its calibration episodes (at level d, over n_states
    abstract states), as a trial."""
    return WarningTrial(
        float(d),
        n_states,
        float(rule.calibration_recall or 0.0),
        float(rule.calibration_remaining_pct or 0.0),
        rule.to_dict()["threshold"],
        float(f1),
        stage,
    )


def trial_of(monitor: Monitor, d: float, stage: str) -> WarningTrial:
    """What a calibrated monitor's rule does on its calibration episodes, as a trial."""
    f1 = holdout_f1(monitor.info.holdout_report, missing=float("nan"))
    return rule_trial(monitor.rule, d, n_states=monitor.n_states, f1=f1, stage=stage)


def score_level(corpus: Corpus, params: Params, stage: str) -> tuple[WarningTrial, Monitor]:
    """(the trial at level params.d, its fitted monitor): the model alone, no design choice."""
    if getattr(params, "chooses", False):  # a model that would choose its design: not here
        params = replace(params, choose=False)
    monitor = fit_at_level(corpus, params)
    return trial_of(monitor, params.d, stage), monitor


def _score_task(corpus: Corpus, level: tuple[Params, str]):
    params, stage = level
    return score_level(corpus, params, stage)


def check_calibrated(params: Params) -> None:
    if params.false_alarm_rate is None or params.holdout <= 0:
        raise SettingsError(
            "choosing a level by early warning needs a false-alarm rate and calibration "
            "episodes (false_alarm_rate and holdout > 0)"
        )


def best_trial(trials: list[WarningTrial]) -> WarningTrial:
    """Recall first, then lead time (ties within LEAD_TOLERANCE_PCT), then the coarser level."""
    top_recall = max(t.recall for t in trials)
    recalled = [t for t in trials if t.recall == top_recall]
    top_lead = max(t.remaining_pct for t in recalled)
    early = [t for t in recalled if t.remaining_pct >= top_lead - LEAD_TOLERANCE_PCT]
    return min(early, key=lambda t: t.n_states)


def search_warning_levels(
    corpus: Corpus,
    params: Params | None = None,
    *,
    on_trial: Callable[[WarningTrial], None] | None = None,
    known: dict[int, Monitor] | None = None,
    on_progress: Progress | None = None,
) -> WarningLevelSearch:
    """The level of the model `params` are for (default: the paper model's defaults; their d is not
    read). `known`: monitors already fitted at the levels of some vocabulary sizes (by the
    size the level was found for, level_for_state_count): those levels are not bisected
    again, and their monitors are the trials (or, for a model with a `level_probe`, the
    monitor handed back where that level is chosen)."""
    params = params if params is not None else registered(PAPER_MODEL).Params()
    check_calibrated(params)
    report = on_trial or ignore
    progress = on_progress or ignore
    distinct = distinct_rows(corpus.q_values)
    ceiling = max(2, distinct)
    tried: dict[int, WarningTrial] = {}  # by target vocabulary size
    monitors: dict[float, object] = {}  # by d
    known = dict(known or {})
    probe = model_class(params.model).level_probe(corpus, params)  # None: whole fits
    coarse = coarse_state_counts(distinct)
    screen = screen_state_counts(coarse)
    expected = [len(screen) + 2]  # levels in all, as far as is known: coarse, then two fine

    def record(target: int, trial: WarningTrial, monitor) -> None:
        tried[target] = trial
        monitors[trial.d] = monitor
        report(trial)
        doing = f"{trial.stage} levels, last d={trial.d:.4g} ({trial.n_states} states)"
        progress("level", len(tried), max(expected[0], len(tried)), doing)

    def level_of(target: int) -> float:
        return (
            known[target].info.d
            if target in known
            else level_for_state_count(corpus.q_values, target)
        )

    def trials_at(targets: list[int], stage: str) -> None:
        """The levels of one stage, independent of each other: one backend task each."""
        todo = [target for target in dict.fromkeys(targets) if target not in tried]
        levels = {t: level_of(t) for t in todo}
        for target in [t for t in todo if t in known and probe is None]:
            monitor = known.pop(target)
            record(target, trial_of(monitor, levels[target], stage), monitor)
            todo.remove(target)
        progress("level", len(tried), expected[0], f"{stage} levels")
        finished = [len(tried)]

        def one_more(_result) -> None:  # results may arrive in any order: only count them
            finished[0] += 1
            progress("level", finished[0], expected[0], f"{stage} levels")

        if probe is None:
            tasks = [(replace(params, d=levels[t]), stage) for t in todo]
            results = current().map(_score_task, tasks, on_result=one_more, shared=corpus)
        else:  # a probe's trial, no monitor: the chosen level's is fitted at the end
            tasks = [(levels[t], stage) for t in todo]
            trials = current().map(_probe_task, tasks, on_result=one_more, shared=probe)
            results = [(trial, known.get(t)) for t, trial in zip(todo, trials, strict=True)]
        for target, (trial, monitor) in zip(todo, results, strict=True):
            record(target, trial, monitor)

    def trial_at(target: int, stage: str) -> WarningTrial:
        expected[0] += 1
        trials_at([target], stage)
        return tried[target]

    trials_at(screen, "coarse")
    if not _all_tied([tried[target] for target in screen]):  # the level matters: all of them
        expected[0] += len(coarse) - len(screen)
        trials_at(coarse, "coarse")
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
    middles = [  # between the best and a neighbour it ties with, the level does not matter
        int(round(np.sqrt(targets[position] * targets[neighbour])))
        for neighbour in (position - 1, position + 1)
        if 0 <= neighbour < len(targets) and not _tied(best, tried[targets[neighbour]])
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
    doing = f"chosen: d={best.d:.4g} ({best.n_states} states)"
    progress("level", len(tried), len(tried), doing)  # the levels tried, whatever was expected
    monitor = monitors[best.d]
    if monitor is None:  # judged by a probe: the chosen level's monitor, fitted once
        monitor = probe.monitor_at(best.d)
    rate = params.false_alarm_rate
    return WarningLevelSearch(best.d, rate, trials, at_edge, monitor)


def _probe_task(probe, level: tuple[float, str]) -> WarningTrial:
    return probe.trial(*level)


def screen_state_counts(coarse: list[int]) -> list[int]:
    """The coarse sizes tried first: the coarsest, the middle (the provisional level's, where
    a design is judged) and the finest; where they tie, the others are not tried."""
    if len(coarse) <= SCREEN_POINTS:
        return list(coarse)
    return [coarse[0], coarse[len(coarse) // 2], coarse[-1]]


def _all_tied(trials: list[WarningTrial]) -> bool:
    """Whether every one of `trials` ties with the best of them (the level does not matter)."""
    best = best_trial(trials)
    return all(_tied(best, trial) for trial in trials)


def _tied(a: WarningTrial, b: WarningTrial) -> bool:
    return a.recall == b.recall and abs(a.remaining_pct - b.remaining_pct) <= LEAD_TOLERANCE_PCT
