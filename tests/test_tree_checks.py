"""Boosted trees checked against what their fit's settings can grow (monitors/tree_checks.py);
the forged files themselves are tests/forge_boosted.py's, run by test_reliability.py."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.ensemble import HistGradientBoostingClassifier
from threadpoolctl import threadpool_limits

from smarla_logs.monitors.boosted.boosting import BoostedTrees
from smarla_logs.monitors.boosted.model import BOOSTING, TRAINING_SETTINGS
from smarla_logs.monitors.boosted.tree_checks import TreeLimits, check_tree_shapes, check_trees


def test_limits_follow_the_settings() -> None:
    defaults = TreeLimits.of_settings(TRAINING_SETTINGS["every step"])
    assert (defaults.trees, defaults.leaves, defaults.depth, defaults.nodes) == (100, 31, 30, 61)
    sampled = TreeLimits.of_settings(TRAINING_SETTINGS["prefixes"])
    assert (sampled.trees, sampled.leaves, sampled.depth) == (BOOSTING["max_iter"], 31, 5)
    assert TreeLimits.of_settings({"max_leaf_nodes": None, "max_depth": 3}).nodes == 15
    with pytest.raises(ValueError, match="bound neither"):
        TreeLimits.of_settings({"max_leaf_nodes": None})


def fitted_arrays(**settings) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(4000, 5))
    labels = rows[:, 0] * rows[:, 1] + rng.normal(0, 0.3, 4000) > 0
    with threadpool_limits(limits=1, user_api="openmp"):  # a second thread only waits here
        model = HistGradientBoostingClassifier(random_state=0, **settings).fit(rows, labels)
    return BoostedTrees.from_sklearn(model).to_arrays("boost_")


def test_trees_a_fit_grows_pass_and_deeper_ones_do_not() -> None:
    defaults = TreeLimits.of_settings({})
    deep = fitted_arrays(max_iter=10)  # sklearn's defaults: no depth limit
    check_trees(deep, "boost_", limits=defaults, n_features=5)
    assert deep["boost_scalars"][1] > 5  # so the prefixes' settings could not have grown it
    with pytest.raises(ValueError, match="deeper than the fit's 5 levels"):
        check_trees(deep, "boost_", limits=TreeLimits.of_settings(BOOSTING), n_features=5)
    check_trees(fitted_arrays(**BOOSTING), "boost_", limits=TreeLimits.of_settings(BOOSTING),
                n_features=5)  # fmt: skip
    with pytest.raises(ValueError, match="features the monitor does not have"):
        check_trees(deep, "boost_", limits=defaults, n_features=2)


def chain(n_nodes: int) -> dict[str, np.ndarray]:
    """One tree: inner node 2k splits into leaf 2k+1 and node 2k+2; the last node a leaf."""
    index = np.arange(n_nodes)
    inner = (index % 2 == 0) & (index < n_nodes - 1)
    return {
        "boost_feature": np.zeros((1, n_nodes), np.int64),
        "boost_threshold": np.where(inner, 0.5, 0.0)[None],
        "boost_left": np.where(inner, index + 1, index)[None],
        "boost_right": np.where(inner, index + 2, index)[None],
        "boost_value": np.where(inner, 0.0, 0.1)[None],
        "boost_scalars": np.array([0.0, inner.sum()], np.float64),
    }


def test_a_chain_passes_only_where_the_settings_allow_its_depth() -> None:
    check_trees(chain(61), "boost_", limits=TreeLimits.of_settings({}), n_features=1)
    with pytest.raises(ValueError, match="deeper than"):
        check_trees(chain(61), "boost_", limits=TreeLimits.of_settings(BOOSTING), n_features=1)
    with pytest.raises(ValueError, match="more than the 61"):
        check_trees(chain(63), "boost_", limits=TreeLimits.of_settings({}), n_features=1)
    with pytest.raises(ValueError, match="20000001 nodes"):  # from the shapes alone
        check_tree_shapes(
            {name: (1, 20_000_001) for name in ("feature", "threshold", "left", "right", "value")}
            | {"scalars": (2,)},
            TreeLimits.of_settings({}),
        )
