"""Abstraction-level selection (RQ4), steered by the number of abstract states.

Q-value ranges differ a lot between agents (one shipped agent's Q lies in [-45, -1], the
paper's spans far wider), so a fixed d means little; a vocabulary size does.

Step 1: coarse-to-fine over d. Coarse: the levels giving geometrically spaced vocabulary sizes
from a few hundred to ~100,000 abstract states; fine: geometric midpoints around the best. Each
level is scored by macro F1 on the 70/30 hold-out split. The "best range" is every level within
`tolerance` of the best F1.
Step 2: within the best range, the level whose per-step macro F1 curve (upper bound, in
operation on the test episodes) reaches its plateau earliest.

This is the paper's procedure, which `smarla reproduce` and `select-level --method paper` run;
`smarla train` and `select-level` choose by calibrated early warning (warning_level_search.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..base.callbacks import ignore
from ..corpus import Corpus
from .abstraction import level_for_state_count
from .curves import per_step_curves, plateau_step
from .holdout import holdout_f1
from .registry import PAPER_MODEL, registered
from .settings import Params
from .warning_level_search import search_record


@dataclass
class LevelTrial:
    d: float
    n_states: int
    holdout_macro_f1: float
    stage: str  # "coarse" or "fine"
    plateau_t: int | None = None  # step 2 only
    final_macro_f1: float | None = None


@dataclass
class LevelSearch:
    chosen_d: float
    trials: list[LevelTrial] = field(default_factory=list)
    best_range: list[float] = field(default_factory=list)
    operation_set: str = ""

    def to_dict(self) -> dict:
        best_range, operation_set = self.best_range, self.operation_set
        return search_record("paper", self, best_range=best_range, operation_set=operation_set)


def _score(train: Corpus, params: Params, stage: str) -> LevelTrial:
    monitor = _paper_model().fit(train, params, refit=False, false_alarm_rate=None)
    f1 = holdout_f1(monitor.info.holdout_report, missing=0.0)
    return LevelTrial(float(params.d), monitor.n_states, float(f1), stage)


def search_levels(
    train: Corpus,
    test: Corpus | None = None,
    params: Params | None = None,
    *,
    min_states: int = 300,
    max_states: int = 100_000,
    coarse_points: int = 7,
    tolerance: float = 0.01,
    on_trial: Callable[[LevelTrial], None] | None = None,
) -> LevelSearch:
    """The paper's level search for SMARLA with `params` (their d is not read)."""
    params = params if params is not None else _paper_model().Params()
    report = on_trial or ignore
    distinct = len(np.unique(train.q_values, axis=0))
    max_states = min(max_states, distinct)
    targets = np.unique(
        np.geomspace(min(min_states, max_states), max_states, coarse_points).astype(int)
    )
    trials = []
    for target in targets:
        level = replace(params, d=level_for_state_count(train.q_values, int(target)))
        trials.append(_score(train, level, "coarse"))
        report(trials[-1])
    # Fine: geometric midpoints between the best coarse level and its neighbours.
    ordered = sorted(trials, key=lambda t: t.d)
    best = max(range(len(ordered)), key=lambda i: ordered[i].holdout_macro_f1)
    for neighbour in (best - 1, best + 1):
        if 0 <= neighbour < len(ordered):
            d = float(np.sqrt(ordered[best].d * ordered[neighbour].d))
            trials.append(_score(train, replace(params, d=d), "fine"))
            report(trials[-1])
    top = max(t.holdout_macro_f1 for t in trials)
    in_range = sorted(
        (t for t in trials if t.holdout_macro_f1 >= top - tolerance), key=lambda t: t.d
    )
    # Step 2, in operation: the test corpus, or else the hold-out episodes.
    operation = test
    label = "test corpus"
    if operation is None:
        probe = _paper_model().fit(
            train, params, d=in_range[0].d, refit=False, false_alarm_rate=None
        )
        operation = train.subset(probe.info.holdout_report.test_episodes)
        label = "hold-out episodes"
    for trial in in_range:
        monitor = _paper_model().fit(train, params, d=trial.d, holdout=0)
        curves = per_step_curves(monitor.risk_curves(operation), operation)
        f1 = curves.loc[curves.criterion == "upper", "f1_macro"].to_numpy()
        trial.plateau_t, trial.final_macro_f1 = plateau_step(f1), float(f1[-1])
        report(trial)
    chosen = min(in_range, key=lambda t: (t.plateau_t, -(t.final_macro_f1 or 0.0)))
    return LevelSearch(chosen.d, trials, [t.d for t in in_range], label)


def _paper_model():
    """The paper's model (registry.PAPER_MODEL): the RQ4 search is of it."""
    return registered(PAPER_MODEL)
