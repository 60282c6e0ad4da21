"""The false-alarm promise measured: a rule's false alarms on safe episodes against its budget.

Two questions, two tests:
- against the budget (evaluate, check): the observed share with its exact binomial 95%
  interval (Clopper-Pearson); "consistent" unless the whole interval lies above the budget.
- against its own calibration (check): for a calibrated rule on logs from the calibration's
  source, the rule's true rate over calibration draws is Beta(n + 1 - k, k) (rank k of n safe
  calibration maxima; calibration.py), so the alarms on m new safe episodes follow a
  beta-binomial(m, n + 1 - k, k). Counts outside its central 99% range say the threshold does
  not fit these logs: too many (the budget is broken) or too few (the threshold is stricter
  than these logs need, so alarms come later than they could). 99%, not 95%: a check of logs
  from the calibration's own source then says "does not fit" once in a hundred, not twenty.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from .calibration import FIXED, AlarmRule, threshold_rank

LEVEL = 0.95  # of the false-alarm rate's interval
FIT_LEVEL = 0.99  # of the range of counts a rule's calibration predicts


def clopper_pearson(alarms: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """The exact binomial interval of a share alarms/n (n > 0)."""
    from scipy.stats import beta

    tail = (1 - level) / 2
    low = 0.0 if alarms == 0 else float(beta.ppf(tail, alarms, n - alarms + 1))
    high = 1.0 if alarms == n else float(beta.ppf(1 - tail, alarms + 1, n - alarms))
    return low, high


@dataclass(frozen=True)
class FalseAlarms:
    """A rule's false alarms on `safe` safe episodes, against its budget."""

    alarms: int
    safe: int
    budget: float | None  # None for a fixed rule (it promises none)
    low: float
    high: float

    @property
    def rate(self) -> float:
        return self.alarms / self.safe

    @property
    def consistent(self) -> bool | None:
        """False when the whole interval lies above the budget (None without a budget)."""
        return None if self.budget is None else self.low <= self.budget

    def describe(self, where: str = "safe episodes") -> str:
        text = (
            f"false alarms on {self.safe} {where}: {self.alarms} ({self.rate:.1%}, 95% "
            f"interval {self.low:.1%}-{self.high:.1%})"
        )
        if self.budget is None:
            return text + "; the fixed rule promises no rate"
        verdict = "consistent with" if self.consistent else "above"
        return text + f", {verdict} the {self.budget:.1%} budget"

    def to_dict(self) -> dict:
        return asdict(self) | {"rate": self.rate, "consistent": self.consistent}


def false_alarms(rule: AlarmRule, alarms: int, safe: int) -> FalseAlarms | None:
    """The measured promise of `rule` (None without safe episodes)."""
    if safe <= 0:
        return None
    budget = None if rule.kind == FIXED else rule.false_alarm_rate
    low, high = clopper_pearson(alarms, safe)
    return FalseAlarms(int(alarms), int(safe), budget, low, high)


@dataclass(frozen=True)
class CalibrationFit:
    """Whether the alarms on new safe episodes are what the rule's calibration predicts."""

    alarms: int
    safe: int
    expected_low: int  # the central 99% range of the count, same source as the calibration
    expected_high: int

    @property
    def fits(self) -> bool:
        return self.expected_low <= self.alarms <= self.expected_high

    @property
    def direction(self) -> str:
        if self.fits:
            return "fits"
        return "too many" if self.alarms > self.expected_high else "too few"

    def describe(self) -> str:
        expected = (
            f"its calibration predicts {self.expected_low}-{self.expected_high} of "
            f"{self.safe} ({FIT_LEVEL:.0%})"
        )
        if self.fits:
            return f"{self.alarms} false alarms, as {expected}"
        if self.direction == "too many":
            return f"{self.alarms} false alarms, more than {expected}: the budget is broken here"
        return (
            f"{self.alarms} false alarms, fewer than {expected}: the threshold is stricter than "
            "these logs need, so its alarms come later than they could"
        )

    def to_dict(self) -> dict:
        return asdict(self) | {"fits": self.fits, "direction": self.direction}


def calibration_fit(rule: AlarmRule, alarms: int, safe: int) -> CalibrationFit | None:
    """The beta-binomial test of a calibrated rule's alarms on `safe` new safe episodes (None
    for a fixed rule, one with no finite threshold, or no safe episodes)."""
    from scipy.stats import betabinom

    n = rule.calibration_safe
    if rule.kind == FIXED or safe <= 0 or math.isinf(rule.threshold) or n <= 0:
        return None
    rank = threshold_rank(n, rule.false_alarm_rate, rule.confidence)
    if rank > n:
        return None
    counts = betabinom(safe, n + 1 - rank, rank)
    tail = (1 - FIT_LEVEL) / 2
    low, high = int(counts.ppf(tail)), int(counts.ppf(1 - tail))
    return CalibrationFit(int(alarms), int(safe), low, high)
