"""The hybrid monitor: exact boosted trees, replay == online bit for bit, files, the budget on
the shipped cases and on a shared-prefix synthetic case, and the side-by-side comparison."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from repo_paths import SAMPLES
from sklearn.ensemble import HistGradientBoostingClassifier
from test_calibration import RATE, noise_bound, write_shared_prefix_corpus

from smarla_logs.base.errors import MonitorError
from smarla_logs.corpus import load_corpus
from smarla_logs.evaluation.comparison import CANDIDATES, compare, summarise, top_signals
from smarla_logs.monitors import load_monitor
from smarla_logs.monitors.abstraction import first_visits
from smarla_logs.monitors.boosted.boosting import BoostedTrees
from smarla_logs.monitors.boosted.design import (
    COMBINED,
    Combination,
    hedged_choice,
    one_standard_error_choice,
    replacement_margin,
)
from smarla_logs.monitors.boosted.model import BoostedMonitor
from smarla_logs.monitors.boosted.step_features import (
    HYBRID,
    STEP,
    OnlineStepFeatures,
    StateRisk,
    q_statistics,
    step_features,
)
from smarla_logs.monitors.rule.calibration import calibrate, share_left
from smarla_logs.monitors.rule.checks import rule_warnings
from smarla_logs.monitors.smarla.model import SafetyMonitor
from smarla_logs.scoring import first_alarm_steps, rule_flags


@pytest.fixture(scope="module")
def cartpole_small():
    train = load_corpus([SAMPLES / "cartpole" / "train"])
    return train.subset(range(240))


def test_boosted_trees_equal_sklearn_and_one_row_equals_many() -> None:
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(3000, 6))
    labels = rows[:, 0] + 0.5 * rows[:, 3] ** 2 + rng.normal(0, 0.5, 3000) > 1.0
    model = HistGradientBoostingClassifier(max_iter=40, max_depth=4, random_state=0)
    model.fit(rows, labels)
    trees = BoostedTrees.from_sklearn(model)
    fresh = rng.normal(size=(500, 6))
    together = trees.probability(fresh)
    np.testing.assert_allclose(together, model.predict_proba(fresh)[:, 1], rtol=0, atol=1e-12)
    one_by_one = np.array([trees.probability(row[None, :])[0] for row in fresh[:50]])
    assert (one_by_one == together[:50]).all()  # bit-identical, not close
    restored = BoostedTrees.from_arrays(trees.to_arrays("x_"), "x_")
    assert (restored.probability(fresh) == together).all()
    forged = trees.to_arrays("x_") | {"x_scalars": np.array([0.0, 1e12])}  # an endless walk
    with pytest.raises(ValueError, match="depth"):
        BoostedTrees.from_arrays(forged, "x_")
    forged = trees.to_arrays("x_") | {"x_left": trees.left + 10_000}  # children out of range
    with pytest.raises(ValueError, match="out of range"):
        BoostedTrees.from_arrays(forged, "x_")


def test_share_left_is_the_lead_of_the_first_crossing() -> None:
    values = np.array([0.1, 0.7, 0.9, 0.2, 0.1, 0.3, 0.1, 0.8])
    offsets = np.array([0, 4, 6, 8])
    # Episode 0 crosses 0.5 at step 1 of 4 (2 steps left), episode 1 never, episode 2 at its
    # last step (none left).
    assert share_left(values, offsets, 0.5).tolist() == [50.0, 0.0, 0.0]


def test_one_standard_error_rule_prefers_the_simpler_within_noise() -> None:
    rng = np.random.default_rng(0)
    simple = rng.uniform(0, 100, 200)
    noisy_gain = simple + rng.normal(0.5, 10, 200)  # better by less than its noise
    clear_gain = simple + 20  # better by far more than its noise (the difference is constant)
    assert one_standard_error_choice({"simple": simple, "rich": noisy_gain}) == "simple"
    assert one_standard_error_choice({"simple": simple, "rich": clear_gain}) == "rich"
    # A worse later option never wins, and the order decides among equals.
    assert one_standard_error_choice({"simple": simple, "worse": simple - 5}) == "simple"
    assert one_standard_error_choice({"a": simple, "b": simple.copy()}) == "a"


def test_hedged_choice_keeps_the_default_unless_others_beat_it_beyond_noise() -> None:
    rng = np.random.default_rng(1)
    default = rng.uniform(0, 100, 200)
    noisy_gain = default + rng.normal(0.5, 10, 200)
    # A simpler design first in order, better only within noise: the default stays.
    assert hedged_choice("combined", {"statistic": noisy_gain, "combined": default}) == "combined"
    assert hedged_choice("combined", {"statistic": default - 30, "combined": default}) == (
        "combined"
    )
    # Two beat it clearly: the simpler of them, as they are within noise of each other.
    noise = rng.normal(0, 10, 200)
    slightly = default + 20 + noise - noise.mean() + 0.3  # 0.3 better, its error ~0.7
    clear = {"statistic": default + 20, "model": slightly}
    assert hedged_choice("combined", clear | {"combined": default}) == "statistic"


def test_replacing_the_default_needs_more_evidence_against_more_alternatives() -> None:
    assert replacement_margin(1) == pytest.approx(1.0)
    margins = [replacement_margin(k) for k in range(1, 8)]
    assert margins == sorted(margins) and margins[-1] < 2.5
    # A gain of 1.5 standard errors: enough against one alternative, noise among six.
    rng = np.random.default_rng(2)
    default = rng.uniform(0, 100, 200)
    noise = rng.normal(0, 10, 200)
    noise -= noise.mean()
    gain = default + noise + 1.5 * noise.std(ddof=1) / np.sqrt(200)
    assert hedged_choice("combined", {"model": gain, "combined": default}) == "model"
    others = {f"statistic {k}": default - 10 for k in range(5)}
    assert hedged_choice("combined", others | {"model": gain, "combined": default}) == "combined"


def test_combination_is_high_when_either_signal_is_unusual_for_a_safe_episode() -> None:
    # Eleven safe episodes' maxima of each signal; a value's place among them, averaged.
    combination = Combination("-q_max", np.linspace(0, 1, 11), np.linspace(-5, 5, 11))
    values = combination.value(np.array([0.0, 1.0, 0.0, 1.0]), np.array([-5.0, -5.0, 5.0, 5.0]))
    assert values[0] == pytest.approx(1 / 11)
    assert values[1] == values[2] == pytest.approx((1 + 1 / 11) / 2)
    assert values[3] == 1.0


def test_combined_rule_replays_as_online_and_survives_a_file(cartpole_small, tmp_path) -> None:
    fit, calibration = cartpole_small.subset(range(160)), cartpole_small.subset(range(160, 240))
    monitor = BoostedMonitor.fit(fit, feature_set=STEP, false_alarm_rate=None)
    p = monitor.risk_curves(fit).p
    monitor.combination = Combination.fit(p, q_statistics(fit.q_values)["-q_gap"], "-q_gap", fit)
    values = monitor.risk_curves(calibration).value(COMBINED)
    rule = calibrate(values, calibration.offsets, calibration.unsafe, 0.2, statistic=COMBINED)
    monitor.info = replace(monitor.info, alarm_rule=rule.to_dict())
    path = tmp_path / "combined.npz"
    monitor.save(path)
    loaded = load_monitor(path)
    assert loaded.combination.statistic == "-q_gap"
    assert loaded.design == (
        "boosted trees on each step's Q-values, t and Q-gap, combined with a small Q-gap (-q_gap)"
    )
    assert "minus the Q-gap" in loaded.statistic_description("-q_gap")
    assert "small Q-gap (-q_gap)" in loaded.statistic_description(COMBINED)
    test = load_corpus([SAMPLES / "cartpole" / "test"]).subset(range(60))
    curves = loaded.risk_curves(test)
    assert (curves.value(COMBINED) == monitor.risk_curves(test).value(COMBINED)).all()
    first = first_alarm_steps(test, rule_flags(curves, loaded.rule))
    assert (first >= 0).any()  # the rule fires somewhere, so the comparison below means something
    online = loaded.online()
    for e in range(test.n_episodes):
        online.start_episode()
        risks = [online.step(q) for q in test.q_values[test.episode_slice(e)]]
        assert risks[-1].first_alarm_step == (None if first[e] < 0 else first[e])
    monitor.combination = None  # a rule on the combination without one in the file
    monitor.save(tmp_path / "lacking.npz")
    with pytest.raises(MonitorError, match="combination the file does not hold"):
        load_monitor(tmp_path / "lacking.npz")


def test_online_features_equal_batch_rows(cartpole_small) -> None:
    corpus = cartpole_small.subset(range(20))
    states = np.arange(corpus.n_steps) % 7  # some states repeat, some are unknown below
    states[::11] = -1
    risk = StateRisk.fit(states, corpus.offsets, corpus.unsafe, n_states=9)
    for feature_set in (STEP, HYBRID):
        batch = step_features(corpus.q_values, corpus.offsets, feature_set, states, risk=risk)
        online = OnlineStepFeatures(feature_set, risk)
        rows = []
        for e in range(corpus.n_episodes):
            online.start_episode()
            part = corpus.episode_slice(e)
            pairs = zip(corpus.q_values[part], states[part], strict=True)
            rows += [online.row(q, s) for q, s in pairs]
        assert (np.array(rows) == batch).all(), feature_set


def test_state_risk_of_whole_episodes_from_the_corpus_first_visits(cartpole_small) -> None:
    corpus = cartpole_small.subset(range(30))
    states = (np.arange(corpus.n_steps) // 3) % 11  # states repeat within and across episodes
    states[::7] = -1  # and some steps are in no known state
    first = first_visits(states, corpus.offsets)
    # Each episode's first visit of each state, counted by hand
    for e in range(corpus.n_episodes):
        part = states[corpus.episode_slice(e)]
        flags = first[corpus.episode_slice(e)]
        seen = [s for s in part.tolist() if s != -1]
        assert flags.sum() == len(set(seen))
        assert all(part[i] not in part[:i] for i in np.flatnonzero(flags))
    # A fold's risk from the corpus's flags is the risk fitted on the fold alone
    fold = corpus.subset(range(0, 30, 3))
    steps = np.concatenate([np.arange(*corpus.offsets[e : e + 2]) for e in range(0, 30, 3)])
    alone = StateRisk.fit(states[steps], fold.offsets, fold.unsafe, n_states=11)
    shared = StateRisk.fit(states[steps], fold.offsets, fold.unsafe, 11, first=first[steps])
    assert (alone.rate == shared.rate).all() and (alone.known == shared.known).all()
    visits = np.array(
        [[s in set(states[fold.episode_slice(e)]) for s in range(11)] for e in range(10)]
    )
    visiting, unsafe_visiting = visits.sum(axis=0), visits[fold.unsafe].sum(axis=0)
    prior = fold.unsafe.mean()
    assert (alone.known == (visiting > 0)).all()
    assert np.allclose(alone.rate, (unsafe_visiting + 2 * prior) / (visiting + 2))


def test_replay_equals_online_and_survives_a_file(cartpole_small, tmp_path) -> None:
    monitor = BoostedMonitor.fit(cartpole_small, d=1.0, feature_set=HYBRID, seed=1)
    path = tmp_path / "hybrid.npz"
    monitor.save(path)
    loaded = load_monitor(path)
    assert isinstance(loaded, BoostedMonitor) and loaded.info.model == "hybrid"
    test = load_corpus([SAMPLES / "cartpole" / "test"]).subset(range(15))
    curves = loaded.risk_curves(test)
    assert (curves.p == monitor.risk_curves(test).p).all()
    rule = loaded.rule
    first = first_alarm_steps(test, rule_flags(curves, rule))
    online = loaded.online()
    for e in range(test.n_episodes):
        online.start_episode()
        part = test.episode_slice(e)
        risks = [online.step(q) for q in test.q_values[part]]
        assert [r.p for r in risks] == curves.p[part].tolist()
        assert risks[-1].first_alarm_step == (None if first[e] < 0 else first[e])
    with pytest.raises(MonitorError, match="not a SMARLA one"):
        SafetyMonitor.load(path)
    assert sum(monitor.info.feature_importance.values()) == pytest.approx(1.0)


def test_tampered_hybrid_file_is_refused(cartpole_small, tmp_path) -> None:
    monitor = BoostedMonitor.fit(cartpole_small, feature_set=STEP, false_alarm_rate=None)
    path = tmp_path / "step.npz"
    monitor.save(path)
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    arrays["boost_left"] = arrays["boost_left"] + 10_000
    np.savez(tmp_path / "edited.npz", **arrays)
    with pytest.raises(MonitorError, match="checksum mismatch"):
        load_monitor(tmp_path / "edited.npz")


def test_hybrid_keeps_the_budget_on_a_shared_prefix(tmp_path) -> None:
    train = load_corpus([write_shared_prefix_corpus(tmp_path / "train.mcap", 400, 1)])
    test = load_corpus([write_shared_prefix_corpus(tmp_path / "test.mcap", 300, 2)])
    monitor = BoostedMonitor.fit(train, d=0.5, feature_set=HYBRID, false_alarm_rate=RATE)
    curves = monitor.risk_curves(test)
    first = first_alarm_steps(test, rule_flags(curves, monitor.rule))
    safe, unsafe = ~test.unsafe, test.unsafe
    assert (first[safe] >= 0).mean() <= noise_bound(RATE, int(safe.sum()))
    assert not ((first >= 0) & (first < 5)).any()  # the shared prefix never alarms
    assert (first[unsafe] >= 0).mean() >= 0.9


@pytest.mark.slow
@pytest.mark.parametrize("case", ["cartpole", "mountaincar", "highway"])
def test_hybrid_keeps_the_budget_on_shipped_cases(case) -> None:
    train = load_corpus([SAMPLES / case / "train"])
    test = load_corpus([SAMPLES / case / "test"])
    d = {"cartpole": 0.35, "mountaincar": 0.3, "highway": 0.4}[case]  # as test_calibration
    monitor = BoostedMonitor.fit(train, d=d, feature_set=HYBRID, false_alarm_rate=RATE)
    curves = monitor.risk_curves(test)
    first = first_alarm_steps(test, rule_flags(curves, monitor.rule))
    safe = ~test.unsafe
    bound = noise_bound(RATE, int(safe.sum()))
    assert (first[safe] >= 0).mean() <= bound
    # t=0 alarms are a share of those, so the same bound; on Cart-Pole the hybrid's first
    # Q-values carry the warning, and its false alarms fall at t=0 too (17 of 281 there).
    assert (first[safe] == 0).mean() <= bound
    assert not rule_warnings(monitor.rule, curves, test, "test episodes")


def test_comparison_runs_every_candidate_on_one_split(tmp_path) -> None:
    train = load_corpus([write_shared_prefix_corpus(tmp_path / "train.mcap", 200, 3)])
    test = load_corpus([write_shared_prefix_corpus(tmp_path / "test.mcap", 100, 4)])
    rows, aucs, gains = compare(train, test, 0.5, seeds=(0, 1))
    assert list(rows.candidate.unique()) == list(CANDIDATES) and len(rows) == 2 * len(CANDIDATES)
    assert rows.fp_rate.between(0, 1).all() and rows.recall.between(0, 1).all()
    assert set(aucs.candidate) == set(CANDIDATES)
    boosted = {"hybrid", "step-classifier"}  # and an installed plug-in's that reports gains
    plugins = set(CANDIDATES) - {"smarla", "smarla-prefixes", *boosted, "q-threshold"}
    assert boosted <= set(gains.candidate) <= boosted | plugins
    signals = top_signals(gains)
    assert signals["gain share %"].is_monotonic_decreasing and len(signals) >= 1
    table = summarise(rows)
    assert list(table.monitor) == list(CANDIDATES)
    # The signal is a Q-gap from t=5: the Q-gap baseline must find it, and so must the hybrid.
    by_name = rows.groupby("candidate").recall.mean()
    assert by_name["q-threshold"] >= 0.9 and by_name["hybrid"] >= 0.9
