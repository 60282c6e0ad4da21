"""A third monitor model, outside smarla-logs: a logistic regression on each step's Q-gap (max
Q minus the second largest), max Q and step t, trained on every step with its episode's label.

It is written on smarla_logs.monitors' interface alone (docs/your-own-monitor.md): its settings
record, its fit, its per-step P, its arrays and its online step; the split, the calibration of
the alarm rule, the hold-out report and the file are the interface's, and `check_monitor`
tests that it keeps its side (tests/test_your_own_monitor.py). smarla-logs finds it by its
`smarla.monitors` entry point (pyproject.toml), so `smarla train --model qgap` fits it and
every other command reads its files.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from smarla_logs.monitors import Monitor, Params, Scores, SettingsError, read_arrays, step_t

NAME = "qgap"
FEATURES = ("q_gap", "q_max", "t")
ARRAYS = {"qgap_mean": (3,), "qgap_scale": (3,), "qgap_coef": (3,), "qgap_intercept": (1,)}


@dataclass(frozen=True)
class QGapParams(Params):
    """Its own settings, with the help `smarla train --help` shows (the common ones, seed,
    holdout, false_alarm_rate and confidence, are every model's: Params)."""

    c: float = field(default=1.0, metadata={"help": "inverse regularisation strength, > 0"})
    max_iter: int = field(default=200, metadata={"help": "iterations of the solver, >= 1"})

    model = NAME

    def check(self) -> None:
        if isinstance(self.c, bool) or not isinstance(self.c, int | float) or not self.c > 0:
            raise SettingsError(f"c must be a number > 0, got {self.c!r}", setting="c")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int):
            raise SettingsError(f"max_iter must be a whole number, got {self.max_iter!r}",
                                setting="max_iter")  # fmt: skip
        if self.max_iter < 1:
            raise SettingsError(f"max_iter must be >= 1, got {self.max_iter}", setting="max_iter")


def step_features(q_values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(steps, 3): the Q-gap, max Q and t of each step."""
    ordered = np.sort(q_values, axis=1)
    gap = ordered[:, -1] - (ordered[:, -2] if q_values.shape[1] > 1 else 0.0)
    return np.column_stack([gap, ordered[:, -1], t]).astype(np.float64)


class QGapMonitor(Monitor):
    """P(unsafe) of each step from its Q-gap, max Q and t."""

    Params = QGapParams
    label = "Q-gap"
    description = "a logistic regression on the Q-gap, max Q and t (an example plug-in)"
    candidates = (NAME,)  # its row in `smarla evaluate --train`'s comparison

    def __init__(self, mean, scale, coef, intercept):
        self.mean, self.scale = mean, scale
        self.coef, self.intercept = coef, float(intercept)

    @property
    def design(self) -> str:
        return "logistic regression on the Q-gap, max Q and t"

    def statistic_description(self, statistic: str) -> str:
        return ("P(t), the logistic regression's estimate from step t's Q-gap, max Q and t "
                "that the episode will end unsafe")  # fmt: skip

    # -- the fit: every step, labelled with its episode's label; the rule is the interface's
    @classmethod
    def fit_statistic(cls, corpus, params, *, on_progress=None):
        rows = step_features(corpus.q_values, step_t(corpus))
        mean, scale = rows.mean(axis=0), rows.std(axis=0)
        scale[scale == 0] = 1.0
        labels = corpus.unsafe[corpus.step_episode]
        # scikit-learn imported by the fit, not the module: --help loads the class to describe it
        from sklearn.linear_model import LogisticRegression

        model = LogisticRegression(C=params.c, max_iter=params.max_iter, class_weight="balanced")
        model.fit((rows - mean) / scale, labels)
        return cls(mean, scale, model.coef_[0], model.intercept_[0]), "probability"

    def learned(self) -> dict:
        """Each feature's share of the absolute coefficients (`smarla train` shows them)."""
        weight = np.abs(self.coef) / max(np.abs(self.coef).sum(), 1e-12)
        return {"feature_importance": {n: float(w) for n, w in zip(FEATURES, weight, strict=True)}}

    # -- its numbers: replay's, and step by step the same
    def probability(self, rows: np.ndarray) -> np.ndarray:
        z = ((rows - self.mean) / self.scale) @ self.coef + self.intercept
        return 1.0 / (1.0 + np.exp(-z))

    def scores(self, corpus) -> Scores:
        return Scores(p=self.probability(step_features(corpus.q_values, step_t(corpus))))

    def online_scorer(self, statistic):
        steps = itertools.count()  # this episode's t

        def score(q_values) -> Scores:
            row = step_features(np.asarray(q_values, dtype=np.float64)[None, :], [next(steps)])
            return Scores(p=float(self.probability(row)[0]))

        return score

    # -- its file: plain arrays, checked when read back
    def arrays(self) -> dict[str, np.ndarray]:
        values = (self.mean, self.scale, self.coef, np.array([self.intercept]))
        return dict(zip(ARRAYS, values, strict=True))

    @classmethod
    def from_arrays(cls, arrays, *, info, header):
        mean, scale, coef, intercept = read_arrays(arrays, ARRAYS)
        if (scale <= 0).any():
            raise ValueError("the feature scaling must be positive")
        return cls(mean, scale, coef, intercept[0])
