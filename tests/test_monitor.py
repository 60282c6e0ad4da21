"""The monitor: abstraction, exact forest, replay == online == naive sklearn, files, bad input."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from repo_paths import SAMPLES
from synthetic import write_log

from smarla_logs.base.errors import MonitorError
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors.abstraction import UNSEEN, QIrrelevanceAbstraction, abstract_keys
from smarla_logs.monitors.smarla.features import episode_matrix
from smarla_logs.monitors.smarla.model import SafetyMonitor, _fit_forest
from smarla_logs.pipeline.replay.frames import replay_frames as replay


@pytest.fixture(scope="module")
def cartpole_train():
    return load_corpus([SAMPLES / "cartpole" / "train"])


@pytest.fixture(scope="module")
def cartpole_test():
    return load_corpus([SAMPLES / "cartpole" / "test"])


def test_abstraction_matches_a_dictionary_of_tuples() -> None:
    rng = np.random.default_rng(1)
    q = rng.normal(0, 3, size=(5000, 3))
    abstraction = QIrrelevanceAbstraction.fit(q[:4000], 0.7)
    keys = abstract_keys(q, 0.7)
    vocabulary = {tuple(row) for row in keys[:4000].tolist()}
    assert abstraction.n_states == len(vocabulary)
    indices = abstraction.transform(q)
    for row, index in zip(keys.tolist(), indices.tolist(), strict=True):
        if tuple(row) in vocabulary:
            assert tuple(abstraction.vocabulary[index].tolist()) == tuple(row)
        else:
            assert index == UNSEEN
    assert all(abstraction.state_of(q[i]) == indices[i] for i in range(0, 5000, 7))


@pytest.mark.parametrize("d", [0.05, 0.7, 40.0])
def test_a_corpus_abstracted_and_transformed_at_once_is_the_two_apart(cartpole_train, d) -> None:
    corpus = cartpole_train.subset(range(60))
    apart = QIrrelevanceAbstraction.of_corpus(corpus, d)
    together, states = QIrrelevanceAbstraction.of_corpus_with_states(corpus, d)
    assert np.array_equal(together.vocabulary, apart.vocabulary)
    expected = apart.transform(corpus.q_values)
    assert states.dtype == expected.dtype and np.array_equal(states, expected)


def test_ceil_semantics_on_hand_values() -> None:
    q = np.array([[0.1, -0.1], [0.2, 0.0], [1.0, -1.0]])
    assert abstract_keys(q, 0.5).tolist() == [[1, 0], [1, 0], [2, -2]]
    assert QIrrelevanceAbstraction.fit(q, 0.5).n_states == 2


@pytest.mark.parametrize("features", ["presence", "frequency"])
def test_replay_online_and_naive_sklearn_agree(cartpole_train, cartpole_test, features) -> None:
    train, test = cartpole_train.subset(range(300)), cartpole_test.subset(range(12))
    monitor = SafetyMonitor.fit(train, d=0.5, features=features, trees=20, seed=3, holdout=0)
    curves = monitor.risk_curves(test)
    # The same forest through sklearn's public API, step by step (the original SMARLA loop).
    states = monitor.abstraction.transform(train.q_values)
    forest = _fit_forest(
        episode_matrix(states, train.offsets, monitor.abstraction.n_states, features),
        train.unsafe,
        20,
        3,
    )
    test_states = monitor.abstraction.transform(test.q_values)
    online = monitor.online()
    for episode in range(test.n_episodes):
        part = test.episode_slice(episode)
        # Every prefix of the episode as its own row, each tree asked once for all of them.
        prefixes = np.zeros((part.stop - part.start, monitor.abstraction.n_states), np.float32)
        vector = np.zeros(monitor.abstraction.n_states, dtype=np.float32)
        for row, step in enumerate(range(part.start, part.stop)):
            if test_states[step] != UNSEEN:
                vector[test_states[step]] = (
                    1.0 if features == "presence" else vector[test_states[step]] + 1
                )
            prefixes[row] = vector
        per_tree = np.stack([tree.predict_proba(prefixes)[:, 1] for tree in forest.estimators_])
        np.testing.assert_allclose(curves.p[part], per_tree.mean(axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(curves.sigma[part], per_tree.std(axis=0), rtol=0, atol=1e-12)
        online.start_episode()
        for step in range(part.start, part.stop):
            risk = online.step(test.q_values[step])
            assert abs(risk.p - curves.p[step]) < 1e-12 and abs(risk.up - curves.up[step]) < 1e-12
            assert risk.unseen == curves.unseen[step]


def test_lag_scores_the_previous_prefix(cartpole_train, cartpole_test) -> None:
    monitor = SafetyMonitor.fit(cartpole_train.subset(range(200)), d=1.0, trees=10, holdout=0)
    test = cartpole_test.subset(range(3))
    plain, lagged = monitor.risk_curves(test), monitor.risk_curves(test, lag=True)
    for episode in range(3):
        part = test.episode_slice(episode)
        np.testing.assert_array_equal(lagged.p[part][1:], plain.p[part][:-1])
    empty = monitor.ensemble.tree_probabilities(np.zeros((1, monitor.abstraction.n_states)))
    assert lagged.p[0] == pytest.approx(empty.mean())


def test_cartpole_sample_meets_the_issue_targets(cartpole_train, cartpole_test) -> None:
    """Upper bound at T=0.5: recall >= 0.9, false-positive rate <= 10% (d as `smarla train`
    chooses it on this corpus: the 3000-state level)."""
    from smarla_logs.monitors.abstraction import level_for_state_count

    monitor = SafetyMonitor.fit(
        cartpole_train, d=level_for_state_count(cartpole_train.q_values, 3000)
    )
    _, decisions = replay(monitor, cartpole_test)
    alarm = decisions["alarm_upper"].notna().to_numpy()
    unsafe = decisions["unsafe"].to_numpy(bool)
    assert (alarm & unsafe).sum() / unsafe.sum() >= 0.9
    assert (alarm & ~unsafe).sum() / (~unsafe).sum() <= 0.10


def test_monitor_file_round_trip_and_tamper_detection(
    tmp_path, cartpole_train, cartpole_test
) -> None:
    monitor = SafetyMonitor.fit(cartpole_train.subset(range(200)), d=1.0, trees=8)
    path = tmp_path / "m.npz"
    monitor.save(path)
    loaded = SafetyMonitor.load(path)
    test = cartpole_test.subset(range(5))
    np.testing.assert_array_equal(loaded.risk_curves(test).up, monitor.risk_curves(test).up)
    assert loaded.info.holdout_report == monitor.info.holdout_report
    # Edit the vocabulary by hand: the checksum must catch it.
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    arrays["vocabulary"][0, 0] += 1
    np.savez(tmp_path / "edited.npz", **arrays)
    with pytest.raises(MonitorError, match="checksum mismatch"):
        SafetyMonitor.load(tmp_path / "edited.npz")


def test_pickle_payload_in_monitor_file_is_refused(tmp_path) -> None:
    import pickle

    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (Path.write_text, (marker, "code ran"))

    path = tmp_path / "evil.npz"
    with zipfile.ZipFile(path, "w") as archive:  # an object array: npz's pickle route
        import io

        buffer = io.BytesIO()
        np.save(buffer, np.array([Payload()], dtype=object), allow_pickle=True)
        archive.writestr("header.npy", buffer.getvalue())
        archive.writestr("vocabulary.npy", pickle.dumps(Payload()))
    with pytest.raises(MonitorError):
        SafetyMonitor.load(path)
    assert not marker.exists()


def test_bad_inputs_to_the_monitor(tmp_path, cartpole_train) -> None:
    monitor = SafetyMonitor.fit(cartpole_train.subset(range(200)), d=1.0, trees=4, holdout=0)
    other = load_corpus(
        [write_log(tmp_path / "three.mcap", [(1, 5, False)], n_actions=3, case="cartpole")]
    )
    with pytest.raises(MonitorError, match="3 actions, monitor expects 2"):
        monitor.risk_curves(other)
    wrong_case = load_corpus([write_log(tmp_path / "s.mcap", [(1, 5, False)])])
    with pytest.raises(MonitorError, match="case 'synthetic'"):
        monitor.risk_curves(wrong_case)
    nan = cartpole_train.subset([0])
    nan.q_values = nan.q_values.copy()
    nan.q_values[3, 1] = np.nan
    with pytest.raises(MonitorError, match="non-finite Q-values at step 3"):
        monitor.risk_curves(nan)
    with pytest.raises(MonitorError, match="no complete episodes"):
        monitor.risk_curves(cartpole_train.subset([]))
    with pytest.raises(MonitorError, match="both safe and unsafe"):
        SafetyMonitor.fit(cartpole_train.subset(np.flatnonzero(~cartpole_train.unsafe)[:20]), d=1.0)


@pytest.mark.slow
def test_cli_train_and_replay_write_the_promised_files(tmp_path) -> None:
    from cli_run import run_cli

    def smarla(*args):
        return run_cli(args, tmp_path)

    monitor = tmp_path / "m.npz"
    result = smarla(
        "train",
        str(SAMPLES / "mountaincar" / "train"),
        "--d",
        "0.5",
        "--trees",
        "10",
        "--model",
        "smarla",
        "--out",
        str(monitor),
    )
    assert result.returncode == 0, result.stderr
    result = smarla(
        "replay", str(monitor), str(SAMPLES / "mountaincar" / "test"), "--out", str(tmp_path / "r")
    )
    assert result.returncode == 0, result.stderr
    import pandas as pd

    risk = pd.read_parquet(tmp_path / "r" / "risk.parquet")
    assert {"episode_id", "t", "p", "sigma", "low", "up", "unseen", "unsafe"} <= set(risk.columns)
    decisions = pd.read_csv(tmp_path / "r" / "decisions.csv")
    assert {
        "episode_id",
        "length",
        "unsafe",
        "alarm_upper",
        "alarm_probability",
        "alarm_lower",
    } <= set(decisions.columns)
    assert len(risk) == decisions["length"].sum()
    # Bad monitor files and a monitor for another case: one line, exit 1.
    (tmp_path / "junk.npz").write_bytes(b"junk")
    for bad in (
        [
            "replay",
            str(tmp_path / "junk.npz"),
            str(SAMPLES / "mountaincar" / "test"),
            "--out",
            str(tmp_path / "x"),
        ],
        ["replay", str(monitor), str(SAMPLES / "cartpole" / "test"), "--out", str(tmp_path / "y")],
    ):
        result = smarla(*bad)
        assert result.returncode == 1 and "Traceback" not in result.stderr
        assert result.stderr.strip().startswith("error:")


def test_prefix_training_rows_and_online_agreement(tmp_path, cartpole_train, cartpole_test) -> None:
    from smarla_logs.monitors.smarla.features import prefix_rows

    train, test = cartpole_train.subset(range(150)), cartpole_test.subset(range(5))
    monitor = SafetyMonitor.fit(
        train, d=1.0, features="frequency", trees=10, holdout=0, train_on="prefixes"
    )
    states = monitor.abstraction.transform(train.q_values)
    rows = prefix_rows(states, train.offsets, monitor.abstraction.n_states, "frequency")
    # Every seen step of every training episode is a training row (frequency changes each step).
    assert rows.matrix.shape[0] == int((states >= 0).sum())
    monitor.save(tmp_path / "m.npz")
    loaded = SafetyMonitor.load(tmp_path / "m.npz")
    assert loaded.info.train_on == "prefixes"
    curves = loaded.risk_curves(test)
    online = loaded.online()
    for episode in range(test.n_episodes):
        online.start_episode()
        part = test.episode_slice(episode)
        live = [online.step(q).p for q in test.q_values[part]]
        np.testing.assert_allclose(live, curves.p[part], atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_incremental_presence_replay_equals_sklearn_apply(seed) -> None:
    """The incremental walk (incremental.py) against sklearn's own `apply` on every distinct
    prefix: random corpora with revisits, unseen steps and deep trees, equal bit for bit."""
    from sklearn.ensemble import RandomForestClassifier

    from smarla_logs.monitors.smarla.features import prefix_changes, prefix_rows
    from smarla_logs.monitors.smarla.forest import TreeEnsemble
    from smarla_logs.monitors.smarla.incremental import FlatForest, presence_tree_probabilities

    rng = np.random.default_rng(seed)
    n_states, lengths = 40 + 30 * seed, rng.integers(1, 60, size=80)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    states = rng.integers(-1, n_states, size=offsets[-1])  # -1: unseen
    train = episode_matrix(np.abs(states), offsets, n_states, "presence")
    labels = rng.random(len(lengths)) < 0.3
    forest = RandomForestClassifier(n_estimators=15, max_features=0.5, random_state=seed)
    ensemble = TreeEnsemble.from_sklearn(forest.fit(train, labels))
    rows = prefix_rows(states, offsets, n_states, "presence")
    expected = ensemble.tree_probabilities(rows.matrix)
    change_steps, row_of_step, _ = prefix_changes(states, offsets, "presence")
    np.testing.assert_array_equal(change_steps, rows.row_step)
    np.testing.assert_array_equal(row_of_step, rows.row_of_step)
    episode = np.repeat(np.arange(len(lengths)), lengths)[change_steps]
    rank = np.arange(len(change_steps)) - np.searchsorted(episode, episode)
    got = presence_tree_probabilities(FlatForest.of(ensemble), states[change_steps], episode, rank)
    np.testing.assert_array_equal(got[:-1], expected)
    np.testing.assert_array_equal(got[-1], ensemble.tree_probabilities(np.zeros((1, n_states)))[0])


def test_the_same_fit_writes_the_same_file(cartpole_train, tmp_path) -> None:
    from smarla_logs.monitors.boosted.model import BoostedMonitor

    corpus = cartpole_train.subset(range(200))
    for name, fit in (
        ("smarla", lambda: SafetyMonitor.fit(corpus, d=0.5, trees=10, seed=2)),
        ("hybrid", lambda: BoostedMonitor.fit(corpus, d=0.5, seed=2)),
    ):
        first, second = tmp_path / f"{name}-1.npz", tmp_path / f"{name}-2.npz"
        fit().save(first)
        fit().save(second)
        assert first.read_bytes() == second.read_bytes(), name  # padding bytes included


@pytest.mark.parametrize("lag", [False, True])
def test_replay_counts_unseen_steps_from_its_own_states(cartpole_train, cartpole_test, lag) -> None:
    """The unseen share a replay warns of comes from the risk table's running counts (the
    states transformed once): the same count as transforming every step again."""
    from smarla_logs.pipeline.replay.frames import unseen_steps

    monitor = SafetyMonitor.fit(cartpole_train.subset(range(100)), d=0.05, trees=5, holdout=0)
    test = cartpole_test.subset(range(40))
    states = monitor.abstraction.transform(test.q_values)
    expected = int((states == UNSEEN).sum())
    assert 0 < expected < test.n_steps  # some steps seen, some not: the count can be wrong
    assert (states[test.offsets[1:] - 1] == UNSEEN).any()  # lagged, a last step's own counts
    risk, _ = replay(monitor, test, lag=lag)
    assert unseen_steps(monitor, test, risk, lag=lag) == expected


def test_replay_warns_of_the_share_of_unseen_steps(cartpole_train, cartpole_test) -> None:
    from smarla_logs import api

    monitor = SafetyMonitor.fit(cartpole_train.subset(range(100)), d=0.05, trees=5, holdout=0)
    test = cartpole_test.subset(range(40))
    test.q_values[: test.offsets[30]] += 1e6  # the first 30 episodes' steps in no known state
    share = float((monitor.abstraction.transform(test.q_values) == UNSEEN).mean())
    assert 0.5 < share < 1
    (warning,) = api.replay(monitor, test).warnings
    assert warning.startswith(f"{share:.0%} of the steps are in abstract states")
