"""A fit's hold-out record: one typed shape in memory, the file's record unchanged."""

from __future__ import annotations

import json

import pytest

from smarla_logs.monitors import HoldoutReport, MonitorInfo

ROW = {"precision": 1.0, "recall": 0.5, "f1-score": 0.667, "support": 4}
SMARLA_RECORD = {
    "safe": ROW,
    "unsafe": ROW,
    "accuracy": 0.9,
    "macro avg": ROW,
    "weighted avg": ROW,
    "n_train": 7,
    "n_test": 3,
    "test_episodes": [4, 0, 2],
}
HYBRID_RECORD = {"n_train": 7, "n_test": 3, "test_episodes": [4, 0, 2]}
EARLY_RECORD = {"safe": ROW, "macro avg": ROW, "n_train": 7, "n_test": 3}  # no test_episodes


@pytest.mark.parametrize("record", [SMARLA_RECORD, HYBRID_RECORD, EARLY_RECORD])
def test_a_files_record_reads_and_writes_back_the_same(record) -> None:
    report = HoldoutReport.from_record(json.loads(json.dumps(record)))
    assert json.dumps(report.to_record()) == json.dumps(record)  # key order included


def test_both_models_records_read_alike() -> None:
    smarla, hybrid = (
        HoldoutReport.from_record(SMARLA_RECORD),
        HoldoutReport.from_record(HYBRID_RECORD),
    )
    assert (smarla.n_test, smarla.test_episodes) == (hybrid.n_test, hybrid.test_episodes)
    assert [name for name, _ in smarla.rows] == ["safe", "unsafe", "macro avg", "weighted avg"]
    assert hybrid.rows == [] and hybrid.macro_f1(missing=-1.0) == -1.0
    assert smarla.macro_f1(missing=-1.0) == 0.667


def test_no_hold_out_is_none_in_memory_and_empty_in_the_file() -> None:
    assert HoldoutReport.from_record({}) is None
    info = MonitorInfo(
        case="c",
        n_actions=2,
        action_names=["a", "b"],
        d=1.0,
        features="presence",
        trees=1,
        seed=0,
        agent_sha256="0" * 64,
        corpus_fingerprint="f",
        train_episodes=3,
        train_unsafe=1,
        holdout_report={},
    )
    assert info.holdout_report is None and info.to_record()["holdout_report"] == {}


@pytest.mark.parametrize(
    "record",
    [[], "x", {"n_train": -1}, {"n_test": True}, {"test_episodes": "0"}, {"test_episodes": [1.5]}],
)
def test_a_malformed_record_is_a_value_error(record) -> None:
    with pytest.raises(ValueError, match="holdout_report"):
        HoldoutReport.from_record(record)


def test_a_smarla_file_with_a_forged_record_is_refused_in_one_line(tmp_path) -> None:
    from forge_monitors import arrays_of, rewrite
    from synthetic import write_log

    from smarla_logs.base.errors import MonitorError
    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors import SafetyMonitor, load_monitor

    corpus = load_corpus([write_log(tmp_path / "l.mcap", [(i, 6, i % 3 == 0) for i in range(40)])])
    monitor = SafetyMonitor.fit(corpus, d=5.0, trees=5)
    path = tmp_path / "m.npz"
    monitor.save(path)
    assert load_monitor(path).info.holdout_report == monitor.info.holdout_report
    assert monitor.info.holdout_report.rows  # SMARLA's held-out episodes scored whole
    header, arrays = arrays_of(path)
    header["info"]["holdout_report"] = [1]
    rewrite(path, header, arrays)
    with pytest.raises(MonitorError, match=r"m.npz: malformed monitor file \(holdout_report is"):
        load_monitor(path)
