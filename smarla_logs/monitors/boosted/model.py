"""The hybrid monitor: SMARLA's abstract states and the Q-values' own signals, one boosted model.

Still black-box (Q-values only). Each step's row (step_features.py) holds the current Q-vector,
t, the Q-gap, the prefix's history of the Q-values, and SMARLA's prefix of abstract states
summarised by per-state risk (StateRisk). One gradient-boosted model is trained on prefixes
(labels from their episode), and its P(unsafe) at each step is the score the alarm rule reads.
Which design it becomes is up to the fit episodes (design.py: `choose_design`, out-of-fold).
The default is the combination: the model on the step features and the best single Q statistic,
each put on the scale of the safe episodes' maxima, averaged (`Combination`); it keeps most of
what either signal alone catches, so it stays near the better of the two simple baselines
whichever that is. A single statistic, the step model alone (on sampled rows, or on every step with
scikit-learn's defaults) or the model on all features replaces it only where the fit episodes
show it warns earlier beyond the noise of so many comparisons (`replacement_margin`). Only the
model on all features reads abstract states, so only it needs a level (`provisional_level`
until a search, fit_policy.fit, says otherwise). The sampled rows a fit sees, and what a
level search's fits share, are sampled_fit.py's; fits are made cheap in boost_fit.py.

Fitting is the interface's (interface.py: the same stratified split of the training episodes as
every model's); the model and the state risks come from the fit part, the alarm rule is
calibrated on the other part (calibration.py, running maximum of P, split conformal). State
risks of the training rows are cross-fitted (sampled_fit.py: each fold's rows see risks
estimated on the other folds): risks estimated on an episode's own label would make the model
trust them more than it should on new episodes, and states only the other folds know count as
unknown, as new states will in use.

The same class with feature set "step" (Q-vector, t, Q-gap; no abstraction) is the per-step
classifier baseline of the comparison.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ...base.callbacks import ignore
from ...base.errors import SettingsError
from ...base.words import Named, Worded
from ...corpus import Corpus
from ..abstraction import (
    UNSEEN,
    QIrrelevanceAbstraction,
    provisional_level,
    unseen_so_far,
)
from ..corpus_checks import check_level
from ..interface import Monitor, MonitorInfo, Progress
from ..q_values import Q_STATISTIC_PHRASES, Q_STATISTIC_SENTENCES
from ..rule.calibration import AlarmRule
from ..scores import Scores
from ..settings import calibrating
from .boost_fit import BoostedFit, fit_with_defaults
from .boosting import BoostedTrees
from .checks import check_boosted_file, check_shapes
from .design import COMBINED, DESIGN_UNITS, STATISTIC, Combination, Design, choose_design, describe
from .sampled_fit import BOOSTING, HybridFit, fit_sampled
from .settings import HybridParams
from .step_features import (
    HYBRID,
    STEP,
    OnlineStepFeatures,
    StateRisk,
    feature_names,
    q_statistics,
    step_features,
)

EVERY_STEP = "every step"  # MonitorInfo.train_on of a model fitted on every step
# The settings each kind of training rows (MonitorInfo.train_on) is fitted with: what bounds
# the trees a file of that kind may hold (checks.py, tree_checks.py). Every step: sklearn's
# defaults (boost_fit.fit_with_defaults).
TRAINING_SETTINGS = {"prefixes": BOOSTING, EVERY_STEP: {}}


# Why the hybrid refuses each of SMARLA's settings (the CLI shows this against its option).
HYBRID_CHOOSES = {
    "features": "the hybrid model has its own features",
    "trees": "the hybrid model chooses its own trees (boosting rounds, by early stopping)",
    "train_on": "the hybrid model chooses its own training rows",
}


class BoostedMonitor(Monitor):
    """One boosted model on each step's features (and a rule that may combine it with a Q
    statistic): the hybrid, or with feature set "step" the per-step classifier."""

    chooses_design = True
    reads_levels = True

    Params = HybridParams
    label = "boosted (hybrid or step)"
    description = (
        "a boosted model on the Q-values combined with the best single Q statistic, or the "
        "design its fit episodes say warns earlier (the model alone, the model with "
        "abstract-state risk, the statistic alone)"
    )
    file_models = (STEP,)  # the per-step classifier's files
    candidates = ("hybrid", "step-classifier")

    @classmethod
    def refusal(cls, name: str, value) -> SettingsError:
        if name not in HYBRID_CHOOSES:
            return super().refusal(name, value)
        return SettingsError(
            Worded(
                Named(name, value),
                " is a setting of the smarla model; the hybrid chooses its own features, trees "
                "and training rows (leave it out, or use ",
                Named("model", "smarla"),
                ")",
            ),
            setting=name,
            reason=HYBRID_CHOOSES[name],
        )

    @property
    def model_label(self) -> str:
        return "step classifier" if self.info.model == STEP else "hybrid"

    @property
    def model_text(self) -> str:
        return f"hybrid model, design: {self.design}; {self.trees.n_trees} boosted trees"

    @classmethod
    def comparison_candidates(cls, *, d: float, features: str, seed: int, rate: float):
        return {  # the hybrid: its design, chosen on the same fit episodes, and its model
            "hybrid": HybridParams(d=d, seed=seed, false_alarm_rate=rate),
            "step-classifier": HybridParams(feature_set=STEP, seed=seed),
        }

    @classmethod
    def candidate_detail(cls, name, monitor, statistic, *, d: float, features: str) -> str:
        if name == "step-classifier":
            return "Q-vector, t, Q-gap"
        return f"{monitor.design}, rule on {statistic}"

    def __init__(
        self,
        trees: BoostedTrees,
        feature_set: str,
        abstraction: QIrrelevanceAbstraction | None = None,
        risk: StateRisk | None = None,
        *,
        combination: Combination | None = None,
        train_on: str = "prefixes",
        importance: dict[str, float] | None = None,
    ):
        self.trees = trees
        self.feature_set = feature_set
        self.abstraction = abstraction
        self.risk = risk
        self.combination = combination
        self.train_on = train_on  # MonitorInfo.train_on: "prefixes" (sampled) or EVERY_STEP
        self.importance = importance or {}  # each feature's share of split gain
        self.asked_for = HYBRID if feature_set == HYBRID else STEP  # its files' info.model

    @property
    def n_states(self) -> int:
        return self.abstraction.n_states if self.abstraction is not None else 0

    @property
    def has_unseen(self) -> bool:
        return self.abstraction is not None

    def unseen_states(self, q_values: np.ndarray) -> np.ndarray | None:
        if self.abstraction is None:
            return None
        return self.abstraction.transform(q_values) == UNSEEN

    @property
    def design(self) -> str:
        """What it became, in plain words (what its trees read, and the Q statistic its rule
        combines them with), the statistic's short name in brackets."""
        reads = "each step's Q-values, t and Q-gap"
        if self.feature_set == HYBRID:
            reads += ", their history and the risk of the abstract states visited"
        text = f"boosted trees on {reads}"
        if self.train_on == EVERY_STEP:
            text += " (trained on every step)"
        if self.combination is not None:
            name = self.combination.statistic
            text += f", combined with {Q_STATISTIC_PHRASES[name]} ({name})"
        return text

    def statistic_description(self, statistic: str) -> str:
        """One sentence: what `statistic` (one its rule may read) is."""
        p = (
            "P(t), the boosted trees' estimate that the episode will end unsafe, from the "
            "step's features (Q-values, t, Q-gap"
            + (", their history, the abstract states' risk)" if self.feature_set == HYBRID else ")")
        )
        if statistic == STATISTIC:
            return p
        if statistic in ("upper", "lower"):  # a fixed threshold's bound: P itself here
            return f"{p}; this model has no band, its bounds are P(t) itself"
        if statistic == COMBINED and self.combination is not None:
            partner = Q_STATISTIC_PHRASES[self.combination.statistic]
            return (
                f"the mean of two ranks in [0, 1]: where P(t) and "
                f"{partner} ({self.combination.statistic}) stand among the peaks of the safe "
                "training episodes (1: above every safe episode's peak); high when either "
                "is unusual for a safe episode, higher when both are"
            )
        return Q_STATISTIC_SENTENCES.get(statistic, super().statistic_description(statistic))

    def params_from_info(self) -> HybridParams:
        """As far as the file's record tells (whether the design was chosen it does not)."""
        return HybridParams(
            d=self.info.d if self.abstraction is not None else None,
            feature_set=HYBRID if self.info.model == "hybrid" else STEP,
            seed=self.info.seed,
            false_alarm_rate=self.rule.false_alarm_rate,
            confidence=self.rule.confidence,
        )

    # -- training (the split, the rule and the hold-out report are the interface's) ----------
    @classmethod
    def prepared(cls, corpus: Corpus, params: HybridParams) -> HybridParams:
        """With choose and no d, the designs are judged with abstract states at
        `provisional_level` of the whole corpus; a monitor that then uses abstract states is
        at that level, for the caller's level search to start from."""
        if params.feature_set != HYBRID:
            return params
        if params.d is not None:
            check_level(corpus, params.d)
            return params
        if not params.chooses:
            raise SettingsError("the hybrid monitor needs an abstraction level d")
        return replace(params, d=provisional_level(corpus))  # the whole corpus's middle level

    @classmethod
    def level_probe(cls, corpus: Corpus, params: HybridParams):
        """The model on all features judged at each level by its probe (level_probe.py)."""
        from .level_probe import LevelProbe

        if params.feature_set != HYBRID:
            return None
        return LevelProbe(corpus, params, model_class=cls)

    @classmethod
    def fit_statistic(
        cls, fitting: Corpus, params: HybridParams, *, on_progress: Progress | None = None
    ) -> tuple[BoostedMonitor, str]:
        """The model fitted on `fitting` (every episode of it) and the statistic its rule will
        read: for the hybrid with choose and a rule to calibrate, the design `choose_design`
        picks, else the model's own P."""
        report = on_progress or ignore
        if not (params.chooses and calibrating(params)):
            report("design", 0, 1, "fitting the model")
            design = Design(params.feature_set, STATISTIC)
            return cls._fit_model(fitting, params.d, design, params.seed)[0], STATISTIC
        return cls._fit_chosen(fitting, params, cls._chosen(fitting, params, report), report)

    @classmethod
    def fit_design_first(
        cls, corpus: Corpus, params: HybridParams, *, on_progress: Progress | None = None
    ) -> BoostedMonitor | HybridParams:
        """The design chosen on the fit episodes as `fit` would choose it; the model on all
        features is not fitted at the provisional level it was judged at, but handed back as
        its settings (choose=False), for the level search to fit at the level it chooses."""
        if not (params.chooses and calibrating(params)):
            return cls.fit(corpus, params, on_progress=on_progress)
        report = on_progress or ignore
        split = cls._fit_split(corpus, params)
        used = cls.prepared(corpus, params)
        chosen = cls._chosen(corpus if split is None else corpus.subset(split[0]), used, report)
        if chosen.design.feature_set == HYBRID:
            doing = f"chosen: {describe(chosen.design)}, at the level searched next"
            report("design", DESIGN_UNITS, DESIGN_UNITS, doing)
            return replace(params, choose=False)

        def fit_chosen(fitting: Corpus, used: HybridParams, *, on_progress) -> tuple:
            return cls._fit_chosen(fitting, used, chosen, on_progress or ignore)

        return cls._fit_on_split(corpus, params, on_progress, fit_statistic=fit_chosen, used=used)

    @classmethod
    def _chosen(cls, fitting: Corpus, params: HybridParams, report: Progress) -> DesignChoice:
        """The design `fitting` supports (choose_design), with what its fit reuses."""
        step_rows = step_features(fitting.q_values, fitting.offsets, STEP)
        design, combination = choose_design(
            fitting,
            params.d,
            params.seed,
            params.false_alarm_rate,
            fit_model=cls._fit_model,
            on_progress=report,
            step_rows=step_rows,
        )
        return DesignChoice(design, combination, step_rows)

    @classmethod
    def _fit_chosen(
        cls, fitting: Corpus, params: HybridParams, chosen: DesignChoice, report: Progress
    ) -> tuple[BoostedMonitor, str]:
        """The chosen design's model fitted on `fitting`, and the statistic its rule reads."""
        design = chosen.design
        doing = f"fitting the chosen design: {describe(design)}"
        report("design", DESIGN_UNITS - 1, DESIGN_UNITS, doing)
        rows = chosen.step_rows if design.feature_set == STEP else None
        model = cls._fit_model(fitting, params.d, design, params.seed, rows=rows)[0]
        model.asked_for = HYBRID  # "hybrid" is what was asked for, whatever it became
        if design.every_step:
            model.train_on = EVERY_STEP
        model.combination = chosen.combination
        return model, design.statistic

    def learned(self) -> dict:
        return {
            "d": self.abstraction.d if self.abstraction is not None else 0.0,  # 0: no level
            "features": self.feature_set,
            "trees": self.trees.n_trees,
            "train_on": self.train_on,
            "model": self.asked_for,
            "feature_importance": self.importance,
        }

    @classmethod
    def _fit_model(
        cls,
        corpus: Corpus,
        d: float | None,
        design: Design,
        seed: int,
        *,
        rows: np.ndarray | None = None,
        refit: bool = True,
        shared: HybridFit | None = None,
    ) -> tuple[BoostedMonitor, BoostedFit]:
        """The monitor of a design's model and the fit behind it; refit=False keeps the model
        of the early-stopping probe, fitted without a fifth of the episodes (enough to
        compare designs, at half the cost). `shared`: what the model on all features shares
        with its fits at other levels on this corpus (a level search's; sampled_fit.py)."""
        feature_set = design.feature_set
        abstraction = risk = None
        if feature_set == HYBRID:
            if shared is None or not shared.is_of(corpus, seed):
                shared = HybridFit.of(corpus, seed)
            level, fitted = shared.fit(corpus, d, refit=refit)
            abstraction, risk = level.abstraction, level.risk
        else:
            if rows is None:
                rows = step_features(corpus.q_values, corpus.offsets, feature_set)
            if design.every_step:
                labels = corpus.unsafe[corpus.step_episode]
                fitted = fit_with_defaults(rows, labels, seed, probe=not refit)
            else:
                fitted = fit_sampled(corpus, rows, seed, refit=refit)
        importance = _gain_shares(fitted.gain, feature_names(corpus.n_actions, feature_set))
        model = cls(fitted.trees, feature_set, abstraction, risk, importance=importance)
        return model, fitted

    # -- scoring --------------------------------------------------------------------------
    def _states(self, q_values: np.ndarray) -> np.ndarray:
        if self.abstraction is None:
            return np.full(len(q_values), UNSEEN, dtype=np.int64)
        return self.abstraction.transform(q_values)

    def step_rows(
        self,
        corpus: Corpus,
        *,
        states: np.ndarray | None = None,
        level_free: np.ndarray | None = None,
    ) -> np.ndarray:
        """Every step's feature row; `states`: the corpus's abstract states, `level_free` its
        level_free_rows, when known."""
        if self.feature_set == HYBRID and states is None:
            states = self._states(corpus.q_values)
        return step_features(
            corpus.q_values,
            corpus.offsets,
            self.feature_set,
            states,
            risk=self.risk,
            level_free=level_free,
        )

    def scores(self, corpus: Corpus) -> Scores:
        states = self._states(corpus.q_values) if self.abstraction is not None else None
        p = self.trees.probability(self.step_rows(corpus, states=states))
        unseen = None if states is None else unseen_so_far(states, corpus.offsets)
        return Scores(p=p, unseen=unseen, extra=self.rule_statistics(p, corpus.q_values))

    def rule_statistics(self, p: np.ndarray, q_values: np.ndarray) -> dict[str, np.ndarray]:
        """The per-step statistics a rule may read besides P: the Q statistics, and the
        combination's value where the monitor has one (replay and online call this alike)."""
        statistics = q_statistics(q_values)
        if self.combination is not None:
            partner = statistics[self.combination.statistic]
            statistics[COMBINED] = self.combination.value(p, partner)
        return statistics

    def online_scorer(self, statistic: str):
        from .online import OnlineBoostedScores

        return OnlineBoostedScores(self, statistic)

    def online_features(self) -> OnlineStepFeatures:
        return OnlineStepFeatures(self.feature_set, self.risk)

    # -- files ----------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        arrays = self.trees.to_arrays("boost_")
        if self.abstraction is not None:
            arrays["vocabulary"] = self.abstraction.vocabulary
            arrays |= self.risk.to_arrays()
        if self.combination is not None:
            arrays |= self.combination.to_arrays()
        return arrays

    def file_entries(self) -> dict:
        entries = {"n_features": len(feature_names(self.info.n_actions, self.feature_set))}
        if self.combination is not None:
            entries["combined_with"] = self.combination.statistic
        return entries

    @classmethod
    def check_shapes(cls, header: dict, shapes: dict[str, tuple]) -> None:
        check_shapes(header, shapes, TRAINING_SETTINGS)

    def check_rule(self, rule: AlarmRule) -> None:
        """Its file's rule was checked whole with the file (checks.py)."""

    @classmethod
    def from_arrays(cls, arrays: dict, *, info: MonitorInfo, header: dict) -> BoostedMonitor:
        check_boosted_file(header, arrays, TRAINING_SETTINGS)
        trees = BoostedTrees.from_arrays(arrays, "boost_")
        n_features = len(feature_names(info.n_actions, info.features))
        if header["n_features"] != n_features or trees.feature.max(initial=0) >= n_features:
            raise ValueError("boosted trees test features the monitor does not have")
        abstraction = risk = None
        if info.features == HYBRID:
            abstraction = QIrrelevanceAbstraction(info.d, arrays["vocabulary"])
            if abstraction.n_actions != info.n_actions:
                raise ValueError("the vocabulary does not match the header's actions")
            risk = StateRisk.from_arrays(arrays)
            if len(risk.rate) != abstraction.n_states:
                raise ValueError("state risks do not match the vocabulary")
        combination = None
        if "combined_with" in header:
            combination = Combination.from_arrays(header["combined_with"], arrays)
        if AlarmRule.from_dict(info.alarm_rule).statistic == COMBINED and combination is None:
            raise ValueError("its alarm rule reads a combination the file does not hold")
        model = cls(
            trees,
            info.features,
            abstraction,
            risk,
            combination=combination,
            train_on=info.train_on,
            importance=info.feature_importance,
        )
        model.asked_for = info.model
        return model


@dataclass(frozen=True)
class DesignChoice:
    """A design chosen on some fit episodes, and what fitting it there reuses."""

    design: Design
    combination: Combination | None  # the default design's (None for any other)
    step_rows: np.ndarray  # the fit episodes' step features


def _gain_shares(gain: np.ndarray, names: list[str]) -> dict[str, float]:
    """Each feature's share of the total split gain over all trees."""
    total = gain.sum() or 1.0
    return {name: float(g / total) for name, g in zip(names, gain, strict=True)}
