"""Every CSV/Parquet file has exactly the columns docs/outputs.md documents."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
from synthetic import write_log

from smarla_logs.corpus import load_corpus
from smarla_logs.evaluation.report import evaluate, write_evaluation
from smarla_logs.monitors.level_search import LevelSearch, LevelTrial
from smarla_logs.monitors.smarla.model import SafetyMonitor
from smarla_logs.pipeline.replay.frames import replay_frames as replay

DOC = Path(__file__).resolve().parents[1] / "docs" / "outputs.md"


def documented(*, smarla: bool = True, states: bool = True) -> dict[str, list[str]]:
    """file name -> its documented columns, from the doc's '### name, name' sections; for a
    monitor that is not SMARLA's, or reads no abstract states, without the rows the doc says
    are 'SMARLA only' or 'with abstract states only'."""
    sections = re.split(r"^### ", DOC.read_text(), flags=re.M)[1:]
    columns = {}
    for section in sections:
        heading, body = section.split("\n", 1)
        names = re.findall(r"[\w.]+\.(?:csv|parquet)", heading)
        # the first column's name and the last's meaning (a table may name how it is shown)
        rows = re.findall(r"^\| ([^|]+?) \|.*\| ([^|]+?) \|$", body, flags=re.M)
        fields = [
            name
            for name, meaning in rows
            if name != "column"
            and (smarla or not meaning.startswith("SMARLA only"))
            and (states or not meaning.startswith("with abstract states only"))
        ]
        for name in names:
            columns[name] = fields
    return columns


def test_outputs_have_the_documented_columns(tmp_path) -> None:
    logs = write_log(tmp_path / "l.mcap", [(i, 6, i % 3 == 0) for i in range(40)])
    corpus = load_corpus([logs])
    monitor = SafetyMonitor.fit(corpus, d=5.0, trees=5)
    risk, decisions = replay(monitor, corpus)
    search = LevelSearch(5.0, [LevelTrial(5.0, 10, 0.9, "coarse", 3, 0.9)], [5.0], "test")
    write_evaluation(evaluate(monitor, corpus, search=search), tmp_path / "report")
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


def test_a_hybrids_outputs_leave_out_what_does_not_apply(tmp_path) -> None:
    """No bounds, no paper's criteria, no unseen states for a boosted model on the step
    features: those columns (and the paper's decision table) are absent, not 0."""
    from test_calibration import write_shared_prefix_corpus

    from smarla_logs.monitors import BoostedMonitor

    corpus = load_corpus([write_shared_prefix_corpus(tmp_path / "l.mcap", 80, 1)])
    monitor = BoostedMonitor.fit(corpus, feature_set="step")
    assert monitor.abstraction is None
    risk, decisions = replay(monitor, corpus)
    write_evaluation(evaluate(monitor, corpus), tmp_path / "report")
    doc = documented(smarla=False, states=False)
    assert list(risk.columns) == doc["risk.parquet"]
    assert list(decisions.columns) == doc["decisions.csv"]
    assert {"episode_id", "alarm"} <= set(decisions.columns)
    assert not (tmp_path / "report" / "decision_table.csv").exists()
    per_step = pd.read_csv(tmp_path / "report" / "per_step_metrics.csv")
    assert per_step.criterion.unique().tolist() == ["rule"]
    assert "SMARLA evaluation" not in (tmp_path / "report" / "index.md").read_text()


def test_analyse_summary_columns_are_documented(tmp_path) -> None:
    """analyse's table: a hybrid case has one row (its rule), a SMARLA case its rule and the
    paper's rule per criterion, named so; d and abstract_states only where some monitor reads
    abstract states, empty (not 0) for one that does not."""
    from types import SimpleNamespace

    from smarla_logs import api
    from smarla_logs.monitors import BoostedMonitor
    from smarla_logs.pipeline.analyse import analysis_table

    logs = write_log(tmp_path / "l.mcap", [(i, 6, i % 3 == 0) for i in range(40)])
    corpus = load_corpus([logs])
    cases = {}
    for name, monitor in (
        ("a", SafetyMonitor.fit(corpus, d=5.0, trees=5)),
        ("b", BoostedMonitor.fit(corpus, feature_set="step")),
    ):
        replayed = api.replay(monitor, corpus, allow_training_episodes=True)
        cases[name] = SimpleNamespace(fitted=SimpleNamespace(monitor=monitor), replayed=replayed)
    table = analysis_table(cases)
    assert documented()["summary.csv"] == list(table.columns)
    assert table.criterion.tolist() == [
        "rule",
        "paper: upper >= 0.5",
        "paper: probability >= 0.5",
        "paper: lower >= 0.5",
        "rule",
    ]
    hybrid = table[table.case == "b"].iloc[0]
    assert pd.isna(hybrid.d) and pd.isna(hybrid.abstract_states)
    alone = analysis_table({"b": cases["b"]})
    assert list(alone.columns) == documented(states=False)["summary.csv"]
