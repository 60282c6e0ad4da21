"""Every table whole (issue 49): no declared column left blank on any surface that shows the
decisions, on a small run: the terminal table of `smarla replay` (and of `analyse`, the same
printer), analyse's table of cases (summary.csv, index.md, index.html), the report's decision
tables (decision_table.csv, the rule's row in index.md) and summary.json. A column a decision
has no number for (the timing of a rule that caught nothing) shows "-", never a blank."""

from __future__ import annotations

import json
import math
import re
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from synthetic import write_log

from smarla_logs import api
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors import (
    DECISION_TABLE,
    SUMMARY,
    SUMMARY_COLUMNS,
    SUMMARY_NAMES,
    BoostedMonitor,
    SafetyMonitor,
    decision_row,
    name_of,
    summary_row,
)
from smarla_logs.pipeline.analyse import analysis_table

# Whose timing is a mean over the caught unsafe episodes: none where none was caught.
TIMING = ("mean_alarm_step", "caught_mean_length", "mean_steps_left", "episode_left_pct")
TABLE_TIMING = tuple(
    f"{kind}_{stat}" for kind in ("decision", "remaining") for stat in ("min", "avg", "max")
) + ("remaining_pct_avg",)


def _missing(value) -> bool:
    return value is None or value is pd.NA or (isinstance(value, float) and math.isnan(value))


def blanks(rows: list[dict], declared, timing) -> list[str]:
    """The declared columns a row lacks or leaves empty; a timing column may be empty only in
    a row that caught no unsafe episode."""
    found = []
    for i, row in enumerate(rows):
        for column in declared:
            if column not in row:
                found.append(f"row {i}: no {column}")
            elif _missing(row[column]) and not (column in timing and row["TP"] == 0):
                found.append(f"row {i}: {column} empty")
    return found


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tables")
    logs = write_log(folder / "l.mcap", [(i, 6 + i % 5, i % 3 == 0) for i in range(45)])
    corpus = load_corpus([logs])
    smarla = SafetyMonitor.fit(corpus, d=5.0, trees=5)
    smarla.save(folder / "smarla.npz")
    hybrid = BoostedMonitor.fit(corpus, feature_set="step")
    return SimpleNamespace(folder=folder, logs=logs, corpus=corpus, smarla=smarla, hybrid=hybrid)


def terminal_table(printed: str) -> tuple[list[str], list[list[str]]]:
    """(header, rows of cells) of the one box table rich printed."""
    lines = [line for line in printed.splitlines() if line[:1] in "┃│"]
    cells = [[cell.strip() for cell in re.split("[┃│]", line)[1:-1]] for line in lines]
    return cells[0], cells[1:]


def test_the_summary_row_is_the_decision_rows_numbers() -> None:
    first = np.array([0, 3, 0, -1, 0, -1, -1])
    lengths = np.array([10, 8, 4, 6, 20, 20, 20])
    unsafe = np.array([True, True, True, True, False, False, False])
    row, table = summary_row(first, lengths, unsafe), decision_row(first, lengths, unsafe)
    assert list(row) == list(SUMMARY_NAMES[1:])
    assert (row["mean_alarm_step"], row["mean_steps_left"], row["episode_left_pct"]) == (
        table["decision_avg"],
        table["remaining_avg"],
        table["remaining_pct_avg"],
    )
    assert row["caught_mean_length"] == table["decision_avg"] + table["remaining_avg"] + 1


def documented(table: str) -> dict[str, tuple[str, str]]:
    """docs/outputs.md's table of `table`: column -> (shown as, meaning)."""
    from test_outputs import DOC

    section = DOC.read_text().split(f"### {table}", 1)[1].split("\n### ", 1)[0]
    rows = re.findall(r"^\| ([^|]+?) \| ([^|]+?) \| [^|]+ \| ([^|]+?) \|$", section, flags=re.M)
    return {key: (name, meaning) for key, name, meaning in rows}


def test_the_summary_columns_are_the_documented_ones() -> None:
    """Each statistic's name and sentence in docs/outputs.md are the vocabulary's, in the
    summary's table and the paper's decision table alike (one name for one statistic)."""
    docs = documented("summary.csv")
    assert [(name, docs.get(name, (None, None))[1]) for name in SUMMARY_NAMES] == list(
        SUMMARY_COLUMNS
    )
    table = documented("decision_table.csv")
    for statistics, doc in ((SUMMARY, docs), (DECISION_TABLE, table)):
        assert [doc.get(s.key) for s in statistics if s.key in doc] == [
            (s.name, s.sentence) for s in statistics if s.key in doc
        ]
    assert set(decision_row([0], [1], [True])) <= set(table)  # every column it writes
    assert table["decision_avg"] == docs["mean_alarm_step"]  # one statistic, one name


def test_the_replay_terminal_table_fills_every_column_it_declares(small) -> None:
    from cli_run import run_cli

    out = small.folder / "replay"
    args = ["replay", small.folder / "smarla.npz", small.logs, "--out", out]
    result = run_cli([*args, "--allow-training-episodes"], small.folder)
    assert result.returncode == 0, result.stderr
    header, rows = terminal_table(result.stdout)
    assert header == [name_of(column) for column in SUMMARY_NAMES]
    assert len(rows) == 4  # the rule, the paper's three criteria
    assert all(len(row) == len(header) and all(row) for row in rows), rows
    caught = [dict(zip(SUMMARY_NAMES, row, strict=True)) for row in rows if row[1] != "0"]
    assert caught, "nothing caught: the timing columns are not tested"
    assert all(row[column] != "-" for row in caught for column in TIMING)


def test_a_replay_in_one_process_and_by_file_give_the_same_whole_result(small, tmp_path) -> None:
    here = api.replay(small.smarla, [small.logs], allow_training_episodes=True)
    there = api.replay(
        small.smarla, [small.logs], tmp_path / "out", partitioned=True,
        allow_training_episodes=True,
    )  # fmt: skip
    pd.testing.assert_frame_equal(there.decisions, here.decisions)
    pd.testing.assert_frame_equal(there.summary, here.summary)
    assert (there.steps, there.warnings, there.training_episodes, there.lost) == (
        here.steps,
        here.warnings,
        here.training_episodes,
        here.lost,
    )
    assert list(here.summary.columns) == list(SUMMARY_NAMES)
    assert not blanks(here.summary.to_dict("records"), SUMMARY_NAMES, TIMING)


def test_analyses_table_of_cases_is_whole(small, tmp_path) -> None:
    from smarla_logs.pipeline.analyse import write_analysis_pages

    cases = {}
    for name, monitor in (("a", small.smarla), ("b", small.hybrid)):
        replayed = api.replay(monitor, small.corpus, allow_training_episodes=True)
        report = {
            "monitor": {"model_name": name, "design": "d"},
            "alarm_rule": {"description": monitor.rule.describe()},
        }
        cases[name] = SimpleNamespace(
            fitted=SimpleNamespace(monitor=monitor, corpus=small.corpus), replayed=replayed,
            report=report,
            test=small.corpus,
        )  # fmt: skip
    table = analysis_table(cases)  # summary.csv
    rows = table.to_dict("records")
    assert not blanks(rows, SUMMARY_NAMES, TIMING)
    assert any(row["TP"] for row in rows)
    output = SimpleNamespace(folder=tmp_path, final=tmp_path)
    write_analysis_pages(output, tmp_path, None, table, results=cases, failed={})
    index = (tmp_path / "index.md").read_text()
    lines = [line for line in index.splitlines() if line.startswith("|")]
    header = [cell.strip() for cell in lines[0].strip("|").split("|")]
    assert header == [name_of(column) for column in table.columns]  # by the vocabulary's names
    for line in lines[2:]:
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        assert len(cells) == len(header) and all(cells), line
    page = (tmp_path / "index.html").read_text()
    body = page.split('<table id="cases">', 1)[1].split("</table>", 1)[0]
    declared = re.findall(r"<th>", body.split("</thead>")[0])
    for row in re.findall(r"<tr><td>.*?</tr>", body.split("<tbody>", 1)[1]):
        assert len(re.findall(r"<td[ >]", row)) == len(declared), row
        assert "<td></td>" not in row and "<td>%</td>" not in row, row


def test_the_reports_decision_tables_and_summary_json_are_whole(small, tmp_path) -> None:
    from smarla_logs.evaluation.report import evaluate, write_evaluation

    summary = write_evaluation(evaluate(small.smarla, small.corpus), tmp_path / "report")
    saved = json.loads((tmp_path / "report" / "summary.json").read_text())
    table = pd.read_csv(tmp_path / "report" / "decision_table.csv")
    declared = list(table.columns)
    assert declared[:2] == ["threshold", "criterion"]
    for rows in (table.to_dict("records"), saved["decision_table"], summary["decision_table"]):
        assert not blanks(rows, declared, TABLE_TIMING), rows
    rule = saved["rule_decisions"]
    assert not blanks([rule], [*decision_row([0], [1], [True]), "recall", "fp_rate"], TABLE_TIMING)
    index = (tmp_path / "report" / "index.md").read_text()
    rule_table = index.split("## Decisions by the monitor's rule", 1)[1].split("\n\n|", 1)[1]
    header, _, row = ("|" + rule_table).splitlines()[:3]
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    assert len(cells) == len(header.strip("|").split("|")) and all(cells), row
