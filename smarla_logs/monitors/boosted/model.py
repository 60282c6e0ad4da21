"""The hybrid monitor: SMARLA's abstract states and the Q-values' own signals, one boosted model.

Still black-box (Q-values only). Each step's row (step_features.py) holds the current Q-vector,
t, the Q-gap, the prefix's history of the Q-values, and SMARLA's prefix of abstract states
summarised by per-state risk (StateRisk). One gradient-boosted model is trained on prefixes
(labels from their episode), and its P(unsafe) at each step is the score the alarm rule reads.
Which design it becomes is up to the fit episodes (`choose_design`, out-of-fold). The default
is the combination: the model on the step features and the best single Q statistic, each put
on the scale of the safe episodes' maxima, averaged (`Combination`); it keeps most of what either
signal alone catches, so it stays near the better of the two simple baselines whichever that is.
A single statistic, the step model alone (on sampled rows, or on every step with
scikit-learn's defaults) or the model on all features replaces it only where the fit episodes
show it warns earlier beyond the noise of so many comparisons (`replacement_margin`). Only the
model on all features reads abstract states, so only it needs a level (`provisional_level`
until a search, fit_policy.fit, says otherwise). Fits are made cheap in
boost_fit.py.

Fitting mirrors SafetyMonitor.fit: the same stratified split of the training episodes; the model
and the state risks come from the fit part, the alarm rule is calibrated on the other part
(calibration.py, running maximum of P, split conformal). State risks of the training rows are
cross-fitted (each fold's rows see risks estimated on the other folds): risks estimated on an
episode's own label would make the model trust them more than it should on new episodes, and
states only the other folds know count as unknown, as new states will in use.

The same class with feature set "step" (Q-vector, t, Q-gap; no abstraction) is the per-step
classifier baseline of the comparison.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from statistics import NormalDist

import numpy as np
from sklearn.model_selection import StratifiedKFold

from ...callbacks import ignore
from ...corpus import Corpus
from ...errors import SettingsError
from ..abstraction import (
    UNSEEN,
    QIrrelevanceAbstraction,
    provisional_level,
    unseen_so_far,
)
from ..base import Monitor, MonitorInfo, Progress, RiskCurves, check_fittable
from ..holdout import HoldoutReport
from ..q_values import Q_STATISTIC_PHRASES, Q_STATISTIC_SENTENCES
from ..rule.calibration import (
    AlarmRule,
    conformal_threshold,
    episode_maxima,
    share_left,
)
from ..settings import PREFIXES_PER_EPISODE
from ..settings import calibrating as is_calibrating
from .boost_fit import BoostedFit, fit_boosted, fit_with_defaults
from .boosting import BoostedTrees
from .checks import check_boosted_file, check_shapes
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

ROWS_PER_EPISODE = PREFIXES_PER_EPISODE  # sampled per training episode (all of a shorter one)
RISK_FOLDS = 5
BOOSTING = {
    "max_iter": 200,  # at most: _boost keeps the rounds that help on held-out episodes
    "max_depth": 5,
    "learning_rate": 0.1,
    "min_samples_leaf": 40,
    "l2_regularization": 1.0,
    "early_stopping": False,
}
MIN_ROUNDS = 10
SELECTION_FOLDS = 3
STATISTIC = "probability"  # no tree spread here: the bounds equal P
COMBINED = "combined"  # the rule's statistic when it reads a Combination
EVERY_STEP = "every step"  # MonitorInfo.train_on of a model fitted on every step
DESIGN_UNITS = 3 * SELECTION_FOLDS + 1  # three models judged fold by fold, then the chosen one
# The settings each kind of training rows (MonitorInfo.train_on) is fitted with: what bounds
# the trees a file of that kind may hold (boosted_checks.py). Every step: sklearn's defaults
# (boost_fit.fit_with_defaults).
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
    order = 1
    candidates = ("hybrid", "step-classifier")

    @classmethod
    def refusal(cls, name: str, value) -> SettingsError:
        if name not in HYBRID_CHOOSES:
            return super().refusal(name, value)
        return SettingsError(
            f"{name}={value!r} is a setting of the smarla model; the hybrid chooses its own "
            "features, trees and training rows (leave it out, or use model='smarla')",
            setting=name,
            reason=HYBRID_CHOOSES[name],
        )

    @property
    def model_label(self) -> str:
        return "step classifier" if self.info.model == STEP else "hybrid"

    @property
    def model_text(self) -> str:
        return f"hybrid model on its {self.design}, {self.info.n_trees} boosted trees"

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
        info: MonitorInfo,
        abstraction: QIrrelevanceAbstraction | None = None,
        risk: StateRisk | None = None,
        *,
        combination: Combination | None = None,
        params: HybridParams | None = None,
    ):
        super().__init__(info, params)
        self.trees = trees
        self.abstraction = abstraction
        self.risk = risk
        self.combination = combination

    @property
    def feature_set(self) -> str:
        return self.info.features

    @property
    def n_states(self) -> int:
        return self.abstraction.n_states if self.abstraction is not None else 0

    @property
    def design(self) -> str:
        """What it became, in plain words (what its trees read, and the Q statistic its rule
        combines them with), the statistic's short name in brackets."""
        reads = "each step's Q-values, t and Q-gap"
        if self.feature_set == HYBRID:
            reads += ", their history and the risk of the abstract states visited"
        text = f"boosted trees on {reads}"
        if self.info.train_on == EVERY_STEP:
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

    def _params_of_file(self) -> HybridParams:
        """As far as the file's record tells (whether the design was chosen it does not)."""
        return HybridParams(
            d=self.info.d if self.abstraction is not None else None,
            feature_set=HYBRID if self.info.model == "hybrid" else STEP,
            seed=self.info.seed,
            false_alarm_rate=self.rule.false_alarm_rate,
            confidence=self.rule.confidence,
        )

    # -- training -------------------------------------------------------------------------
    @classmethod
    def _fit(
        cls, corpus: Corpus, params: HybridParams, on_progress: Progress | None = None
    ) -> BoostedMonitor:
        """Fit on the split's fit part and calibrate on the rest (as SafetyMonitor's fit);
        false_alarm_rate=None or holdout=0 fits on every episode with the fixed P >= 0.5.
        With choose and no d, the designs are judged with abstract states at
        `provisional_level`; a monitor that then uses abstract states is at that level, for
        the caller's level search to start from."""
        feature_set, d, rate = params.feature_set, params.d, params.false_alarm_rate
        calibrating = is_calibrating(params)
        check_fittable(corpus, params, d=d if feature_set == HYBRID else None)
        if feature_set == HYBRID and d is None:
            if not params.chooses:
                raise SettingsError("the hybrid monitor needs an abstraction level d")
            d = provisional_level(corpus)  # judged at the whole corpus's middle level
        if not calibrating:
            design = Design(feature_set, STATISTIC)
            return cls._fit_model(corpus, d, design, params.seed)[0]._fitted_with(params)
        fit_part, calibration = corpus.split(params.holdout, params.seed)
        model, statistic = cls.fit_uncalibrated(
            corpus.subset(fit_part), replace(params, d=d), on_progress=on_progress
        )
        model._fitted_with(params)
        model._calibrated(corpus.subset(calibration), statistic, rate, params.confidence)
        model.info = replace(
            model.info,
            holdout_report=HoldoutReport(
                n_train=len(fit_part),
                n_test=len(calibration),
                test_episodes=[int(i) for i in calibration],
            ),
        )
        return model

    @classmethod
    def fit_uncalibrated(
        cls, fitting: Corpus, params: HybridParams, *, on_progress: Progress | None = None
    ) -> tuple[BoostedMonitor, str]:
        """The model fitted on `fitting` (every episode of it) and the statistic its rule will
        read: for the hybrid (with choose) the design `choose_design` picks, else the model's
        own P. No rule is calibrated."""
        report = on_progress or ignore
        d, seed = params.d, params.seed
        if not params.chooses:
            report("design", 0, 1, "fitting the model")
            design = Design(params.feature_set, STATISTIC)
            return cls._fit_model(fitting, d, design, seed)[0], STATISTIC
        rate = params.false_alarm_rate
        step_rows = step_features(fitting.q_values, fitting.offsets, STEP)
        design, combination = choose_design(
            fitting, d, seed, rate, on_progress=report, step_rows=step_rows
        )
        doing = f"fitting the chosen design: {describe(design)}"
        report("design", DESIGN_UNITS - 1, DESIGN_UNITS, doing)
        rows = step_rows if design.feature_set == STEP else None
        model = cls._fit_model(fitting, d, design, seed, rows=rows)[0]
        # "hybrid" is what was asked for, whatever it became
        model.info = replace(
            model.info,
            model="hybrid",
            train_on=EVERY_STEP if design.every_step else model.info.train_on,
        )
        model.combination = combination
        return model, design.statistic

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
    ) -> tuple[BoostedMonitor, BoostedFit]:
        """The monitor of a design's model and the fit behind it; refit=False keeps the model
        of the early-stopping probe, fitted without a fifth of the episodes (enough to
        compare designs, at half the cost)."""
        feature_set = design.feature_set
        rng = np.random.default_rng(seed)
        abstraction = risk = None
        if feature_set == HYBRID:
            abstraction = QIrrelevanceAbstraction.of_corpus(corpus, d)
            states = abstraction.transform(corpus.q_values)
            risk = StateRisk.fit(states, corpus.offsets, corpus.unsafe, abstraction.n_states)
            rows = _cross_fitted_rows(corpus, states, abstraction.n_states, rng)
        elif rows is None:
            rows = step_features(corpus.q_values, corpus.offsets, feature_set)
        if design.every_step:
            fitted = fit_with_defaults(rows, corpus.unsafe[corpus.step_episode], seed)
        else:
            fitted = _fit_sampled(corpus, rows, rng, seed, refit=refit)
        info = cls._info(corpus, d, feature_set, seed, fitted=fitted)
        choose = False if feature_set == HYBRID else None  # the model alone, no design choice
        params = HybridParams(d=d, feature_set=feature_set, seed=seed, choose=choose)
        return cls(fitted.trees, info, abstraction, risk, params=params), fitted

    @staticmethod
    def _info(
        corpus: Corpus, d: float | None, feature_set: str, seed: int, *, fitted
    ) -> MonitorInfo:
        names = feature_names(corpus.n_actions, feature_set)
        return MonitorInfo.of(
            corpus,
            d=float(d) if feature_set == HYBRID else 0.0,  # a step model has no level
            features=feature_set,
            n_trees=fitted.trees.n_trees,
            seed=seed,
            train_on="prefixes",
            model="hybrid" if feature_set == HYBRID else "step",
            feature_importance=_gain_shares(fitted.gain, names),
        )

    # -- scoring --------------------------------------------------------------------------
    def _states(self, q_values: np.ndarray) -> np.ndarray:
        if self.abstraction is None:
            return np.full(len(q_values), UNSEEN, dtype=np.int64)
        return self.abstraction.transform(q_values)

    def step_rows(self, corpus: Corpus, *, states: np.ndarray | None = None) -> np.ndarray:
        """Every step's feature row; `states`: the corpus's abstract states, when known."""
        if self.feature_set == HYBRID and states is None:
            states = self._states(corpus.q_values)
        return step_features(
            corpus.q_values, corpus.offsets, self.feature_set, states, risk=self.risk
        )

    def risk_curves(self, corpus: Corpus, lag: bool = False) -> RiskCurves:
        if lag:
            raise SettingsError("--lag is the paper's SMARLA replay; this monitor scores 0..t")
        self.check_fits(corpus)
        states = self._states(corpus.q_values) if self.abstraction is not None else None
        p = self.trees.probability(self.step_rows(corpus, states=states))
        episode = corpus.step_episode
        t = np.arange(corpus.n_steps) - corpus.offsets[:-1][episode]
        unseen = np.zeros(corpus.n_steps, dtype=np.int64)
        if self.abstraction is not None:
            unseen = unseen_so_far(states, corpus.offsets)
        extra = self.rule_statistics(p, corpus.q_values)
        return RiskCurves(episode, t, p, np.zeros_like(p), p.copy(), p.copy(), unseen, extra)

    def rule_statistics(self, p: np.ndarray, q_values: np.ndarray) -> dict[str, np.ndarray]:
        """The per-step statistics a rule may read besides P: the Q statistics, and the
        combination's value where the monitor has one (replay and online call this alike)."""
        statistics = q_statistics(q_values)
        if self.combination is not None:
            partner = statistics[self.combination.statistic]
            statistics[COMBINED] = self.combination.value(p, partner)
        return statistics

    def online(self, threshold: float | None = None, alarm_on_unseen: bool = False):
        from .online import OnlineBoostedMonitor

        return OnlineBoostedMonitor(self, threshold, alarm_on_unseen)

    def online_features(self) -> OnlineStepFeatures:
        return OnlineStepFeatures(self.feature_set, self.risk)

    # -- files ----------------------------------------------------------------------------
    def _contents(self) -> tuple[int, dict, dict[str, np.ndarray]]:
        arrays = self.trees.to_arrays("boost_")
        if self.abstraction is not None:
            arrays["vocabulary"] = self.abstraction.vocabulary
            arrays |= self.risk.to_arrays()
        extra = {}
        if self.combination is not None:
            extra["combined_with"] = self.combination.statistic
            arrays |= self.combination.to_arrays()
        return len(feature_names(self.info.n_actions, self.feature_set)), extra, arrays

    @classmethod
    def check_shapes(cls, header: dict, shapes: dict[str, tuple]) -> None:
        check_shapes(header, shapes, TRAINING_SETTINGS)

    @classmethod
    def from_file(cls, header: dict, arrays: dict) -> BoostedMonitor:
        check_boosted_file(header, arrays, TRAINING_SETTINGS)
        info = MonitorInfo(**header["info"])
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
        return cls(trees, info, abstraction, risk, combination=combination)


@dataclass(frozen=True)
class Design:
    """What the hybrid becomes on a corpus: which feature set its model uses, and which
    per-step statistic its rule thresholds ("probability": the model's P; COMBINED: P and a
    Q statistic together)."""

    feature_set: str
    statistic: str
    # The model on every step with scikit-learn's defaults (unweighted, 100 rounds, its own
    # early stopping) rather than this module's settings on sampled, weighted rows.
    every_step: bool = False


@dataclass
class Combination:
    """The model's P and one Q statistic on one scale, averaged: each value becomes the share
    of the fit episodes' safe-episode maxima of its own signal at or below it (how far into a
    safe episode's range it is; 1 beyond every safe episode's maximum). High when either signal
    is unusual for a safe episode, higher when both are. The model's maxima are of out-of-fold
    P, as a new episode's P will be; the rule's threshold on the result is calibrated after."""

    statistic: str  # the Q statistic's name (q_statistics)
    model_maxima: np.ndarray  # sorted, one per safe fit episode
    statistic_maxima: np.ndarray  # likewise

    @classmethod
    def fit(cls, p: np.ndarray, values: np.ndarray, statistic: str, fitting: Corpus):
        safe = ~fitting.unsafe
        return cls(
            statistic,
            np.sort(episode_maxima(p, fitting.offsets)[safe]),
            np.sort(episode_maxima(values, fitting.offsets)[safe]),
        )

    def value(self, p: np.ndarray, values: np.ndarray) -> np.ndarray:
        model = np.searchsorted(self.model_maxima, p, side="right") / len(self.model_maxima)
        own = np.searchsorted(self.statistic_maxima, values, side="right") / len(
            self.statistic_maxima
        )
        return (model + own) / 2

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "combined_model_maxima": self.model_maxima,
            "combined_statistic_maxima": self.statistic_maxima,
        }

    @classmethod
    def from_arrays(cls, statistic, arrays: dict) -> Combination:
        if statistic not in q_statistics(np.zeros((1, 2))):
            raise ValueError(f"unknown statistic {statistic!r} to combine with")
        maxima = [arrays.get("combined_model_maxima"), arrays.get("combined_statistic_maxima")]
        for values in maxima:
            if values is None or values.ndim != 1 or not len(values):
                raise ValueError("the combination needs two arrays of safe-episode maxima")
            if not (np.isfinite(values).all() and (np.diff(values) >= 0).all()):
                raise ValueError("the combination's maxima must be finite and sorted")
        return cls(statistic, *(values.astype(np.float64) for values in maxima))


def choose_design(
    fitting: Corpus,
    d: float,
    seed: int,
    rate: float,
    *,
    on_progress: Progress | None = None,
    step_rows: np.ndarray | None = None,
) -> tuple[Design, Combination | None]:
    """The design the fit episodes support, and its Combination when it is the default one.

    Candidates, in order of simplicity: a single Q statistic (the Q-gap or max Q, either
    sign), the model on the step features, one HistGradientBoostingClassifier with
    scikit-learn's defaults on every step's step features, the model on all the hybrid's
    features (at level d), and the default: the step model combined with the statistic that
    warns best alone. Models are judged on out-of-fold scores, each design by its expected
    lead at the budget (`episode_leads`); another design replaces the default only beyond
    `replacement_margin` (docs/monitors.md says why). The calibration episodes take no part."""
    if min(fitting.unsafe.sum(), (~fitting.unsafe).sum()) < SELECTION_FOLDS:
        return Design(STEP, STATISTIC), None
    report = on_progress or ignore
    if step_rows is None:
        step_rows = step_features(fitting.q_values, fitting.offsets, STEP)
    statistics = q_statistics(fitting.q_values)
    options = {Design(STEP, name): values for name, values in statistics.items()}
    models = (Design(STEP, STATISTIC), Design(STEP, STATISTIC, every_step=True))
    for position, design in enumerate((*models, Design(HYBRID, STATISTIC))):
        label = describe(design)
        before = position * SELECTION_FOLDS

        def fold_starts(k: int, label=label, before=before) -> None:
            doing = f"judging the {label}, fold {k + 1} of {SELECTION_FOLDS}"
            report("design", before + k, DESIGN_UNITS, doing)

        rows = step_rows if design.feature_set == STEP else None
        options[design] = _out_of_fold(
            fitting, d, design, seed, step_rows=rows, on_fold_start=fold_starts
        )
    leads = {design: episode_leads(values, fitting, rate) for design, values in options.items()}
    partner = max(statistics, key=lambda name: leads[Design(STEP, name)].mean())
    step_p = options[Design(STEP, STATISTIC)]
    combination = Combination.fit(step_p, statistics[partner], partner, fitting)
    default = Design(STEP, COMBINED)
    leads[default] = episode_leads(combination.value(step_p, statistics[partner]), fitting, rate)
    design = hedged_choice(default, leads)
    return design, combination if design == default else None


def describe(design: Design) -> str:
    """A design in words, for progress lines."""
    model = "step model" if design.feature_set == STEP else "model on all features"
    if design.every_step:
        model += " on every step (scikit-learn's defaults)"
    if design.statistic == STATISTIC:
        return model
    if design.statistic == COMBINED:
        return f"{model} combined with a Q statistic"
    return f"threshold on {design.statistic}"


def hedged_choice(default, leads: dict[Design, np.ndarray]) -> Design:
    """`default` unless other keys' leads beat its lead by more than `replacement_margin`
    standard errors; then the simplest of those (`one_standard_error_choice`)."""
    margin = replacement_margin(len(leads) - 1)
    better = {
        key: lead
        for key, lead in leads.items()
        if key != default and not _beats_by_at_most(lead, leads[default], margin)
    }
    return one_standard_error_choice(better) if better else default


def replacement_margin(alternatives: int) -> float:
    """Standard errors by which one of `alternatives` designs must beat the default to replace
    it. One alternative: one error (a design no better than the default passes by noise about
    16% of the time). Against several, the best of them passes by noise far more often (six
    independent ones: about 65%), so the margin grows until the chance that any of them does
    is that same 16% (Sidak's correction)."""
    normal = NormalDist()
    return normal.inv_cdf(normal.cdf(1.0) ** (1 / max(alternatives, 1)))


def episode_leads(values: np.ndarray, fitting: Corpus, rate: float) -> np.ndarray:
    """Per unsafe episode: the % of it left at the alarm of the rule calibrated on `fitting`
    (0 when missed)."""
    maxima = episode_maxima(values, fitting.offsets)
    tau = conformal_threshold(maxima[~fitting.unsafe], rate)
    return share_left(values, fitting.offsets, tau)[fitting.unsafe]


def one_standard_error_choice(leads: dict[Design, np.ndarray]) -> Design:
    """The first key (in order of preference) whose mean lead is within one standard error of
    the best's, the error of their paired difference over the same episodes."""
    best = max(leads, key=lambda key: leads[key].mean())
    for key, lead in leads.items():
        if _beats_by_at_most(leads[best], lead):
            return key
    return best


def _beats_by_at_most(lead: np.ndarray, other: np.ndarray, errors: float = 1.0) -> bool:
    """Whether `lead` beats `other` by at most `errors` standard errors of their paired
    difference (or not at all)."""
    difference = lead - other
    error = difference.std(ddof=1) / np.sqrt(len(difference)) if len(difference) > 1 else 0.0
    return difference.mean() <= errors * error


def _out_of_fold(
    fitting: Corpus,
    d: float | None,
    design: Design,
    seed: int,
    *,
    step_rows: np.ndarray | None = None,
    on_fold_start: Callable[[int], None] | None = None,
) -> np.ndarray:
    """Per step of `fitting`: P from a model fitted on the other folds (its early-stopping
    probe: the designs are compared, not kept). Step rows, when given, are shared."""
    folds = StratifiedKFold(SELECTION_FOLDS, shuffle=True, random_state=seed)
    out = np.empty(fitting.n_steps)
    for k, (inside, outside) in enumerate(
        folds.split(np.zeros(fitting.n_episodes), fitting.unsafe)
    ):
        (on_fold_start or ignore)(k)
        rows = None if step_rows is None else step_rows[_episode_steps(fitting.offsets, inside)]
        model, fitted = BoostedMonitor._fit_model(
            fitting.subset(inside), d, design, seed, rows=rows, refit=False
        )
        steps = _episode_steps(fitting.offsets, outside)
        if step_rows is not None and design.feature_set == STEP:
            scored = step_rows[steps]
        else:
            scored = model.step_rows(fitting.subset(outside))
        out[steps] = fitted.probability(scored)
    return out


def _episode_steps(offsets: np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """The step indices of these episodes, in their order."""
    starts, lengths = offsets[:-1][episodes], np.diff(offsets)[episodes]
    within = np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    return np.repeat(starts, lengths) + within


def _fit_sampled(corpus: Corpus, rows: np.ndarray, rng, seed: int, *, refit: bool) -> BoostedFit:
    """This module's model: up to ROWS_PER_EPISODE steps of each episode, weighted."""
    picked = _sample_prefixes(corpus.offsets, rng)
    episode = corpus.step_episode[picked]
    labels = corpus.unsafe[episode]
    # Every step of every episode counts once (a sampled row stands for length/k steps),
    # so at each t the classes weigh what the episodes still running at t weigh. Giving
    # each episode one unit instead would overweight the early steps of short (unsafe)
    # episodes, and every episode's start would look risky. Classes are balanced overall.
    lengths = corpus.lengths[episode]
    sampled = np.bincount(episode, minlength=corpus.n_episodes)[episode]
    steps = lengths / sampled
    unsafe_steps = steps[labels].sum() / steps.sum()
    weights = steps * np.where(labels, 0.5 / unsafe_steps, 0.5 / (1 - unsafe_steps))
    return _boost(rows[picked], labels, weights, episode, corpus=corpus, seed=seed, refit=refit)


def _boost(rows, labels, weights, episode, *, corpus: Corpus, seed: int, refit: bool = True):
    """Boosting with as many trees as help on held-out episodes: a stratified fifth of the
    episodes is set aside, the round count with the lowest weighted log-loss on them is kept,
    and (refit) the model is fitted again on all rows with that count. (sklearn's own early
    stopping holds out rows, not episodes, and an episode's rows are alike: it would stop
    too late.)"""
    unsafe = corpus.unsafe
    validation = None
    if min(unsafe.sum(), (~unsafe).sum()) >= 5:
        _, outer = corpus.split(0.2, seed)
        validation = np.isin(episode, outer)
    return fit_boosted(
        rows,
        labels,
        weights,
        BOOSTING,
        seed=seed,
        validation=validation,
        min_rounds=MIN_ROUNDS,
        refit=refit,
    )


def _cross_fitted_rows(corpus: Corpus, states, n_states: int, rng) -> np.ndarray:
    """Hybrid rows of every step, each fold's state risks estimated on the other folds."""
    fold = rng.permutation(corpus.n_episodes) % RISK_FOLDS
    rows = None
    for k in range(RISK_FOLDS):
        inside, outside = np.flatnonzero(fold == k), np.flatnonzero(fold != k)
        if not len(inside):
            continue
        others = corpus.subset(outside)
        risk = StateRisk.fit(
            np.concatenate([states[corpus.episode_slice(e)] for e in outside]),
            others.offsets,
            others.unsafe,
            n_states,
        )
        part = corpus.subset(inside)
        part_states = np.concatenate([states[corpus.episode_slice(e)] for e in inside])
        part_rows = step_features(part.q_values, part.offsets, HYBRID, part_states, risk=risk)
        if rows is None:
            rows = np.empty((corpus.n_steps, part_rows.shape[1]))
        steps = np.concatenate(
            [np.arange(corpus.offsets[e], corpus.offsets[e + 1]) for e in inside]
        )
        rows[steps] = part_rows
    return rows


def _sample_prefixes(offsets: np.ndarray, rng) -> np.ndarray:
    """Step indices: up to ROWS_PER_EPISODE distinct steps of each episode, uniformly."""
    picked = []
    for start, stop in zip(offsets[:-1], offsets[1:], strict=True):
        n = stop - start
        k = min(n, ROWS_PER_EPISODE)
        picked.append(start + np.sort(rng.choice(n, size=k, replace=False)))
    return np.concatenate(picked)


def _gain_shares(gain: np.ndarray, names: list[str]) -> dict[str, float]:
    """Each feature's share of the total split gain over all trees."""
    total = gain.sum() or 1.0
    return {name: float(g / total) for name, g in zip(names, gain, strict=True)}
