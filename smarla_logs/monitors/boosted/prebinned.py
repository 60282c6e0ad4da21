"""scikit-learn's boosting on rows this package has already binned, without binning them again.

`QuantileBins` (boost_fit.py) hands HistGradientBoosting each row as its bin indices (whole
numbers below MAX_BINS). scikit-learn bins whatever it is given: per column a sort for the
distinct values, their midpoints as thresholds, and a binary search of every value, the
training rows' and the validation rows' (~20% of a probe's fit at 14,000 rows, benchmarks/
README.md). For whole numbers that binning is a rank: a value's bin is the number of distinct
training values below it. `PreBinnedClassifier` computes the same thresholds and bins from one
count per column and a lookup table, so the fit is scikit-learn's to the last bit
(tests/test_boost_fit.py compares the trees); where scikit-learn would bin something else (rows
it would subsample to find its thresholds, values that are not bin indices), it bins as ever.

It overrides a private method (`_bin_data`, scikit-learn 1.7-1.9: the versions pyproject.toml
allows), as compiled_trees.py reads its private predictor.
"""

from __future__ import annotations

from functools import cache

import numpy as np

CODES = 256  # the values a bin index may take (scikit-learn's last one marks a missing value)


@cache
def prebinned_classifier() -> type:
    """The HistGradientBoostingClassifier that takes rows of bin indices as they are (made at
    first use: scikit-learn is imported only by a fit)."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    class PreBinnedClassifier(HistGradientBoostingClassifier):
        def _bin_data(self, X, *args, is_training_data, **kwargs):
            if is_training_data:
                self._bin_lookup = _fit_lookup(self._bin_mapper, X, *args)
            if self._bin_lookup is None:  # binned by scikit-learn: its own transform
                return super()._bin_data(X, *args, is_training_data=is_training_data, **kwargs)
            binned = _look_up(self._bin_lookup, X)
            # scikit-learn fits on columns (F order) and predicts on rows (C order)
            return np.asfortranarray(binned) if is_training_data else binned

    return PreBinnedClassifier


def _fit_lookup(mapper, X: np.ndarray, sample_weight=None) -> np.ndarray | None:
    """Per column, the bin scikit-learn's `mapper` would give each code (CODES x columns),
    with the mapper fitted as its own fit would leave it; None where its own fit must run."""
    codes = _codes(X)
    if codes is None or (mapper.subsample is not None and len(X) > mapper.subsample):
        return None
    counted = codes if sample_weight is None else codes[np.asarray(sample_weight) != 0]
    n_columns = X.shape[1]
    # scikit-learn's thresholds: midpoints of each column's distinct values (zero-weight rows
    # ignored), at most mapper.n_bins - 1 of them, so no quantiles are taken
    flat = (counted + CODES * np.arange(n_columns)).ravel()
    present = np.bincount(flat, minlength=CODES * n_columns).reshape(n_columns, CODES) > 0
    if present.sum(axis=1).max(initial=0) > mapper.n_bins - 1:
        return None
    lookup = np.empty((CODES, n_columns), dtype=np.uint8)
    thresholds = []
    every_code = np.arange(CODES, dtype=np.float64)
    for j in range(n_columns):
        distinct = np.flatnonzero(present[j]).astype(np.float64)
        midpoints = (distinct[:-1] + distinct[1:]) * 0.5
        thresholds.append(midpoints)
        # scikit-learn's search: the number of thresholds below the value
        lookup[:, j] = np.searchsorted(midpoints, every_code, side="left")
    mapper.is_categorical_ = np.zeros(n_columns, dtype=np.uint8)
    mapper.missing_values_bin_idx_ = mapper.n_bins - 1
    mapper.bin_thresholds_ = thresholds
    mapper.n_bins_non_missing_ = np.array([len(t) + 1 for t in thresholds], dtype=np.uint32)
    return lookup


def _look_up(lookup: np.ndarray, X: np.ndarray) -> np.ndarray:
    codes = _codes(X)
    if codes is None:
        raise ValueError("rows to bin by a pre-binned fit must hold bin indices")
    return lookup[codes, np.arange(X.shape[1])]


def _codes(X: np.ndarray) -> np.ndarray | None:
    """X's values as integer codes, or None where some value is not a whole number in
    [0, CODES - 1) (NaN included)."""
    codes = X.astype(np.intp)
    if not len(codes):
        return codes
    if codes.min() < 0 or codes.max() >= CODES - 1 or not np.array_equal(codes, X):
        return None
    return codes
