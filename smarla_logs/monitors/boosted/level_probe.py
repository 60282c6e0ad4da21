"""The hybrid's levels judged by probes: the level search's score at each level without
fitting the whole monitor there (issue 50).

A probe at level d is the model on all features fitted on the same fit episodes as the monitor
would be (the same split, the same cross-fitted state risks and sampled rows), but kept as its
early-stopping probe (`refit=False`: fitted without a fifth of the fit episodes, in the steps of
boost_fit.JUDGING_PROBE), as the designs are judged; its P on the calibration episodes is
calibrated to the budget as the monitor's rule would be, and the trial is what that rule does
on the unsafe ones (recall, lead). Every level tried is a probe, so they compare like with
like; the search then fits the chosen level's monitor in full, once (the design was chosen
without fitting it at any level: Monitor.fit_design_first).
"""

from __future__ import annotations

from ...corpus import Corpus
from ..rule.calibration import calibrate
from ..settings import Params
from ..warning_level_search import WarningTrial, rule_trial
from .design import STATISTIC, Design, FitModel
from .step_features import HYBRID, level_free_rows


class LevelProbe:
    """The fit and calibration episodes of a search, split once, and a trial per level."""

    def __init__(self, corpus: Corpus, params: Params, *, fit_model: FitModel):
        self.fit_model = fit_model  # BoostedMonitor._fit_model (model.py imports this module)
        kept, set_aside = corpus.split(params.holdout, params.seed)  # the fit's own split
        self.fitting = corpus.subset(kept)
        self.calibration = held_out = corpus.subset(set_aside)
        self.params = params
        # The rows' columns that no level changes, once for every level (the same rows)
        self.fit_rows = level_free_rows(self.fitting.q_values, self.fitting.offsets)
        self.calibration_rows = level_free_rows(held_out.q_values, held_out.offsets)

    def trial(self, d: float, stage: str) -> WarningTrial:
        params = self.params
        design = Design(HYBRID, STATISTIC)
        model, probe = self.fit_model(
            self.fitting, d, design, params.seed, refit=False, level_free=self.fit_rows
        )
        held_out = self.calibration
        p = probe.probability(model.step_rows(held_out, level_free=self.calibration_rows))
        rule = calibrate(
            p,
            held_out.offsets,
            held_out.unsafe,
            params.false_alarm_rate,
            statistic=STATISTIC,
            confidence=params.confidence,
        )
        # no whole-episode predictions: no hold-out F1
        return rule_trial(rule, d, n_states=model.n_states, f1=float("nan"), stage=stage)
