"""docs/archived-runs.md, run block by block in an empty folder: a dataset recorded with
minari.DataCollector becomes logs, a monitor, a report; an old log is annotated with another
agent; the logs go back to Minari."""

from __future__ import annotations

from pathlib import Path

import pytest
from doc_runner import doc_blocks, run_doc

from smarla_logs.corpus import load_corpus

DOC = Path(__file__).resolve().parents[1] / "docs" / "archived-runs.md"

pytestmark = pytest.mark.slow  # starts the smarla command a dozen times


def test_the_doc_writes_files_and_runs_commands_and_python() -> None:
    kinds = {(kind, info.split("=")[0]) for kind, info, _ in doc_blocks(DOC)}
    assert {("python", "file"), ("bash", ""), ("python", "run")} <= kinds


def test_the_doc_runs_from_a_minari_dataset_to_a_report(tmp_path) -> None:
    run_doc(DOC, tmp_path, env={"MINARI_DATASETS_PATH": str(tmp_path / "minari")})
    logs = load_corpus([tmp_path / "logs"])
    assert logs.n_episodes == 120 and 5 <= logs.unsafe.sum() <= 100
    assert (tmp_path / "report" / "index.md").is_file()
    annotated = load_corpus([tmp_path / "annotated"])
    assert annotated.metadata[0].agent_name == "balancer:cautious"
    assert (annotated.states == logs.states).all() and not (
        annotated.q_values == logs.q_values
    ).all()
    assert (tmp_path / "cautious.rrd").stat().st_size > 0
