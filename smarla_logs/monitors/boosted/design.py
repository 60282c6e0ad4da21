"""The hybrid's design choice: what the boosted model becomes on a corpus, judged out-of-fold.

The candidates (a single Q statistic, the step model on sampled rows or on every step, the model
on all features, and the default: the step model combined with the best statistic) are compared
by their lead at the budget on the fit episodes; another design replaces the default only beyond
the noise of so many comparisons (`replacement_margin`; docs/monitors.md says why). The model
itself is fitted in model.py, which hands its fit in (`fit_model`: model.py imports this
module, so this one does not import it)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from ...base.callbacks import ignore
from ...corpus import Corpus, episode_steps
from ..interface import Progress
from ..rule.calibration import conformal_threshold, episode_maxima, share_left
from .step_features import HYBRID, STEP, q_statistics, step_features

SELECTION_FOLDS = 2
# The designs are judged on a sample of whole fit episodes, every unsafe one kept
# (`judging_sample`): a tenth of their steps, at least JUDGING_STEPS (all of them below that).
# A fold's fit costs its rows and its rounds; judged on all of them in 3 folds, the choice cost
# more than the chosen design's own fit, and grew with the corpus (issue 50).
JUDGING_STEPS = 30_000
JUDGING_SHARE = 0.1
STATISTIC = "probability"  # no tree spread here: the bounds equal P
COMBINED = "combined"  # the rule's statistic when it reads a Combination
DESIGN_UNITS = 3 * SELECTION_FOLDS + 1  # three models judged fold by fold, then the chosen one
# BoostedMonitor._fit_model: (corpus, d, design, seed, *, rows, refit) -> (monitor, its fit)
FitModel = Callable[..., tuple]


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
    fit_model: FitModel,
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
    fitting, step_rows = judging_sample(fitting, step_rows, seed)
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
            fitting, d, design, seed, fit_model, step_rows=rows, on_fold_start=fold_starts
        )
    leads = {design: episode_leads(values, fitting, rate) for design, values in options.items()}
    partner = max(statistics, key=lambda name: leads[Design(STEP, name)].mean())
    step_p = options[Design(STEP, STATISTIC)]
    combination = Combination.fit(step_p, statistics[partner], partner, fitting)
    default = Design(STEP, COMBINED)
    leads[default] = episode_leads(combination.value(step_p, statistics[partner]), fitting, rate)
    design = hedged_choice(default, leads)
    return design, combination if design == default else None


def judging_steps(fit_steps: int) -> int:
    """How many of `fit_steps` steps of fit episodes the designs are judged on."""
    return min(fit_steps, max(JUDGING_STEPS, int(JUDGING_SHARE * fit_steps)))


def judging_sample(fitting: Corpus, step_rows: np.ndarray, seed: int):
    """(the episodes the designs are judged on, their step rows): all of `fitting` where it
    holds at most `judging_steps`; else a sample of whole episodes of that many steps at
    most, stratified by label: every unsafe episode (a random share of them where their
    steps pass half the budget) and safe ones, drawn at random, to fill the rest (at least
    SELECTION_FOLDS of each). A design is judged by its lead over the unsafe episodes, so
    they are all kept; the safe ones set each design's threshold."""
    budget = judging_steps(fitting.n_steps)
    if fitting.n_steps <= budget:
        return fitting, step_rows
    rng = np.random.default_rng(seed)
    unsafe = _draw(rng, np.flatnonzero(fitting.unsafe), fitting.lengths, budget // 2)
    rest = budget - int(fitting.lengths[unsafe].sum())
    safe = _draw(rng, np.flatnonzero(~fitting.unsafe), fitting.lengths, rest)
    chosen = np.sort(np.concatenate([unsafe, safe]))
    return fitting.subset(chosen), step_rows[episode_steps(fitting.offsets, chosen)]


def _draw(rng, episodes: np.ndarray, lengths: np.ndarray, steps: int) -> np.ndarray:
    """Episodes drawn at random while their steps fit in `steps` (SELECTION_FOLDS at least)."""
    order = rng.permutation(episodes)
    fitting = int(np.searchsorted(np.cumsum(lengths[order]), steps, side="right"))
    return order[: max(SELECTION_FOLDS, fitting)]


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
    fit_model: FitModel,
    *,
    step_rows: np.ndarray | None = None,
    on_fold_start: Callable[[int], None] | None = None,
) -> np.ndarray:
    """Per step of `fitting`: P from a model fitted on the other folds (its early-stopping
    probe: the designs are compared, not kept). Step rows, when given, are shared."""
    # scikit-learn here, not at the top: --help describes the model without it
    from sklearn.model_selection import StratifiedKFold

    folds = StratifiedKFold(SELECTION_FOLDS, shuffle=True, random_state=seed)
    out = np.empty(fitting.n_steps)
    for k, (inside, outside) in enumerate(
        folds.split(np.zeros(fitting.n_episodes), fitting.unsafe)
    ):
        (on_fold_start or ignore)(k)
        rows = None if step_rows is None else step_rows[episode_steps(fitting.offsets, inside)]
        model, fitted = fit_model(fitting.subset(inside), d, design, seed, rows=rows, refit=False)
        steps = episode_steps(fitting.offsets, outside)
        if step_rows is not None and design.feature_set == STEP:
            scored = step_rows[steps]
        else:
            scored = model.step_rows(fitting.subset(outside))
        out[steps] = fitted.probability(scored)
    return out
