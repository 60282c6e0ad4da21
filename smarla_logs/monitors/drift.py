"""Does a monitor still hold on these logs? (`smarla check`)

Three measurements and one verdict:
- the promise: the safe episodes' false alarms against the budget (promise.py: the share with
  its 95% interval), and against what the rule's own calibration predicts for episodes from
  its source (the beta-binomial range): a count outside that range says the threshold does
  not fit these logs, in either direction;
- separation: the ROC AUC of episode maxima of the rule's statistic, unsafe against safe,
  beside the AUC the calibration episodes gave. The model "still separates" while the AUC is
  at least SEPARATION_FLOOR and no more than SEPARATION_DROP below the calibration's;
- what changed against the training corpus: the agent digest, the share of steps whose
  Q-values lie outside the training range (an action's value below its lowest or above its
  highest), and for designs that read abstract states the share of steps in unseen ones.

Verdict: "retrain" when the model no longer separates; else "recalibrate" when the threshold
does not fit (or the rule is the fixed one, which promises nothing); else "holds". Without
unsafe episodes separation cannot be judged and the verdict rests on the threshold alone (it
says so). Forest scores are discrete: ties under the strict `>` only lower the alarms, so a
SMARLA monitor may read "too few" on its own source; a recalibration then changes little
(`smarla calibrate` reports the new threshold).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..base.errors import MonitorError
from ..corpus import Corpus
from .interface import Monitor
from .recalibration import check_readable
from .rule.calibration import FIXED, AlarmRule, episode_auc, episode_maxima
from .rule.promise import CalibrationFit, FalseAlarms, calibration_fit, false_alarms

HOLDS, RECALIBRATE, RETRAIN = "holds", "recalibrate", "retrain"
SEPARATION_FLOOR = 0.7  # below this AUC the model ranks episodes too poorly to recalibrate
SEPARATION_DROP = 0.1  # an AUC this far under the calibration's: the model no longer fits


@dataclass
class DriftCheck:
    rule: AlarmRule
    episodes: int
    safe: int
    unsafe: int
    false_alarms: FalseAlarms
    calibration_fit: CalibrationFit | None  # None for the fixed rule
    caught: int  # unsafe episodes the rule alarms on
    auc: float | None  # None without unsafe episodes
    separates: bool | None
    agents: list[str]  # the logs' agent digests
    training_agent: str
    rule_agent: str  # the agent of the logs that set the rule in force
    q_outside_share: float | None  # None: the monitor file records no training Q range
    unseen_share: float | None  # None: the design reads no abstract states
    verdict: str
    reasons: list[str] = field(default_factory=list)
    # The judged episodes the monitor was fitted or calibrated on (seen_episodes.py's
    # to_dict), and what to say of them; set by the api's check.
    training_episodes: dict | None = None
    seen_note: str | None = None

    @property
    def recall(self) -> float | None:
        return self.caught / self.unsafe if self.unsafe else None

    def to_dict(self) -> dict:
        return {
            "verdict": self.verdict,
            "reasons": self.reasons,
            "rule": self.rule.to_dict() | {"description": self.rule.describe()},
            "episodes": self.episodes,
            "safe": self.safe,
            "unsafe": self.unsafe,
            "false_alarms": self.false_alarms.to_dict(),
            "calibration_fit": None
            if self.calibration_fit is None
            else self.calibration_fit.to_dict(),
            "caught": self.caught,
            "recall": self.recall,
            "auc": self.auc,
            "calibration_auc": self.rule.calibration_auc,
            "separates": self.separates,
            "agents": self.agents,
            "training_agent": self.training_agent,
            "rule_agent": self.rule_agent,
            "same_agent_as_training": self.agents == [self.training_agent],
            "q_outside_share": self.q_outside_share,
            "q_range_recorded": self.q_outside_share is not None,
            "unseen_share": self.unseen_share,
            "training_episodes": self.training_episodes,
        }


def q_outside_share(q_values: np.ndarray, q_range: dict) -> float | None:
    """Share of steps with some action's Q-value outside the training range (None when the
    monitor file records no range)."""
    if not q_range or len(q_values) == 0:
        return None
    low, high = np.asarray(q_range["low"]), np.asarray(q_range["high"])
    outside = (q_values < low) | (q_values > high)
    return float(outside.any(axis=1).mean())


def separation(auc: float | None, calibration_auc: float | None) -> bool | None:
    if auc is None:
        return None
    floor = SEPARATION_FLOOR
    if calibration_auc is not None:
        floor = max(floor, calibration_auc - SEPARATION_DROP)
    return auc >= floor


def check_drift(monitor: Monitor, corpus: Corpus) -> DriftCheck:
    """The check of `monitor` on every episode of `corpus` (it needs safe episodes)."""
    check_readable(monitor, corpus)
    rule, info = monitor.rule, monitor.info
    unsafe = corpus.unsafe
    n_safe, n_unsafe = int((~unsafe).sum()), int(unsafe.sum())
    if n_safe == 0:
        raise MonitorError(
            f"{corpus.files[0]}: no safe episodes, so the false-alarm promise cannot be checked"
        )
    curves = monitor.risk_curves(corpus)
    values = curves.value(rule.statistic)
    maxima = episode_maxima(values, corpus.offsets)
    alarmed = rule.fires(maxima)
    measured = false_alarms(rule, int(alarmed[~unsafe].sum()), n_safe)
    fit = calibration_fit(rule, measured.alarms, n_safe)
    auc = episode_auc(maxima, unsafe)
    separates = separation(auc, rule.calibration_auc)
    in_unseen = monitor.unseen_states(corpus.q_values)
    unseen = None if in_unseen is None else float(np.mean(in_unseen))
    agents = sorted({meta.agent_sha256 for meta in corpus.metadata})
    verdict, reasons = _verdict(rule, measured, fit, auc=auc, separates=separates)
    return DriftCheck(
        rule=rule,
        episodes=corpus.n_episodes,
        safe=n_safe,
        unsafe=n_unsafe,
        false_alarms=measured,
        calibration_fit=fit,
        caught=int(alarmed[unsafe].sum()),
        auc=auc,
        separates=separates,
        agents=agents,
        training_agent=info.agent_sha256,
        rule_agent=info.last_agent_sha256,
        q_outside_share=q_outside_share(corpus.q_values, info.q_range),
        unseen_share=unseen,
        verdict=verdict,
        reasons=reasons,
    )


def _verdict(
    rule: AlarmRule,
    measured: FalseAlarms,
    fit: CalibrationFit | None,
    *,
    auc: float | None,
    separates: bool | None,
) -> tuple[str, list[str]]:
    reasons = []
    if separates is None:
        reasons.append("no unsafe episodes: whether the model still separates is not judged")
    elif not separates:
        calibrated = "" if rule.calibration_auc is None else f" ({rule.calibration_auc:.3f} on "
        calibrated += "" if rule.calibration_auc is None else "its calibration episodes)"
        reasons.append(
            f"the model no longer separates unsafe from safe episodes: episode AUC {auc:.3f}"
            f"{calibrated}"
        )
        return RETRAIN, reasons
    else:
        reasons.append(f"the model still separates: episode AUC {auc:.3f}")
    if rule.kind == FIXED:
        reasons.append("the fixed rule promises no false-alarm rate: calibrate one")
        return RECALIBRATE, reasons
    if fit is None:  # a calibrated rule with no finite threshold
        reasons.append("the rule has no finite threshold (too few calibration episodes)")
        return RECALIBRATE, reasons
    reasons.append(fit.describe())
    if not fit.fits:
        return RECALIBRATE, reasons
    if not measured.consistent:
        reasons.append(measured.describe())
        return RECALIBRATE, reasons
    return HOLDS, reasons
