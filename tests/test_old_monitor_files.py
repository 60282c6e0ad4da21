"""Monitor files written before a header field was renamed (issue 40: `n_trees` became `trees`,
the API's and the CLI's name) still load, under the new name; a file saved now carries only the
new one. tests/data/monitors/*-n_trees.npz were written by the code before the rename (45aeb89):
SMARLA (3 trees, its settings record too) and the step classifier (112 boosted trees)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from repo_paths import REPO, SAMPLES

from smarla_logs.base.errors import MonitorError
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors import load_monitor
from smarla_logs.monitors.monitor_file import write_monitor

OLD = REPO / "tests" / "data" / "monitors"
RUN_FIELDS = ("versions", "checksum", "signature")  # what names the run that wrote a file


def _raw(path) -> tuple[dict, dict]:
    """The header as written (no renaming) and the arrays."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files if name != "header"}
        return json.loads(str(data["header"])), arrays


@pytest.mark.parametrize(("name", "trees"), [("smarla-n_trees.npz", 3), ("step-n_trees.npz", 112)])
def test_a_file_with_the_old_name_loads_and_is_saved_with_the_new(tmp_path, name, trees) -> None:
    old, _ = _raw(OLD / name)
    assert old["info"]["n_trees"] == trees and "trees" not in old["info"]
    monitor = load_monitor(OLD / name)
    assert monitor.info.trees == trees
    if "n_trees" in old["params"]:
        assert monitor.params.trees == trees
    monitor.save(tmp_path / "new.npz")
    new, _ = _raw(tmp_path / "new.npz")
    for part in ("info", "params"):
        assert "n_trees" not in new[part]
    assert new["info"]["trees"] == trees
    corpus = load_corpus([SAMPLES / "cartpole" / "test"]).subset(range(20))
    again = load_monitor(tmp_path / "new.npz")
    assert np.array_equal(monitor.risk_curves(corpus).p, again.risk_curves(corpus).p)


def test_a_file_with_both_names_is_refused(tmp_path) -> None:
    header, arrays = _raw(OLD / "smarla-n_trees.npz")
    for written in ("checksum", "signature", "versions"):
        header.pop(written, None)
    header["info"]["trees"] = header["info"]["n_trees"]
    write_monitor(tmp_path / "both.npz", header, arrays)
    with pytest.raises(MonitorError, match="both.npz: malformed .*both 'n_trees' and 'trees'"):
        load_monitor(tmp_path / "both.npz")


# Issue 47: files the shipped models wrote before the interface became any model's
# (tests/data/monitors/before-interface, written by the code at issue-47-house with its
# written_by.py: fits on 200 Cart-Pole training episodes, the combination on the
# highway sample) load, replay to the same decisions and P, and are saved again unchanged.
BEFORE = OLD / "before-interface"
EXPECTED = json.loads((BEFORE / "expected.json").read_text())


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_a_file_written_before_the_interface_replays_to_the_same_decisions(name, tmp_path):
    import hashlib

    from smarla_logs.pipeline.replay.frames import replay_frames as replay

    expected = EXPECTED[name]
    monitor = load_monitor(BEFORE / f"{name}.npz")
    assert monitor.design == expected["design"]
    test = load_corpus([SAMPLES / expected["test"] / "test"]).subset(range(60))
    risk, decisions = replay(monitor, test)
    assert list(risk.columns) == expected["risk_columns"]
    p = np.ascontiguousarray(risk["p"].to_numpy()).tobytes()
    assert hashlib.sha256(p).hexdigest() == expected["p_sha256"]
    for column, first in expected["first_alarms"].items():
        assert [None if v is pd.NA else int(v) for v in decisions[column]] == first, column
    # Saved again, the same file: its record, settings and arrays as they were written.
    monitor.save(tmp_path / "again.npz")
    (old, old_arrays), (new, new_arrays) = (
        _raw(BEFORE / f"{name}.npz"),
        _raw(tmp_path / "again.npz"),
    )
    for part in ("info", "params", "n_features", "format"):
        assert new[part] == old[part], part
    # Saved again, the file is marked as holding its record of episodes (it does: the fit's
    # episode_digests), as every file a fit writes now is; nothing else of it differs.
    assert new.pop("episode_record", False) is (old["info"].get("episode_digests") is not None)
    assert {k: v for k, v in new.items() if k not in RUN_FIELDS} == {
        k: v for k, v in old.items() if k not in RUN_FIELDS
    }
    assert old_arrays.keys() == new_arrays.keys()
    for key, array in old_arrays.items():
        assert array.dtype == new_arrays[key].dtype and np.array_equal(array, new_arrays[key])
