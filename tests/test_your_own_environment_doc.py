"""docs/your-own-environment.md, run as a stranger would: every block in order, in an empty
folder (files written, shell lines run, Python run), on an environment the project does not
ship. A step that fails fails the test, so the doc cannot drift from the tool."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from doc_runner import doc_blocks, run_doc
from rrd_print import rrd_print

DOC = Path(__file__).resolve().parents[1] / "docs" / "your-own-environment.md"

pytestmark = pytest.mark.slow  # records and trains on ~700 episodes


def test_the_doc_has_each_kind_of_step() -> None:
    kinds = {(kind, info.split("=")[0]) for kind, info, _ in doc_blocks(DOC)}
    assert {("python", "file"), ("bash", ""), ("python", "run")} <= kinds


def test_the_doc_runs_from_zero_to_a_report_and_a_recording(tmp_path) -> None:
    run_doc(DOC, tmp_path)
    # No line of the package knows Acrobot: the analyser worked from the logs alone.
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert summary["case"] == "acrobot" and (tmp_path / "report" / "index.md").is_file()
    assert (tmp_path / "replay" / "risk.parquet").is_file()
    for rrd in ("acrobot.rrd", "acrobot-scene.rrd", "my-loop.rrd"):
        assert (tmp_path / rrd).stat().st_size > 0
    assert len(list((tmp_path / "pictures-scene").glob("acrobot-episode*.png"))) >= 2
    assert "scene/dynamic/lines" in rrd_print(tmp_path / "acrobot-scene.rrd")
    assert (tmp_path / "my-loop.mcap").is_file()
