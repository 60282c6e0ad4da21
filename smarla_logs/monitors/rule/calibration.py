"""The monitor's alarm rule: the paper's fixed threshold, or one calibrated to a false-alarm budget.

Calibrated (split conformal; docs/monitors.md): the forest is fitted on part of the training
episodes; on the other part (the calibration episodes, which the forest never saw) each safe
episode's maximum statistic over its steps is taken, and the threshold tau is the
ceil((n+1)(1-A))-th smallest of those n maxima. A new episode alarms at its first step whose
statistic exceeds tau (strictly). For a safe episode exchangeable with the calibration episodes,
P(its maximum > tau) <= A: at most a share A of safe episodes ever alarms. With fewer than
1/A - 1 safe calibration episodes that rank does not exist and the rule never alarms (tau = inf).
That promise is marginal: it holds on average over the draw of calibration episodes, and the
monitor in hand, calibrated on one draw, may sit above it.

With a confidence C (training-conditional split conformal, Vovk 2012): tau is the k-th smallest
maximum with k the smallest rank such that P(false-alarm rate > A) <= 1 - C over the draw of
the n calibration episodes. For continuous scores the rule's false-alarm rate is
1 - F(k-th order statistic), and F(k-th order statistic) ~ Beta(k, n - k + 1), so
P(rate > A) = P(Beta(k, n-k+1) < 1 - A) = P(Binomial(n, 1 - A) >= k). Ties (discrete scores)
only lower the rate under a strict `>`. The rank exists only while k <= n, that is
(1 - A)^n <= 1 - C: 5% at 0.9 needs 45 safe calibration episodes (`episodes_needed`).

Strict `>` matters: forest scores are discrete, and a prefix that every episode shares has one
score for all of them; `>=` would let that one value alarm on every episode.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ...base.words import Named, Verbatim, Worded
from ..vocabulary import rate_text, threshold_text

CALIBRATED, FIXED = "calibrated", "fixed"
DEFAULT_FALSE_ALARM_RATE = 0.05
PAPER_THRESHOLD = 0.5  # the paper's fixed rule (upper bound >= T) and its tables, by default


@dataclass(frozen=True)
class AlarmRule:
    kind: str  # CALIBRATED (statistic > threshold) or FIXED (statistic >= threshold)
    statistic: str  # the criterion it reads: "upper", "probability" or "lower"
    threshold: float
    false_alarm_rate: float | None = None  # the budget A (calibrated only)
    calibration_episodes: int = 0
    calibration_safe: int = 0
    calibration_recall: float | None = None  # share of unsafe calibration episodes caught
    calibration_remaining_pct: float | None = None  # mean % of a caught episode left at alarm
    # None: the marginal rule (the budget on average over calibration draws); C: the budget
    # holds with probability >= C over the draw (training-conditional)
    confidence: float | None = None
    # ROC AUC of episode maxima, unsafe against safe, on the calibration episodes (how well the
    # model separates them, for `smarla check` to compare new logs with)
    calibration_auc: float | None = None

    @classmethod
    def fixed(cls, threshold: float = 0.5, statistic: str = "upper") -> AlarmRule:
        return cls(FIXED, statistic, float(threshold))

    def fires(self, values: np.ndarray) -> np.ndarray:
        values = np.asarray(values)
        return values > self.threshold if self.kind == CALIBRATED else values >= self.threshold

    def describe(self) -> str:
        if self.kind == FIXED:
            return f"{self.statistic} >= {self.threshold:g} (fixed threshold)"
        if math.isinf(self.threshold):
            tau = "never (calibration set too small)"
        elif self.statistic.startswith("-"):  # a negated Q statistic: say it the natural way
            tau = f"{self.statistic[1:]} < {threshold_text(-self.threshold)}"
        else:
            tau = f"{self.statistic} > {threshold_text(self.threshold)}"
        which = (
            "marginal rule"
            if self.confidence is None
            else f"at {percent(self.confidence)} confidence"
        )
        budget = rate_text(self.false_alarm_rate)
        return (
            f"{tau}, calibrated to a {budget} false-alarm budget ({which}) "
            f"on {self.calibration_safe} safe of {self.calibration_episodes} calibration episodes"
        )

    def guarantee(self) -> str:
        """The promise in words: the budget, marginal or with confidence C, the calibration
        size it rests on (a setting it names, a Named one: base/words.py; the file's record,
        a str, in the api's words)."""
        if self.kind == FIXED:
            return (
                f"none: the paper's fixed threshold ({self.statistic} >= {self.threshold:g}) "
                "promises no false-alarm rate"
            )
        size = f"{self.calibration_safe} safe calibration episodes"
        if math.isinf(self.threshold):
            return f"none: {size} are too few for a {rate_text(self.false_alarm_rate)} budget"
        if self.confidence is None:
            return Worded(
                f"on average over calibration draws, at most {rate_text(self.false_alarm_rate)} of "
                f"safe episodes from the same source alarm (marginal split conformal, {size}; "
                "this monitor's own rate may be above it: ",
                Named("confidence", Verbatim("C")),  # the api's confidence=C, --confidence C
                " bounds it)",
            )
        return (
            f"with {percent(self.confidence)} confidence over the draw of calibration episodes, at "
            f"most {rate_text(self.false_alarm_rate)} of safe episodes from the same source alarm "
            f"(training-conditional split conformal, {size})"
        )

    def to_dict(self) -> dict:
        record = asdict(self)
        record["threshold"] = None if math.isinf(self.threshold) else self.threshold  # JSON
        record["guarantee"] = self.guarantee()  # for a reader of the file; derived, not read
        return record

    @classmethod
    def from_dict(cls, record: dict) -> AlarmRule:
        """The rule of a file's record, every field checked: a record no fit could write (an
        unknown kind, a count that is not a count, a threshold of None where the calibration
        set was large enough for a finite one) is a ValueError naming the field."""
        if not isinstance(record, dict):
            raise ValueError("the alarm rule is not a record")
        record = dict(record)
        record.pop("guarantee", None)  # derived from the rest, for a reader of the file
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(record) - known)
        if unknown:
            raise ValueError(f"the alarm rule has an unknown field {unknown[0]!r}")
        if record.get("kind") not in (CALIBRATED, FIXED):
            raise ValueError(f"unknown alarm rule kind {record.get('kind')!r}")
        if not isinstance(record.get("statistic"), str):
            raise ValueError(
                f"alarm rule statistic must be a name, got {record.get('statistic')!r}"
            )
        threshold = math.inf if record.get("threshold") is None else record["threshold"]
        if not _is_number(threshold):
            raise ValueError(f"alarm threshold must be a number, got {threshold!r}")
        if math.isnan(threshold):
            raise ValueError("alarm threshold is NaN: the rule would never fire")
        record["threshold"] = float(threshold)
        for name in ("calibration_episodes", "calibration_safe"):
            count = record.get(name, 0)
            if isinstance(count, bool) or not isinstance(count, int) or count < 0:
                raise ValueError(f"alarm rule {name} must be a count, got {count!r}")
        for name, top in (
            ("calibration_recall", 1),
            ("calibration_remaining_pct", 100),
            ("calibration_auc", 1),
        ):
            share = record.get(name)
            if share is not None and not (_is_number(share) and 0 <= share <= top):
                raise ValueError(f"alarm rule {name} must be None or in [0, {top}], got {share!r}")
        check_confidence(record.get("confidence"))
        rate = record.get("false_alarm_rate")
        if record["kind"] == FIXED:
            if rate is not None or math.isinf(threshold):
                raise ValueError("a fixed alarm rule has a finite threshold and no budget")
            if record.get("confidence") is not None:
                raise ValueError("a fixed alarm rule has no confidence")
        else:
            if not (_is_number(rate) and 0 < rate < 1):
                raise ValueError(
                    f"a calibrated rule's false-alarm rate must be in (0, 1), got {rate!r}"
                )
            safe = record.get("calibration_safe", 0)
            if safe > record.get("calibration_episodes", 0):
                raise ValueError("alarm rule: more safe calibration episodes than episodes")
            too_few = too_few_for_budget(safe, rate, record.get("confidence"))
            if math.isinf(threshold) and not too_few:
                raise ValueError(
                    f"alarm threshold None (never alarms) where {safe} safe calibration "
                    "episodes give a finite one"
                )
            if too_few and not math.isinf(threshold):
                raise ValueError(
                    f"alarm threshold {threshold:g} where {safe} safe calibration episodes are "
                    f"too few for any at a {rate:.1%} budget"
                )
        return cls(**record)

    def check_reads(self, statistics: tuple[str, ...], shares: tuple[str, ...]) -> None:
        """ValueError unless the rule reads one of a model's `statistics`, with a threshold
        inside [0, 1] where the statistic is one of the `shares` (a probability)."""
        if self.statistic not in statistics:
            raise ValueError(f"unknown alarm rule statistic {self.statistic!r}")
        if self.statistic in shares and math.isfinite(self.threshold):
            if not 0 <= self.threshold <= 1:
                raise ValueError(
                    f"alarm threshold {self.threshold:g} on {self.statistic}, outside [0, 1]"
                )


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def percent(share: float) -> str:
    """A confidence as a percentage without rounding it up to 100% (0.999: "99.9%")."""
    return f"{share * 100:.4g}%"


def check_confidence(confidence: float | None) -> None:
    if confidence is not None and not (
        not isinstance(confidence, bool)
        and isinstance(confidence, (int, float))
        and 0 < confidence < 1
    ):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")


def marginal_rank(n_safe: int, rate: float) -> int:
    """ceil((n+1)(1-A)): the rank of the marginal rule (n+1 when no finite one exists)."""
    return max(math.ceil((n_safe + 1) * (1 - rate)), 1)


def confident_rank(n_safe: int, rate: float, confidence: float) -> int:
    """The smallest k with P(Binomial(n, 1-A) >= k) <= 1 - C (n+1 when no k <= n does)."""
    from scipy.stats import binom

    ranks = np.arange(1, n_safe + 1)
    # binom.sf(k - 1) = P(X >= k); it falls as k grows, so the first k that passes is the one
    passing = np.flatnonzero(binom.sf(ranks - 1, n_safe, 1 - rate) <= 1 - confidence)
    return int(ranks[passing[0]]) if len(passing) else n_safe + 1


def threshold_rank(n_safe: int, rate: float, confidence: float | None = None) -> int:
    """The order statistic of the safe maxima that is the threshold (n+1: none is)."""
    if confidence is None:
        return marginal_rank(n_safe, rate)
    return confident_rank(n_safe, rate, confidence)


def episodes_needed(rate: float, confidence: float | None = None) -> int:
    """The fewest safe calibration episodes with a finite threshold: 1/A - 1 rounded up for
    the marginal rule, log(1-C)/log(1-A) rounded up with confidence C."""
    if confidence is None:
        n = max(math.ceil(1 / rate - 1), 1)
    else:
        n = max(math.ceil(math.log(1 - confidence) / math.log(1 - rate) - 1e-12), 1)
    while threshold_rank(n, rate, confidence) > n:  # guards the float rounding above
        n += 1
    while n > 1 and threshold_rank(n - 1, rate, confidence) <= n - 1:
        n -= 1
    return n


def too_few_for_budget(n_safe: int, rate: float, confidence: float | None = None) -> bool:
    """True when the threshold's rank exceeds n: no finite threshold exists."""
    return threshold_rank(n_safe, rate, confidence) > n_safe


def conformal_threshold(
    safe_maxima: np.ndarray, rate: float, confidence: float | None = None
) -> float:
    """The threshold_rank-th smallest safe maximum, or inf when n is too small for A (and C)."""
    n = len(safe_maxima)
    rank = threshold_rank(n, rate, confidence)
    if rank > n:
        return math.inf
    return float(np.sort(safe_maxima)[rank - 1])


def false_alarm_quantile(n_safe: int, rate: float, confidence: float | None, q: float) -> float:
    """The q-quantile, over calibration draws, of the rule's false-alarm rate on new safe
    episodes (continuous scores): Beta(n + 1 - k, k) for rank k; 1.0 when no rank exists."""
    from scipy.stats import beta

    rank = threshold_rank(n_safe, rate, confidence)
    if rank > n_safe:
        return 1.0
    return float(beta.ppf(q, n_safe + 1 - rank, rank))


def episode_auc(maxima: np.ndarray, unsafe: np.ndarray) -> float | None:
    """ROC AUC of episode maxima, unsafe against safe (None without both)."""
    if unsafe.all() or not unsafe.any():
        return None
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(unsafe, maxima))


def episode_maxima(values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Each episode's maximum of a per-step statistic (episodes have at least one step)."""
    return np.maximum.reduceat(values, offsets[:-1])


def first_flagged(flags: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Per episode (steps concatenated, split at `offsets`): the step within it of its first
    set flag, -1 where none is (a sticky alarm's decision step)."""
    first = np.full(len(offsets) - 1, -1, dtype=np.int64)
    hits = np.flatnonzero(flags)
    if len(hits):
        episode = np.searchsorted(offsets, hits, side="right") - 1
        unique, index = np.unique(episode, return_index=True)  # hits are in step order
        first[unique] = hits[index] - offsets[unique]
    return first


def share_left(values: np.ndarray, offsets: np.ndarray, tau: float) -> np.ndarray:
    """Per episode: the % of its steps left after the first step whose value exceeds tau
    (0 when none does): the lead time an alarm at that step would give."""
    lengths = np.diff(offsets)
    first = first_flagged(values > tau, offsets)
    return np.where(first >= 0, (lengths - first - 1) / lengths * 100, 0.0)


def calibrate(
    values: np.ndarray,
    offsets: np.ndarray,
    unsafe: np.ndarray,
    rate: float,
    *,
    statistic: str,
    confidence: float | None = None,
) -> AlarmRule:
    """The calibrated rule from per-step statistics of the calibration episodes: marginal, or
    with `confidence` the training-conditional one."""
    if not 0 < rate < 1:
        raise ValueError(f"false-alarm rate must be in (0, 1), got {rate}")
    check_confidence(confidence)
    maxima = episode_maxima(values, offsets)
    tau = conformal_threshold(maxima[~unsafe], rate, confidence)
    caught = unsafe & (maxima > tau)
    recall = float(caught.mean() / unsafe.mean()) if unsafe.any() else None
    remaining = None
    if caught.any():
        remaining = float(np.mean(share_left(values, offsets, tau)[caught]))
    return AlarmRule(
        CALIBRATED,
        statistic,
        tau,
        false_alarm_rate=float(rate),
        calibration_episodes=int(len(maxima)),
        calibration_safe=int((~unsafe).sum()),
        calibration_recall=recall,
        calibration_remaining_pct=remaining,
        confidence=None if confidence is None else float(confidence),
        calibration_auc=episode_auc(maxima, unsafe),
    )
