"""One vocabulary for every surface (issue 49): one run of `smarla analyse` on a small corpus
(a log of Highway's training and one of its test logs) and `smarla inspect` of its monitor,
read back from every surface a person reads (the terminal, index.md, index.html, the case's
report page and its embedded data, summary.json, inspect's text and --json, the Rerun
recording): each statistic of the rule's decisions under the same name with the same number
(the same rounding), the threshold rounded one way, the statistic the rule reads said in the
same sentence, the promise the same, and the signals by the case's action names."""

from __future__ import annotations

import html
import json
import re
import shutil
from pathlib import Path

import pandas as pd
import pytest
from cli_run import run_cli
from rrd_print import rrd_print

from smarla_logs.base.words import in_words
from smarla_logs.monitors import SUMMARY, AlarmRule, name_of, shown, threshold_text
from smarla_logs.viz.recording import episode_card

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs" / "highway"
ACTIONS = ("lane_left", "idle", "lane_right", "faster", "slower")
NUMBERS = [s for s in SUMMARY if s.key != "criterion"]  # the rule's row, by the summary's keys
# The report's rule row holds the same statistics under the paper's table's keys.
SAME_IN_TABLE_1 = {
    "mean_alarm_step": "decision_avg",
    "mean_steps_left": "remaining_avg",
    "episode_left_pct": "remaining_pct_avg",
}

pytestmark = pytest.mark.slow  # a whole analyse: design choice, replay, report, recording


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("vocabulary")
    for part, name in (
        ("train", "highway-seed0-000.mcap"),
        ("test", "highway-seed1000000-000.mcap"),
    ):
        (folder / "samples" / "highway" / part).mkdir(parents=True)
        shutil.copyfile(SAMPLES / part / name, folder / "samples" / "highway" / part / name)
    analysed = run_cli(["analyse", "samples", "--out", "out"], folder)
    assert analysed.returncode == 0, analysed.stderr
    case = folder / "out" / "highway"
    inspected = run_cli(["inspect", case / "monitor.npz"], folder)
    as_json = run_cli(["inspect", case / "monitor.npz", "--json"], folder)
    assert inspected.returncode == as_json.returncode == 0, inspected.stderr
    page = (case / "report" / "index.html").read_text()
    data = re.search(r'<script type="application/json" id="report-data">(.*?)</script>', page)
    summary = json.loads((case / "report" / "summary.json").read_text())
    rule_row = pd.read_csv(folder / "out" / "summary.csv").iloc[0].to_dict()
    assert rule_row["criterion"] == "rule"  # a hybrid: its own rule, once
    assert rule_row["TP"] > 0, "nothing caught: the timing statistics are not compared"
    return {
        "terminal": analysed.stdout,
        "index.md": _markdown(folder / "out" / "index.md"),
        "index.html": _text(folder / "out" / "index.html"),
        "report.md": _markdown(case / "report" / "index.md"),
        "report.html": _text(case / "report" / "index.html"),
        "page data": json.loads(data.group(1)),
        "summary.json": summary,
        "inspect": inspected.stdout,
        "inspect --json": json.loads(as_json.stdout)["monitors"][0],
        "rule row": rule_row,
        "rule": AlarmRule.from_dict(
            {k: v for k, v in summary["alarm_rule"].items() if k not in EXTRA_RULE_KEYS}
        ),
        "rrd": rrd_print_full(case / "highway.rrd"),
    }


EXTRA_RULE_KEYS = {"description", "statistic_meaning", "threshold_text", "reads"}


def _markdown(page: Path) -> str:
    """A Markdown page as it reads: its escapes undone (names are escaped as text)."""
    return html.unescape(re.sub(r"\\([^\w\s])", r"\1", page.read_text()))


def _text(page: Path) -> str:
    """A page's text (no script, no style): tags to spaces, entities decoded, runs of spaces
    one."""
    text = re.sub(r"<(script|style)\b.*?</\1>", " ", page.read_text(), flags=re.S)
    text = html.unescape(re.sub(r"<[^>]+>", " ", text))
    return re.sub(r"\s+", " ", text)


def rrd_print_full(rrd: Path) -> str:
    import subprocess
    import sys

    printed = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "print", "-vvv", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert printed.returncode == 0, printed.stderr[-2000:]
    assert "/threshold - " in rrd_print(rrd)  # the recording has the threshold's line
    return printed.stdout


def table_cells(text: str, first: str) -> dict[str, str]:
    """The one Markdown or terminal table row whose first cells start with `first`: its header
    name -> its cell."""
    rows = [
        [cell.strip() for cell in re.split(r"[|┃│]", line)[1:-1]]
        for line in text.splitlines()
        if line[:1] and line[:1] in "|┃│" and "---" not in line
    ]
    header = rows[0]
    (row,) = [row for row in rows[1:] if row[0] == first]
    return dict(zip(header, row, strict=True))


def test_every_table_gives_each_statistic_one_name_and_one_number(run) -> None:
    row = run["rule row"]
    expected = {s.name: shown(s.key, row[s.key]) for s in NUMBERS}
    terminal = table_cells(run["terminal"], "rule")
    assert {name: terminal.get(name) for name in expected} == expected
    index = table_cells(run["index.md"], "highway")
    assert {name: index.get(name) for name in expected} == expected
    # index.html: the header names in order, then the case's cells in the same order.
    names = " ".join(expected)
    cells = " ".join(expected.values())
    assert f"alarm rule {names}" in run["index.html"]
    assert f"{run['rule'].describe()} {cells}" in run["index.html"]
    # summary.json: the same numbers as the words beside its machine keys (Table 1's keys).
    words = run["summary.json"]["rule_decisions_shown"]
    for s in NUMBERS:
        key = SAME_IN_TABLE_1.get(s.key, s.key)
        if key in words:
            assert words[key] == {"name": s.name, "text": expected[s.name]}, key
    # The report's rule table: the same names over the same numbers.
    section = run["report.md"].split("## Decisions by the monitor's rule", 1)[1]
    report = table_cells(section.split("\n## ", 1)[0], str(row["TP"]))
    for s in NUMBERS:
        if s.name in report:
            assert report[s.name] == expected[s.name], s.name
    assert {"mean alarm step", "mean steps left", "mean episode left"} <= set(report)


def test_the_alarm_timing_says_the_summarys_names_and_numbers(run) -> None:
    row = run["rule row"]
    timing = (
        f"mean alarm step {shown('mean_alarm_step', row['mean_alarm_step'])} of a mean caught "
        f"length {shown('caught_mean_length', row['caught_mean_length'])}; mean steps left "
        f"{shown('mean_steps_left', row['mean_steps_left'])}, mean episode left "
        f"{shown('episode_left_pct', row['episode_left_pct'])}"
    )
    assert timing in run["report.md"] and timing in run["report.html"]
    for surface in ("report.html", "index.html"):
        assert f"recall {shown('recall', row['recall'])}" in run[surface] or (
            shown("recall", row["recall"]) in run[surface]
        )
    for surface in ("terminal", "index.md", "report.md", "inspect"):  # no other name of it
        for other in ("decision step", "remaining avg", "decision_avg", "episode left %"):
            assert other not in run[surface], (surface, other)


def test_the_threshold_is_rounded_one_way_everywhere(run) -> None:
    rule = run["rule"]
    shown_threshold = threshold_text(rule.threshold)
    described = rule.describe()
    assert f"> {shown_threshold}," in described
    for surface in ("terminal", "index.md", "index.html", "report.md", "report.html", "inspect"):
        assert described in run[surface], surface
    assert run["page data"]["threshold_text"] == shown_threshold
    assert run["page data"]["threshold"] == rule.threshold  # the script compares in full
    assert run["summary.json"]["alarm_rule"]["threshold_text"] == shown_threshold
    assert run["inspect --json"]["alarm_rule"]["threshold_text"] == shown_threshold
    assert f"threshold {shown_threshold}" in run["rrd"]  # the recording's threshold line
    # No page rounds it another way (five decimals was the page's own, issue 49).
    for digits in (2, 3, 5, 6):
        other = re.compile(rf"(?<![\d.]){re.escape(f'{rule.threshold:.{digits}f}')}(?!\d)")
        for surface in ("index.html", "report.html", "index.md", "report.md", "terminal"):
            assert not other.search(run[surface]), (surface, digits)


def test_what_the_rule_reads_and_its_promise_are_one_sentence_everywhere(run) -> None:
    reads = run["summary.json"]["alarm_rule"]["reads"]
    assert reads.startswith(f"the rule reads {run['rule'].statistic}: ")
    assert reads == run["inspect --json"]["alarm_rule"]["reads"]
    for surface in ("terminal", "index.md", "index.html", "inspect"):
        assert reads in run[surface], surface
    for surface in ("report.md", "report.html"):  # a sentence that starts a line
        assert reads[1:] in run[surface], surface
    # One sentence: in the files in the api's words (confidence=C), on the terminal and in
    # inspect in the command's (--confidence C): base/words.py.
    promise = run["rule"].guarantee()
    said = in_words(promise, lambda named: f"--{named.name} {named.value}")
    assert "confidence=C" in promise and "--confidence C" in said
    for surface in ("index.md", "index.html", "report.md", "report.html"):
        assert promise[1:] in run[surface], surface  # its first letter a capital at a start
    for surface in ("terminal", "inspect"):
        assert said[1:] in run[surface], surface
    meaning = run["summary.json"]["alarm_rule"]["statistic_meaning"]
    assert reads.endswith(meaning)


def test_signals_and_q_values_are_named_by_the_cases_actions(run) -> None:
    line = next(x for x in run["terminal"].splitlines() if x.startswith("signals"))
    assert re.search(r"\bq_\d", line) is None, line
    assert re.search(r"Q\((" + "|".join(ACTIONS) + r")\) \d+\.\d%", line), line
    inspected = next(x.strip() for x in run["inspect"].splitlines() if "signals" in x)
    assert inspected == line  # inspect says the same shares by the same names
    names = {g["name"] for g in run["summary.json"]["signal_gains"]}
    assert names <= {f"Q({a})" for a in ACTIONS} | {"t", "q_gap"}


def test_one_step_is_said_in_the_singular() -> None:
    from types import SimpleNamespace

    view = SimpleNamespace(
        unsafe=True, episode_id=3, role="unsafe", termination="collision", length=10, alarm=8,
        first_alarm={"probability": 8}, statistic="probability", abstract_states=False,
        file="a.mcap",
    )  # fmt: skip
    card = episode_card(view, AlarmRule.fixed(0.5, "probability"), "P(t)")
    assert "t=8, 1 step before its end (10.0% of the episode left)" in card
    assert "the rule reads `probability`: P(t)" in card
    assert "1 steps" not in card
    assert name_of("decision_avg") == name_of("mean_alarm_step")  # one statistic, one name
