"""Monitor files written before a header field was renamed (issue 40: `n_trees` became `trees`,
the API's and the CLI's name) still load, under the new name; a file saved now carries only the
new one. tests/data/monitors/*-n_trees.npz were written by the code before the rename (45aeb89):
SMARLA (3 trees, its settings record too) and the step classifier (112 boosted trees)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from repo_paths import REPO, SAMPLES

from smarla_logs.base.errors import MonitorError
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors import load_monitor
from smarla_logs.monitors.monitor_file import write_monitor

OLD = REPO / "tests" / "data" / "monitors"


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
