"""Fitting the hybrid's boosted trees as cheaply as the rows allow.

Two costs dominated a fit with scikit-learn as it comes (profiled on the sample logs):
- Binning. With sample weights, HistGradientBoosting finds each feature's 255 bin edges by one
  weighted percentile each, every one a full sort of the column: most of a fit's time. Here the
  edges come from one sort per feature (`QuantileBins`), the rows are replaced by their bin
  index, and the fitted thresholds are mapped back to feature values, so the stored trees read
  raw features and predict exactly what the model predicts on the binned rows.
- Rounds. The number of boosting rounds is chosen on held-out episodes; the held-out loss is
  followed during the fit (sklearn's early stopping on a validation set we give it) instead of
  fitting every round and scoring each afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING

import numpy as np
from threadpoolctl import ThreadpoolController

from .boosting import BoostedTrees
from .prebinned import prebinned_classifier

if TYPE_CHECKING:
    from sklearn.ensemble import HistGradientBoostingClassifier

MAX_BINS = 255  # sklearn's most for non-missing values
# Below this many rows a boosting round is mostly fixed cost, and a second OpenMP thread only
# adds waiting: on 2 cores one thread is as fast as two up to ~100,000 rows, and beside a busy
# core 2-3x faster (a spinning thread descheduled stalls every round); two win from ~400,000
# rows on an idle machine (benchmarks/README.md).
ONE_THREAD_BELOW_ROWS = 100_000
# A probe that only judges a design (refit=False: nothing keeps it) boosts in steps twice as
# long, up to half the rounds: the reach of the model's own 200 rounds at 0.1, at half the
# trees to grow and to score (a round costs ~1 ms whatever the rows at these sizes).
JUDGING_PROBE = {"learning_rate": 0.2, "max_iter": 100}
# Rounds without improvement before the held-out loss is taken to have turned: the model's, and
# a probe's in its steps twice as long (the same reach, half the rounds grown past the best)
PATIENCE = 20
JUDGING_PATIENCE = PATIENCE // 2
JUDGING_DEFAULTS = {"learning_rate": 0.2, "max_iter": 50}  # of sklearn's 0.1 and 100


@dataclass
class QuantileBins:
    """Per feature, increasing edges: a value's bin is the number of edges below it, so
    `bin <= k` holds exactly when `value <= edges[k]`."""

    edges: list[np.ndarray]

    @classmethod
    def fit(cls, rows: np.ndarray, weights: np.ndarray, max_bins: int = MAX_BINS) -> QuantileBins:
        """Midpoints of the distinct values where a feature has at most `max_bins`, else its
        weighted quantiles at 1/max_bins, 2/max_bins, ... (duplicates dropped)."""
        edges = []
        for column in np.asarray(rows, dtype=np.float64).T:
            order = np.argsort(column, kind="stable")
            edges.append(_edges_of_sorted(column[order], weights[order], max_bins))
        return cls(edges)

    @classmethod
    def fit_transform(
        cls,
        rows: np.ndarray,
        weights: np.ndarray,
        max_bins: int = MAX_BINS,
        *,
        known: tuple[QuantileBins, np.ndarray] | None = None,
    ) -> tuple[QuantileBins, np.ndarray]:
        """(the bins `fit` finds, `rows` transformed by them). Each feature's bins come from
        its sorted values, and so do its rows' bin indices: sorted needles search several
        times faster than the same values in row order (`transform`). `known`: this call's
        result for the rows' first columns (the same rows and weights), not computed again."""
        rows = np.asarray(rows, dtype=np.float64)
        edges, binned = [], np.empty_like(rows)
        if known is not None:
            edges = list(known[0].edges)
            binned[:, : len(edges)] = known[1]
        done = len(edges)
        for j, column in enumerate(rows.T[done:], start=done):
            order = np.argsort(column, kind="stable")
            values = column[order]
            edges.append(_edges_of_sorted(values, weights[order], max_bins))
            binned[order, j] = np.searchsorted(edges[-1], values, side="left")
        return cls(edges), binned

    def transform(self, rows: np.ndarray) -> np.ndarray:
        rows = np.asarray(rows, dtype=np.float64)
        binned = np.empty_like(rows)
        for j, edges in enumerate(self.edges):
            binned[:, j] = np.searchsorted(edges, rows[:, j], side="left")
        return binned

    def raw_thresholds(self, features: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
        """The feature values equivalent to splits `bin <= threshold` on binned rows (sklearn
        splits integer bins at midpoints, so the floor is the last bin that goes left)."""
        last_left = np.floor(thresholds).astype(np.int64)
        out = np.empty(len(thresholds))
        for feature in np.unique(features):
            at = features == feature
            out[at] = self.edges[feature][last_left[at]]
        return out


def _edges_of_sorted(values: np.ndarray, weights: np.ndarray, max_bins: int) -> np.ndarray:
    """One feature's edges (QuantileBins.fit) from its values sorted, their weights in that
    order."""
    distinct = _distinct_of_sorted(values)
    if len(distinct) <= max_bins:
        return (distinct[:-1] + distinct[1:]) / 2
    cumulative = np.cumsum(weights)
    targets = cumulative[-1] * np.arange(1, max_bins) / max_bins
    positions = np.minimum(np.searchsorted(cumulative, targets), len(values) - 1)
    return _distinct_of_sorted(values[positions])


def _distinct_of_sorted(values: np.ndarray) -> np.ndarray:
    """np.unique of values already sorted, without sorting them again."""
    if not len(values):
        return values
    return values[np.concatenate([[True], values[1:] != values[:-1]])]


@dataclass
class BoostedFit:
    trees: BoostedTrees
    rounds: int
    gain: np.ndarray  # per feature, the split gain summed over all trees
    model: HistGradientBoostingClassifier  # fitted on binned rows, its first `rounds` trees
    bins: QuantileBins | None  # None: fitted on the rows as they are

    def probability(self, rows: np.ndarray) -> np.ndarray:
        """P(unsafe) by sklearn's compiled predictor: the same values as `trees.probability`
        up to rounding, several times faster on many rows. For scores nothing stores (the
        design choice's); a monitor's rule and replay read `trees`, bit for bit."""
        binned = rows if self.bins is None else self.bins.transform(rows)
        with _threads_for(binned):  # a second thread that waits for a core stalls each tree
            return self.model.predict_proba(binned)[:, 1]


def fit_boosted(
    rows: np.ndarray,
    labels: np.ndarray,
    weights: np.ndarray,
    params: dict,
    *,
    seed: int,
    validation: np.ndarray | None = None,
    min_rounds: int = 1,
    patience: int | None = None,
    refit: bool = True,
    known_bins: tuple[QuantileBins, np.ndarray] | None = None,
) -> BoostedFit:
    """Boosted trees on `rows`. With `validation` (a boolean mask of rows set aside, whole
    episodes), the round count is the one with the lowest weighted log-loss on them, found by
    stopping `patience` rounds after the last improvement (default PATIENCE, a probe's
    JUDGING_PATIENCE); with `refit` the model is then fitted again on every row with that many
    rounds, else the model fitted without the validation rows is kept: a probe that judges a
    design, which nothing stores, boosted with `params` updated by JUDGING_PROBE. `known_bins`:
    QuantileBins.fit_transform of the rows' first columns with these weights, where known."""
    with _threads_for(rows):
        return _fit_boosted(
            rows,
            labels,
            weights,
            params,
            seed=seed,
            validation=validation,
            min_rounds=min_rounds,
            patience=patience,
            refit=refit,
            known_bins=known_bins,
        )


def _fit_boosted(
    rows, labels, weights, params, *, seed, validation, min_rounds, patience, refit, known_bins
):
    bins, binned = QuantileBins.fit_transform(rows, weights, known=known_bins)
    if not refit:  # a probe that judges a design and is kept by nothing
        params = params | JUDGING_PROBE
    if patience is None:
        patience = PATIENCE if refit else JUDGING_PATIENCE
    classifier = prebinned_classifier()  # the rows are bin indices: not binned again
    model = classifier(**params, random_state=seed)
    rounds = params["max_iter"]
    if validation is not None:
        inside = ~validation
        probe = classifier(
            **(params | {"early_stopping": True, "n_iter_no_change": patience, "tol": 0.0}),
            random_state=seed,
        )
        probe.fit(
            binned[inside],
            labels[inside],
            sample_weight=weights[inside],
            X_val=binned[validation],
            y_val=labels[validation],
            sample_weight_val=weights[validation],
        )
        # validation_score_[k]: minus the held-out loss after k rounds (k = 0: none yet).
        rounds = max(min_rounds, int(np.argmax(probe.validation_score_[1:])) + 1)
        if not refit:
            return _result(probe, bins, rounds)
        model.set_params(max_iter=rounds)
    model.fit(binned, labels, sample_weight=weights)
    return _result(model, bins, rounds)


def fit_with_defaults(
    rows: np.ndarray, labels: np.ndarray, seed: int, *, probe: bool = False
) -> BoostedFit:
    """One HistGradientBoostingClassifier with scikit-learn's defaults on these rows, unweighted
    (sklearn's binning is fast without weights; its early stopping holds out random rows).
    A `probe` (one that only judges the design) boosts in steps twice as long, up to half the
    rounds (JUDGING_DEFAULTS)."""
    # scikit-learn here, not at the top: --help describes the model without it
    from sklearn.ensemble import HistGradientBoostingClassifier

    model = HistGradientBoostingClassifier(random_state=seed, **(JUDGING_DEFAULTS if probe else {}))
    with _threads_for(rows):
        model.fit(rows, labels)
    return _result(model, None, len(model._predictors))


def _threads_for(rows: np.ndarray):
    """OpenMP's threads for a fit on these rows: one below ONE_THREAD_BELOW_ROWS, else all."""
    return _controller().limit(
        limits=1 if len(rows) < ONE_THREAD_BELOW_ROWS else None, user_api="openmp"
    )


@cache
def _controller() -> ThreadpoolController:
    """The process's thread pools, found once: `threadpool_limits` looks for them at every
    call (~14 ms; a fit makes a dozen), a controller's `limit` does not (~30 us). Made at
    first use, after scikit-learn's import has loaded its OpenMP runtime."""
    return ThreadpoolController()


def _result(model, bins: QuantileBins | None, rounds: int) -> BoostedFit:
    del model._predictors[rounds:]  # the rounds past the best (early stopping's patience)
    trees = BoostedTrees.from_sklearn(model, None if bins is None else bins.raw_thresholds)
    gain = np.zeros(model.n_features_in_)
    for predictors in model._predictors:
        nodes = predictors[0].nodes
        inner = nodes["is_leaf"] == 0
        np.add.at(gain, nodes["feature_idx"][inner], nodes["gain"][inner])
    return BoostedFit(trees, rounds, gain, model, bins)
