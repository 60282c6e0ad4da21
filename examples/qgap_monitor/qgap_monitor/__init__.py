"""A third monitor model, outside smarla-logs: a logistic regression on each step's Q-gap (max
Q minus the second largest), max Q and step t, trained on every step with its episode's label.

It uses only smarla_logs.monitors' public surface: the Monitor interface, its file record,
risk curves and the rule's bookkeeping. smarla-logs finds it by its `smarla.monitors` entry
point (pyproject.toml), so `smarla train --model qgap` fits it and every other command reads
its files.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from sklearn.linear_model import LogisticRegression

from smarla_logs.base.errors import SettingsError
from smarla_logs.monitors import (
    DEFAULT_FALSE_ALARM_RATE,
    DEFAULT_HOLDOUT,
    DEFAULT_SEED,
    AlarmRule,
    HoldoutReport,
    Monitor,
    MonitorInfo,
    RiskCurves,
    StickyAlarms,
    check_fittable,
)

NAME = "qgap"
FEATURES = ("q_gap", "q_max", "t")
STATISTIC = "probability"  # its rule reads the model's P(unsafe)


@dataclass(frozen=True)
class QGapParams:
    """The fit's settings: the common ones (every model's record has d, seed, holdout,
    false_alarm_rate and confidence) and its own, `c` and `max_iter`, with their help."""

    d: float | None = None  # no abstract states: a level given is refused
    seed: int = DEFAULT_SEED
    holdout: float = DEFAULT_HOLDOUT
    false_alarm_rate: float | None = DEFAULT_FALSE_ALARM_RATE
    confidence: float | None = None
    c: float = field(default=1.0, metadata={"help": "inverse regularisation strength (> 0)"})
    max_iter: int = field(default=200, metadata={"help": "iterations of the solver (>= 1)"})

    model = NAME

    def __post_init__(self) -> None:
        if self.d is not None:
            raise SettingsError("the qgap model reads no abstract states: leave d out", setting="d")
        if isinstance(self.c, bool) or not isinstance(self.c, int | float) or not self.c > 0:
            raise SettingsError(f"c must be a number > 0, got {self.c!r}", setting="c")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int):
            raise SettingsError(f"max_iter must be a whole number, got {self.max_iter!r}")
        if self.max_iter < 1:
            raise SettingsError(f"max_iter must be >= 1, got {self.max_iter}", setting="max_iter")


def step_features(q_values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(steps, 3): the Q-gap, max Q and t of each step."""
    ordered = np.sort(q_values, axis=1)
    gap = ordered[:, -1] - (ordered[:, -2] if q_values.shape[1] > 1 else 0.0)
    return np.column_stack([gap, ordered[:, -1], t]).astype(np.float64)


def _steps(corpus) -> np.ndarray:
    return np.arange(corpus.n_steps) - corpus.offsets[:-1][corpus.step_episode]


class QGapMonitor(Monitor):
    """P(unsafe) of each step from its Q-gap, max Q and t."""

    Params = QGapParams
    label = "Q-gap"
    description = "a logistic regression on the Q-gap, max Q and t (an example plug-in)"
    candidates = (NAME,)
    abstraction = None

    def __init__(self, info, mean, scale, coef, intercept, params=None):
        super().__init__(info, params)
        self.mean, self.scale = mean, scale
        self.coef, self.intercept = coef, float(intercept)

    # -- fitting ------------------------------------------------------------------------
    @classmethod
    def _fit(cls, corpus, params, on_progress):
        check_fittable(corpus, params)
        if params.false_alarm_rate is None or params.holdout == 0:
            monitor, _ = cls.fit_uncalibrated(corpus, params)
            return monitor._fitted_with(params)
        fit_part, calibration = corpus.split(params.holdout, params.seed)
        monitor, statistic = cls.fit_uncalibrated(corpus.subset(fit_part), params)
        monitor._fitted_with(params)
        monitor._calibrated(
            corpus.subset(calibration), statistic, params.false_alarm_rate, params.confidence
        )
        report = HoldoutReport(
            n_train=len(fit_part),
            n_test=len(calibration),
            test_episodes=[int(i) for i in calibration],
        )
        monitor.info = replace(monitor.info, holdout_report=report)
        return monitor

    @classmethod
    def fit_uncalibrated(cls, corpus, params, *, on_progress=None):
        rows = step_features(corpus.q_values, _steps(corpus))
        mean, scale = rows.mean(axis=0), rows.std(axis=0)
        scale[scale == 0] = 1.0
        labels = corpus.unsafe[corpus.step_episode]
        model = LogisticRegression(
            C=params.c, max_iter=params.max_iter, class_weight="balanced"
        ).fit((rows - mean) / scale, labels)
        coef = model.coef_[0]
        weight = np.abs(coef) / max(np.abs(coef).sum(), 1e-12)
        info = MonitorInfo.of(
            corpus,
            d=0.0,  # no level
            features=NAME,
            trees=0,
            seed=params.seed,
            model=NAME,
            alarm_rule=AlarmRule.fixed(0.5, STATISTIC).to_dict(),
            feature_importance={n: float(w) for n, w in zip(FEATURES, weight, strict=True)},
        )
        return cls(info, mean, scale, coef, model.intercept_[0], params), STATISTIC

    def _params_of_file(self):
        rule = self.rule
        return QGapParams(
            seed=self.info.seed,
            false_alarm_rate=rule.false_alarm_rate,
            confidence=rule.confidence,
        )

    @classmethod
    def comparison_candidates(cls, *, d, features, seed, rate):
        return {NAME: QGapParams(seed=seed, false_alarm_rate=rate)}

    # -- scoring ------------------------------------------------------------------------
    def probability(self, rows: np.ndarray) -> np.ndarray:
        z = ((rows - self.mean) / self.scale) @ self.coef + self.intercept
        return 1.0 / (1.0 + np.exp(-z))

    def risk_curves(self, corpus, lag: bool = False) -> RiskCurves:
        if lag:
            raise SettingsError("--lag is the paper's SMARLA replay; this monitor scores 0..t")
        self.check_fits(corpus)
        t = _steps(corpus)
        p = self.probability(step_features(corpus.q_values, t))
        zeros = np.zeros(corpus.n_steps, dtype=np.int64)
        return RiskCurves(corpus.step_episode, t, p, np.zeros_like(p), p.copy(), p.copy(), zeros)

    def online(self, threshold: float | None = None, alarm_on_unseen: bool = False):
        rule = self.rule if threshold is None else AlarmRule.fixed(threshold, STATISTIC)
        return OnlineQGap(self, rule)

    @property
    def n_states(self) -> int:
        return 0

    @property
    def design(self) -> str:
        return "logistic regression on the Q-gap, max Q and t"

    # -- files --------------------------------------------------------------------------
    def _contents(self):
        arrays = {
            "qgap_mean": self.mean,
            "qgap_scale": self.scale,
            "qgap_coef": self.coef,
            "qgap_intercept": np.array([self.intercept]),
        }
        return len(FEATURES), {}, arrays

    @classmethod
    def check_shapes(cls, header, shapes):
        for name in ("qgap_mean", "qgap_scale", "qgap_coef"):
            if shapes.get(name) != (len(FEATURES),):
                raise ValueError(f"{name} must hold {len(FEATURES)} values")
        if shapes.get("qgap_intercept") != (1,):
            raise ValueError("qgap_intercept must hold one value")

    @classmethod
    def from_file(cls, header, arrays):
        info = MonitorInfo(**header["info"])
        AlarmRule.from_dict(info.alarm_rule).check_reads((STATISTIC,), (STATISTIC,))
        values = [np.asarray(arrays[n], dtype=np.float64) for n in ("qgap_mean", "qgap_scale")]
        if not all(np.isfinite(v).all() for v in values) or (values[1] <= 0).any():
            raise ValueError("the feature scaling is not finite and positive")
        coef = np.asarray(arrays["qgap_coef"], dtype=np.float64)
        return cls(info, *values, coef, arrays["qgap_intercept"][0])


class OnlineQGap:
    """Step by step: the step's features, the same P as replay, the rule's sticky alarms."""

    def __init__(self, monitor: QGapMonitor, rule: AlarmRule):
        self.monitor, self.rule = monitor, rule
        self.start_episode()

    def start_episode(self) -> None:
        self._t = 0
        self._alarms = StickyAlarms(self.rule, alarm_on_unseen=False)

    def step(self, q_values: np.ndarray):
        row = step_features(np.asarray(q_values, dtype=np.float64)[None, :], np.array([self._t]))
        p = float(self.monitor.probability(row)[0])
        self._t += 1
        return self._alarms.risk(p, 0.0, p, p, unseen=0)
