"""The default fit: the design before the level (a level is searched only for a design that
reads abstract states, starting from the fit it was judged with), and boosted fits on binned
rows that predict what the model predicts."""

from __future__ import annotations

import numpy as np
import pytest
from repo_paths import SAMPLES
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.metrics import log_loss

from smarla_logs import api
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors import SmarlaParams, fit_policy, warning_level_search
from smarla_logs.monitors.abstraction import level_for_state_count, provisional_level
from smarla_logs.monitors.boosted import design as hybrid
from smarla_logs.monitors.boosted.boost_fit import (
    JUDGING_PROBE,
    QuantileBins,
    fit_boosted,
    fit_with_defaults,
)
from smarla_logs.monitors.boosted.level_probe import LevelProbe
from smarla_logs.monitors.boosted.model import BoostedMonitor
from smarla_logs.monitors.boosted.prebinned import prebinned_classifier
from smarla_logs.monitors.boosted.sampled_fit import HybridFit
from smarla_logs.monitors.boosted.settings import HybridParams
from smarla_logs.monitors.boosted.step_features import HYBRID, STEP, step_features
from smarla_logs.monitors.interface import fit_at_level


@pytest.fixture(scope="module")
def highway_small():
    return load_corpus([SAMPLES / "highway" / "train"]).subset(range(300))


def test_a_design_without_abstract_states_searches_no_level(highway_small, monkeypatch) -> None:
    def no_search(*args, **kwargs):
        raise AssertionError("searched a level that nothing reads")

    monkeypatch.setattr(fit_policy, "search_warning_levels", no_search)
    monkeypatch.setattr(
        hybrid, "hedged_choice", lambda default, leads: hybrid.Design(STEP, "q_gap")
    )
    fitted = api.fit(highway_small)
    assert fitted.search is None and fitted.monitor.abstraction is None
    assert fitted.monitor.rule.statistic == "q_gap"


def test_a_design_with_abstract_states_is_fitted_at_the_searched_level_alone(
    highway_small, monkeypatch
) -> None:
    design = hybrid.Design(HYBRID, hybrid.STATISTIC)
    monkeypatch.setattr(hybrid, "hedged_choice", lambda default, leads: design)
    fitted_levels = []
    monitor_at = LevelProbe.monitor_at

    def counted(probe, d):
        fitted_levels.append(d)
        return monitor_at(probe, d)

    monkeypatch.setattr(LevelProbe, "monitor_at", counted)
    phases = []
    fitted = api.fit(highway_small, on_progress=lambda phase, *_: phases.append(phase))
    tried = [trial.d for trial in fitted.search.trials]
    chosen = fitted.search.chosen_d
    assert provisional_level(highway_small) in tried  # the level the design was judged at
    # Nothing fitted in full at the level the design was judged at: the chosen level alone.
    assert fitted_levels == [chosen]
    assert fitted.monitor is fitted.search.monitor  # the search's fit, not a refit
    assert fitted.monitor.info.d == chosen and fitted.monitor.n_states > 0
    assert fitted.monitor.params.d == chosen  # its record refits it there
    assert phases.index("level") > phases.index("design")
    # Fitted from what its probe computed, it is the monitor a fit at that level gives
    again = fit_at_level(highway_small, HybridParams(d=chosen, choose=False))
    assert again.rule == fitted.monitor.rule and again.info == fitted.monitor.info
    ours, theirs = fitted.monitor.arrays(), again.arrays()
    assert ours.keys() == theirs.keys()
    assert all(np.array_equal(ours[name], theirs[name]) for name in ours)


def test_the_hybrids_levels_are_judged_by_probes_and_one_monitor_is_fitted(
    highway_small, monkeypatch
) -> None:
    design = hybrid.Design(HYBRID, hybrid.STATISTIC)
    monkeypatch.setattr(hybrid, "hedged_choice", lambda default, leads: design)
    whole_fits, probes = [], []
    fit_model = BoostedMonitor._fit_model.__func__

    def counted(cls, corpus, d, design, seed, **kwargs):
        if design.feature_set == HYBRID:  # the design choice's own folds are not levels
            (whole_fits if kwargs.get("refit", True) else probes).append(d)
        return fit_model(cls, corpus, d, design, seed, **kwargs)

    monkeypatch.setattr(BoostedMonitor, "_fit_model", classmethod(counted))
    fitted = api.fit(highway_small)
    tried = [trial.d for trial in fitted.search.trials]
    design_probes = hybrid.SELECTION_FOLDS  # the model on all features, judged fold by fold
    assert sorted(probes[design_probes:]) == sorted(tried)  # every level by its probe
    chosen = fitted.search.chosen_d
    assert whole_fits == [chosen]  # one monitor fitted in full: the chosen level's
    assert (
        fitted.monitor.info.d == chosen and fitted.monitor.n_states == fitted.search.chosen.n_states
    )


def test_a_level_fitted_again_from_what_its_search_kept_is_fitted_as_new(highway_small) -> None:
    fitting = highway_small.subset(range(0, highway_small.n_episodes, 2))
    coarse, fine = level_for_state_count(fitting.q_values, 30), provisional_level(fitting)
    shared = HybridFit.of(fitting, 3, keeps_levels=True)
    for d in (coarse, fine, coarse):  # probes at two levels, the first probed again
        shared.fit(fitting, d, refit=False)
    assert sorted(shared.levels) == sorted([coarse, fine])
    for d in (fine, coarse):  # whole fits from what the probes kept, and from nothing
        kept_level, kept = shared.fit(fitting, d, refit=True)
        new_level, new = HybridFit.of(fitting, 3).fit(fitting, d, refit=True)
        assert kept_level.abstraction.n_states == new_level.abstraction.n_states
        assert np.array_equal(kept_level.state_columns, new_level.state_columns)
        assert kept.rounds == new.rounds
        assert np.array_equal(kept.trees.threshold, new.trees.threshold)
        assert np.array_equal(kept.trees.value, new.trees.value)


def test_the_search_hands_back_the_chosen_levels_monitor(highway_small) -> None:
    search = warning_level_search.search_warning_levels(highway_small, SmarlaParams(trees=5))
    chosen = search.chosen
    monitor = search.monitor
    assert monitor.info.d == chosen.d and monitor.n_states == chosen.n_states
    assert monitor.rule.calibration_recall == pytest.approx(chosen.recall)
    again = warning_level_search.fit_at_level(highway_small, SmarlaParams(d=chosen.d, trees=5))
    assert again.rule == monitor.rule  # what fitting the chosen level again would give


def test_the_packed_state_count_is_the_count_of_distinct_rows() -> None:
    from smarla_logs.monitors.abstraction import _row_bytes, abstract_keys, count_states

    rng = np.random.default_rng(3)
    q = np.round(rng.normal(size=(5000, 3)) * 4, 1)  # repeated rows, negative keys
    for d in (100.0, 1.0, 0.3, 0.01, 1e-9):  # 1e-9: keys too wide to pack, the bytes path
        expected = len(np.unique(_row_bytes(abstract_keys(q, d))))
        assert count_states(q, d) == expected
    assert count_states(q[:1], 0.5) == 1 and count_states(q[:0], 0.5) == 0


def test_the_bisection_finds_the_level_a_plain_bisection_finds() -> None:
    from smarla_logs.monitors.abstraction import count_states, level_for_state_count

    def plain(q, target, iterations=40):  # every count from the steps' rows
        spread = float(np.ptp(q)) or 1.0
        low, high = np.log(spread * 1e-7), np.log(spread * 10)
        for _ in range(iterations):
            middle = (low + high) / 2
            if count_states(q, float(np.exp(middle))) > target:
                low = middle
            else:
                high = middle
        return float(np.exp(high))

    rng = np.random.default_rng(8)
    for rows, scale, digits in ((70_000, 3.0, 2), (2_000, 100.0, 0), (900, 0.01, 6)):
        q = np.round(rng.normal(size=(rows, 3)) * scale, digits)  # 70,000: every 8th first
        for target in (2, 40, 300, 5000):
            assert level_for_state_count(q, target) == plain(q, target)


def test_binned_rows_give_the_models_own_predictions() -> None:
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(4000, 5)) * [1, 10, 100, 0.01, 1]
    rows[:, 4] = rng.integers(0, 7, 4000)  # few distinct values: midpoints
    labels = rows[:, 0] + rows[:, 1] / 10 + rng.normal(0, 1, 4000) > 0.5
    weights = rng.uniform(0.2, 3, 4000)
    bins = QuantileBins.fit(rows, weights)
    assert max(len(e) for e in bins.edges) <= 254 and len(bins.edges[4]) == 6
    binned = bins.transform(rows)
    params = {"max_iter": 30, "max_depth": 4, "early_stopping": False}
    model = HistGradientBoostingClassifier(**params, random_state=0)
    model.fit(binned, labels, sample_weight=weights)
    fresh = rng.normal(size=(2000, 5)) * [1, 10, 100, 0.01, 1] * 1.5  # also outside the range
    expected = model.predict_proba(bins.transform(fresh))[:, 1]
    fitted = fit_boosted(rows, labels, weights, params, seed=0)
    np.testing.assert_allclose(fitted.trees.probability(fresh), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fitted.probability(fresh), expected, rtol=0, atol=1e-12)


def _nodes(model) -> list:
    return [predictors[0].nodes for predictors in model._predictors]


@pytest.mark.parametrize("early_stopping", [False, True])
def test_a_fit_on_bin_indices_skips_sklearns_binning_and_grows_its_trees(early_stopping) -> None:
    rng = np.random.default_rng(4)
    rows = rng.normal(size=(3000, 5))
    labels = rows[:, 0] + rng.normal(0, 1, 3000) > 0.3
    weights = rng.uniform(0.2, 3, 3000)
    binned = QuantileBins.fit(rows, weights).transform(rows)
    binned[:, 3] = 2.0  # one value: no threshold
    validation = np.arange(3000) % 4 == 0
    binned[~validation, 4] = np.where(binned[~validation, 4] % 3 == 1, 0, binned[~validation, 4])
    assert set(binned[validation, 4]) - set(binned[~validation, 4])  # codes only validation has
    params = {"max_iter": 40, "max_depth": 4, "random_state": 0}
    if early_stopping:
        params |= {"early_stopping": True, "n_iter_no_change": 5, "tol": 0.0}
    inside = ~validation
    fit = {"sample_weight": weights[inside]}
    if early_stopping:
        fit |= {"X_val": binned[validation], "y_val": labels[validation]}
        fit |= {"sample_weight_val": weights[validation]}
    plain = HistGradientBoostingClassifier(**params).fit(binned[inside], labels[inside], **fit)
    skipped = prebinned_classifier()(**params).fit(binned[inside], labels[inside], **fit)
    assert skipped._bin_lookup is not None  # its own lookup, not sklearn's binning
    assert len(_nodes(plain)) == len(_nodes(skipped))
    for ours, theirs in zip(_nodes(skipped), _nodes(plain), strict=True):
        assert ours.tobytes() == theirs.tobytes()
    thresholds = zip(
        skipped._bin_mapper.bin_thresholds_, plain._bin_mapper.bin_thresholds_, strict=True
    )
    assert all(ours.tobytes() == theirs.tobytes() for ours, theirs in thresholds)
    np.testing.assert_array_equal(skipped.predict_proba(binned), plain.predict_proba(binned))


def test_rows_that_are_not_bin_indices_are_binned_by_sklearn() -> None:
    rng = np.random.default_rng(5)
    rows = rng.normal(size=(2000, 3))  # raw values: sklearn's own binning
    labels = rows[:, 0] > 0
    params = {"max_iter": 10, "random_state": 0}
    plain = HistGradientBoostingClassifier(**params).fit(rows, labels)
    kept = prebinned_classifier()(**params).fit(rows, labels)
    assert kept._bin_lookup is None
    np.testing.assert_array_equal(kept.predict_proba(rows), plain.predict_proba(rows))


def test_early_stopping_keeps_the_round_with_the_lowest_held_out_loss() -> None:
    rng = np.random.default_rng(1)
    rows = rng.normal(size=(3000, 4))
    labels = rows[:, 0] + rng.normal(0, 2, 3000) > 0  # mostly noise: it overfits soon
    weights = np.ones(3000)
    validation = np.arange(3000) % 5 == 0
    params = {"max_iter": 200, "max_depth": 6, "learning_rate": 0.3, "early_stopping": False}
    fitted = fit_boosted(
        rows, labels, weights, params, seed=0, validation=validation, patience=200, refit=False
    )
    probe = params | JUDGING_PROBE  # a probe (refit=False) judges a design in its own steps
    every_round = HistGradientBoostingClassifier(**probe, random_state=0)
    binned = QuantileBins.fit(rows, weights).transform(rows)
    every_round.fit(binned[~validation], labels[~validation])
    losses = [
        log_loss(labels[validation], p[:, 1])
        for p in every_round.staged_predict_proba(binned[validation])
    ]
    best = int(np.argmin(losses)) + 1
    assert fitted.rounds == best < probe["max_iter"] and fitted.trees.n_trees == best
    patient = fit_boosted(rows, labels, weights, params, seed=0, validation=validation, refit=False)
    assert patient.rounds == best  # stopping 20 rounds after the best found the same


@pytest.mark.parametrize(
    ("setting", "value"), [("trees", 500), ("features", "frequency"), ("train_on", "prefixes")]
)
def test_a_smarla_setting_given_to_the_hybrid_is_an_error_naming_it(highway_small, setting, value):
    from smarla_logs.base.errors import SettingsError

    with pytest.raises(SettingsError, match=f"{setting}={value!r} is a setting of the smarla"):
        api.fit(highway_small, settings=api.FitSettings(model="hybrid", **{setting: value}))
    with pytest.raises(SettingsError, match="model must be one of"):
        api.fit(highway_small, settings=api.FitSettings(model="forest"))


def test_api_settings_are_keywords_and_no_keywords_hide_the_signature() -> None:
    import inspect

    for function in (api.fit, api.select_level, api.analyse):
        parameters = inspect.signature(function).parameters.values()
        positional = [p.name for p in parameters if p.kind is p.POSITIONAL_OR_KEYWORD]
        assert positional in (["logs"], ["logs", "out"], ["samples", "out"]), function.__name__
        assert all(p.kind is not p.VAR_KEYWORD for p in parameters), function.__name__
        assert "settings" in inspect.signature(function).parameters, function.__name__


def test_deep_trees_give_the_same_leaves_online_as_in_replay() -> None:
    rng = np.random.default_rng(4)
    rows = rng.normal(size=(6000, 4))
    labels = rows[:, 0] * rows[:, 1] + rng.normal(0, 0.5, 6000) > 0.3
    deep = fit_with_defaults(rows, labels, seed=0)  # sklearn's defaults: unbounded depth
    assert deep.trees.max_depth >= 8  # deep enough that a row's leaves come by doubling
    fresh = rng.normal(size=(300, 4))
    walked = deep.trees._walk(fresh)
    assert (deep.trees._leaves_by_doubling(fresh[:7]) == walked[:7]).all()
    together = deep.trees.probability(fresh)
    one_by_one = np.array([deep.trees.probability(row[None, :])[0] for row in fresh])
    assert (one_by_one == together).all()  # bit-identical, not close
    np.testing.assert_allclose(together, deep.probability(fresh), rtol=0, atol=1e-12)


def test_designs_are_judged_on_whole_episodes_keeping_every_unsafe_one(monkeypatch) -> None:
    fitting = load_corpus([SAMPLES / "cartpole" / "train"])
    rows = step_features(fitting.q_values, fitting.offsets, STEP)
    monkeypatch.setattr(hybrid, "JUDGING_STEPS", 40_000)
    judged, judged_rows = hybrid.judging_sample(fitting, rows, seed=5)
    assert judged.n_steps <= 40_000 < fitting.n_steps
    assert judged.unsafe.sum() == fitting.unsafe.sum()  # every unsafe episode, whole
    assert 0 < (~judged.unsafe).sum() < (~fitting.unsafe).sum()
    index = {int(e): i for i, e in enumerate(fitting.episode_id)}
    whole = [fitting.lengths[index[int(e)]] for e in judged.episode_id]
    assert np.array_equal(judged.lengths, whole)
    assert np.array_equal(judged_rows, step_features(judged.q_values, judged.offsets, STEP))
    seen = []

    def recorded(corpus, d, design, seed, **kwargs):
        seen.append(set(corpus.episode_id.tolist()))
        return BoostedMonitor._fit_model(corpus, d, design, seed, **kwargs)

    hybrid.choose_design(
        fitting, provisional_level(fitting), 5, 0.05, fit_model=recorded, step_rows=rows
    )
    assert seen and all(ids <= set(judged.episode_id.tolist()) for ids in seen)
    small = fitting.subset(range(200))  # under the budget: judged on all of it
    assert hybrid.judging_sample(small, rows[: small.n_steps], seed=5)[0] is small


def test_bins_fitted_and_applied_at_once_are_the_bins_fitted_then_applied() -> None:
    rng = np.random.default_rng(3)
    rows = rng.normal(size=(3000, 4))
    rows[:, 1] = rng.integers(0, 9, 3000)  # few distinct values: midpoints, many ties
    rows[:, 2] = np.round(rows[:, 2], 1)  # ~60 distinct values, many ties
    # columns 0 and 3: thousands of distinct values, weighted quantiles
    weights = rng.uniform(0.1, 2, 3000)
    bins, binned = QuantileBins.fit_transform(rows, weights)
    fitted = QuantileBins.fit(rows, weights)
    assert all((a == b).all() for a, b in zip(bins.edges, fitted.edges, strict=True))
    assert (binned == fitted.transform(rows)).all()
    # a value's bin counts the edges below it
    column = rows[:, 0]
    assert (binned[:, 0] == (column[:, None] > bins.edges[0][None, :]).sum(axis=1)).all()
