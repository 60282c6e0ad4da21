"""Choosing the abstraction level d when the user gives none.

Q-value ranges differ a lot between agents (Mountain-Car Q in [-45, -1] here against the
paper's far wider range), so a fixed d means little. We steer by the size of the vocabulary:
for each target count of abstract states, find the d that gives it, fit a monitor and score
its hold-out macro F1; keep the best (ties: the finer level, which tends to alarm earlier).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .abstraction import level_for_state_count
from .corpus import Corpus
from .monitor import SafetyMonitor

DEFAULT_STATE_TARGETS = (100, 300, 1000, 3000)


@dataclass(frozen=True)
class LevelTrial:
    target_states: int
    d: float
    n_states: int
    holdout_macro_f1: float


def choose_level(corpus: Corpus, features: str, targets=DEFAULT_STATE_TARGETS, n_trees: int = 100,
                 seed: int = 0, on_trial: Callable[[LevelTrial], None] | None = None,
                 train_on: str = "episodes") -> tuple[float, list[LevelTrial]]:
    trials = []
    for target in targets:
        d = level_for_state_count(corpus.q_values, target)
        monitor = SafetyMonitor.fit(corpus, d, features, n_trees=n_trees, seed=seed, refit=False,
                                    train_on=train_on)
        f1 = monitor.info.holdout_report.get("macro avg", {}).get("f1-score", 0.0)
        trial = LevelTrial(target, d, monitor.abstraction.n_states, float(f1))
        trials.append(trial)
        if on_trial:
            on_trial(trial)
    best = max(trials, key=lambda trial: (round(trial.holdout_macro_f1, 6), trial.n_states))
    return best.d, trials
