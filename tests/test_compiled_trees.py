"""The boosted trees by scikit-learn's compiled predictor give the numpy walk's P bit for bit:
on monitors fitted on the samples, and on the edges (NaN and infinite features, values equal
to thresholds, trees that are one leaf, walks cut at the stored depth, arrays that are not
trees)."""

from __future__ import annotations

import numpy as np
import pytest
from repo_paths import SAMPLES
from scipy.special import expit
from sklearn.ensemble import HistGradientBoostingClassifier

from smarla_logs.corpus import load_corpus
from smarla_logs.monitors import load_monitor
from smarla_logs.monitors.boosted.boost_fit import fit_with_defaults
from smarla_logs.monitors.boosted.boosting import BoostedTrees
from smarla_logs.monitors.boosted.compiled_trees import compile_trees
from smarla_logs.monitors.boosted.model import BoostedMonitor
from smarla_logs.monitors.boosted.step_features import HYBRID, STEP, step_features


def assert_same_bits(trees: BoostedTrees, rows: np.ndarray) -> None:
    """The compiled predictor is used and its scores are the walk's, bit for bit."""
    compiled = compile_trees(trees)
    assert compiled is not None
    walked = trees.walked_raw_scores(rows)
    scores = compiled.raw_scores(rows)
    assert scores.view(np.int64).tolist() == walked.view(np.int64).tolist()
    assert (trees.probability(rows) == expit(walked)).all()  # what replay calls


def test_sample_monitors_score_the_walks_bits(tmp_path) -> None:
    train = load_corpus([SAMPLES / "cartpole" / "train"]).subset(range(240))
    test = load_corpus([SAMPLES / "cartpole" / "test"]).subset(range(60))
    unsafe = train.unsafe[train.step_episode]
    step_rows = step_features(train.q_values, train.offsets, STEP)
    deep = fit_with_defaults(step_rows, unsafe, seed=0).trees  # the default design's model
    assert deep.max_depth >= 8
    assert_same_bits(deep, step_features(test.q_values, test.offsets, STEP))
    hybrid = BoostedMonitor.fit(train, d=1.0, feature_set=HYBRID, choose=False, seed=1)
    hybrid.save(tmp_path / "hybrid.npz")
    loaded = load_monitor(tmp_path / "hybrid.npz")
    rows = loaded.step_rows(test)
    assert_same_bits(loaded.trees, rows)
    curves = loaded.risk_curves(test)
    assert (curves.p == expit(loaded.trees.walked_raw_scores(rows))).all()


def test_missing_values_ties_and_infinities_go_where_the_walk_goes() -> None:
    rng = np.random.default_rng(3)
    rows = rng.normal(size=(4000, 5))
    rows[rng.random(rows.shape) < 0.1] = np.nan  # sklearn learns a side for missing values
    labels = np.nan_to_num(rows[:, 0]) + np.isnan(rows[:, 1]) + rng.normal(0, 0.5, 4000) > 0.5
    model = HistGradientBoostingClassifier(max_iter=30, max_depth=6, random_state=0)
    trees = BoostedTrees.from_sklearn(model.fit(rows, labels))
    inner = trees.left != np.arange(trees.feature.shape[1])
    fresh = rng.normal(size=(3000, 5))
    # Every split's own threshold as its feature's value, and the floats either side of it.
    ties = np.repeat(fresh[:1], inner.sum() * 3, axis=0)
    split = trees.threshold[inner]
    sides = np.concatenate([split, np.nextafter(split, -np.inf), np.nextafter(split, np.inf)])
    ties[np.arange(len(ties)), np.tile(trees.feature[inner], 3)] = sides
    odd = rng.choice([np.nan, np.inf, -np.inf, 0.0, -0.0], size=(1000, 5))
    assert_same_bits(trees, np.concatenate([fresh, ties, odd, rows[:1000]]))


def hand_made(left, right, value, max_depth, feature=None, threshold=None) -> BoostedTrees:
    left, right = np.array(left), np.array(right)
    feature = np.zeros_like(left) if feature is None else np.array(feature)
    threshold = np.zeros(left.shape) if threshold is None else np.array(threshold, dtype=float)
    return BoostedTrees(feature, threshold, left, right, np.array(value, float), 0.25, max_depth)


def test_one_leaf_trees_cut_walks_and_no_trees() -> None:
    rows = np.random.default_rng(5).normal(size=(2000, 2))
    # Depth 0: every tree is its root, a leaf.
    assert_same_bits(hand_made([[0], [0]], [[0], [0]], [[0.5], [-1.5]], 0), rows)
    # A root split above two leaves, one tree padded beside a one-leaf tree.
    left, right = [[1, 1, 2], [0, 1, 2]], [[2, 1, 2], [0, 1, 2]]
    value = [[0.0, 0.75, -0.5], [0.125, 0.0, 0.0]]
    assert_same_bits(hand_made(left, right, value, 1, threshold=[[0.1, 0, 0], [0, 0, 0]]), rows)
    # A chain four deep with a stored depth of 2: the walk ends on inner nodes, on their value.
    chain = hand_made(
        [[1, 2, 3, 4, 4, 5, 6, 7, 8]],
        [[5, 6, 7, 8, 4, 5, 6, 7, 8]],
        [[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]],
        2,
        feature=[[0, 1, 0, 1, 0, 0, 0, 0, 0]],
        threshold=[[1.0, 0.5, 0.0, -0.5, 0, 0, 0, 0, 0]],
    )
    assert_same_bits(chain, rows)
    no_trees = hand_made(np.zeros((0, 3), int), np.zeros((0, 3), int), np.zeros((0, 3)), 0)
    assert_same_bits(no_trees, rows)  # the baseline alone


@pytest.mark.parametrize(
    "left, right",
    [
        ([[1, 0, 2]], [[2, 1, 2]]),  # node 1 points back to the root: a cycle
        ([[1, 2, 2]], [[1, 2, 2]]),  # both sides of the root lead to node 1: not a tree
        ([[0, 1, 2]], [[1, 1, 2]]),  # the root's left is itself, its right a leaf
    ],
)
def test_arrays_that_are_not_trees_stay_with_the_walk(left, right) -> None:
    trees = hand_made(left, right, [[0.1, 0.2, 0.3]], 3, threshold=[[0.0, 0.5, 0.0]])
    assert compile_trees(trees) is None
    rows = np.random.default_rng(6).normal(size=(2000, 1))
    assert (trees.raw_scores(rows) == trees.walked_raw_scores(rows)).all()


def test_rows_missing_a_tested_feature_are_refused() -> None:
    trees = hand_made([[1, 1, 2]], [[2, 1, 2]], [[0, 1, 2]], 1, feature=[[3, 0, 0]])
    with pytest.raises(ValueError, match="4 needed"):
        compile_trees(trees).raw_scores(np.zeros((10, 3)))


def test_trees_sent_to_another_process_compile_there_with_the_same_bits() -> None:
    """replay --jobs and Ray pickle the monitor: the compiled predictor is not sent along (its
    not-yet-built mark is this process's object) and is built again where it is used."""
    import pickle

    train = load_corpus([SAMPLES / "cartpole" / "train"]).subset(range(120))
    rows = step_features(train.q_values, train.offsets, STEP)
    trees = fit_with_defaults(rows, train.unsafe[train.step_episode], seed=0).trees
    never_compiled = pickle.loads(pickle.dumps(trees))
    before = trees.probability(rows)  # builds the compiled predictor here
    compiled_here = pickle.loads(pickle.dumps(trees))
    for sent in (never_compiled, compiled_here):
        assert len(rows) >= sent._compiled_from_rows  # the compiled path is the one taken
        assert sent.probability(rows).view(np.int64).tolist() == before.view(np.int64).tolist()
