"""Every CSV/Parquet file has exactly the columns docs/outputs.md documents."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
from synthetic import write_log

from smarla_logs.corpus import load_corpus
from smarla_logs.evaluation.report import write_report
from smarla_logs.monitors.level_search import LevelSearch, LevelTrial
from smarla_logs.monitors.smarla import SafetyMonitor
from smarla_logs.replay import replay

DOC = Path(__file__).resolve().parents[1] / "docs" / "outputs.md"


def documented() -> dict[str, list[str]]:
    """file name -> its documented columns, from the doc's '### name, name' sections."""
    sections = re.split(r"^### ", DOC.read_text(), flags=re.M)[1:]
    columns = {}
    for section in sections:
        heading, body = section.split("\n", 1)
        names = re.findall(r"[\w.]+\.(?:csv|parquet)", heading)
        rows = re.findall(r"^\| ([^|]+?) \|", body, flags=re.M)
        fields = [r for r in rows if r not in ("column",) and not r.startswith("---")]
        for name in names:
            columns[name] = fields
    return columns


def test_outputs_have_the_documented_columns(tmp_path) -> None:
    logs = write_log(tmp_path / "l.mcap", [(i, 6, i % 3 == 0) for i in range(40)])
    corpus = load_corpus([logs])
    monitor = SafetyMonitor.fit(corpus, d=5.0, n_trees=5)
    risk, decisions = replay(monitor, corpus)
    search = LevelSearch(5.0, [LevelTrial(5.0, 10, 0.9, "coarse", 3, 0.9)], [5.0], "test")
    write_report(monitor, corpus, tmp_path / "report", search=search)
    produced = {
        "risk.parquet": list(risk.columns),
        "risk.csv": list(risk.columns),
        "decisions.csv": list(decisions.columns),
    }
    for name in (
        "per_step_metrics.csv",
        "decision_table.csv",
        "f1_milestones.csv",
        "level_search.csv",
    ):
        produced[name] = list(pd.read_csv(tmp_path / "report" / name).columns)
    doc = documented()
    for name, columns in produced.items():
        assert doc[name] == columns, name


def test_analyse_summary_columns_are_documented() -> None:
    from smarla_logs.replay import confusion_summary

    frame = pd.DataFrame(
        {
            "unsafe": [True, False],
            "alarm": [1, None],
            "alarm_upper": [1, None],
            "alarm_probability": [None, None],
            "alarm_lower": [None, 2],
        }
    )
    summary = confusion_summary(frame)
    columns = ["case", "d", "abstract_states", *summary.columns]  # as `analyse` inserts them
    assert documented()["summary.csv"] == columns
