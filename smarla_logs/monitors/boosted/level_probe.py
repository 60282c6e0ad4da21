"""The hybrid's levels judged by probes: the level search's score at each level without
fitting the whole monitor there (issue 50).

A probe at level d is the model on all features fitted on the same fit episodes as the monitor
would be (the same split, the same cross-fitted state risks and sampled rows), but kept as its
early-stopping probe (`refit=False`: fitted without a fifth of the fit episodes, in the steps of
boost_fit.JUDGING_PROBE), as the designs are judged; its P on the calibration episodes is
calibrated to the budget as the monitor's rule would be, and the trial is what that rule does
on the unsafe ones (recall, lead). Every level tried is a probe, so they compare like with
like; the search then fits the chosen level's monitor in full, once (`monitor_at`; the design was
chosen without fitting it at any level: Monitor.fit_design_first). Every fit here is of the
same fit episodes, so what no level changes is computed once, and the chosen level's abstract
states and state columns are its probe's (sampled_fit.HybridFit).
"""

from __future__ import annotations

from dataclasses import replace

from ...corpus import Corpus
from ..rule.calibration import calibrate
from ..settings import Params
from ..warning_level_search import WarningTrial, rule_trial
from .design import STATISTIC, Design
from .sampled_fit import HybridFit
from .step_features import HYBRID, level_free_rows


class LevelProbe:
    """The fit and calibration episodes of a search, split once, and a trial per level."""

    def __init__(self, corpus: Corpus, params: Params, *, model_class):
        self.model_class = model_class  # BoostedMonitor (model.py imports this module)
        self.corpus = corpus
        kept, set_aside = corpus.split(params.holdout, params.seed)  # the fit's own split
        self.fitting = corpus.subset(kept)
        self.calibration = held_out = corpus.subset(set_aside)
        self.params = params
        # What every level's fit shares (the rows' columns that no level changes among them),
        # and each level probed, for the chosen one's whole fit
        self.shared = HybridFit.of(self.fitting, params.seed, keeps_levels=True)
        self.calibration_rows = level_free_rows(held_out.q_values, held_out.offsets)

    def trial(self, d: float, stage: str) -> WarningTrial:
        params = self.params
        model, probe = self.model_class._fit_model(
            self.fitting, d, Design(HYBRID, STATISTIC), params.seed, refit=False, shared=self.shared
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

    def monitor_at(self, d: float):
        """The calibrated monitor at level d, fitted in full as `Monitor.fit` fits it (the same
        split), from what the probes computed."""
        kind = self.model_class
        params = replace(self.params, d=d, choose=False)

        def fit_statistic(fitting: Corpus, used: Params, *, on_progress) -> tuple:
            design = Design(HYBRID, STATISTIC)
            return kind._fit_model(fitting, d, design, used.seed, shared=self.shared)[0], STATISTIC

        used = kind.prepared(self.corpus, params)
        return kind._fit_on_split(self.corpus, params, None, fit_statistic=fit_statistic, used=used)
