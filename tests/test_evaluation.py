"""Evaluation semantics on tiny hand-made episodes whose answers are known."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import accuracy_score, f1_score, precision_score, recall_score

from smarla_logs.corpus import Corpus
from smarla_logs.evaluation.decisions import decision_table
from smarla_logs.monitors import RiskCurves
from smarla_logs.monitors.curves import (
    carried_values,
    classification_metrics,
    per_step_curves,
    plateau_step,
)


def hand_corpus(lengths: list[int], unsafe: list[bool]) -> Corpus:
    n = sum(lengths)
    e = len(lengths)
    return Corpus(
        states=np.zeros((n, 1)),
        actions=np.zeros(n, np.int32),
        q_values=np.zeros((n, 2)),
        rewards=np.zeros(n),
        offsets=np.concatenate([[0], np.cumsum(lengths)]),
        episode_id=np.arange(e),
        seed=np.arange(e),
        unsafe=np.array(unsafe),
        termination=np.array(["x"] * e),
        episode_return=np.zeros(e),
        final_state=np.zeros((e, 1)),
        reset=np.array([""] * e),
        file_index=np.zeros(e, np.int32),
        files=["hand"],
    )


def hand_curves(corpus: Corpus, p: list[float], sigma: float = 0.0) -> RiskCurves:
    p = np.array(p, dtype=float)
    episode = corpus.step_episode
    t = np.arange(corpus.n_steps) - corpus.offsets[:-1][episode]
    half = 1.96 * sigma / 10
    return RiskCurves(
        episode, t, p, np.full_like(p, sigma), p - half, p + half, np.zeros(len(p), np.int64)
    )


def test_carry_forward_keeps_the_last_value() -> None:
    values = np.array([0.1, 0.9, 0.2, 0.3, 0.4, 0.7])
    carried = carried_values(values, np.array([0, 2, 6]))
    assert carried.tolist() == [[0.1, 0.9, 0.9, 0.9], [0.2, 0.3, 0.4, 0.7]]


def test_per_step_metrics_equal_sklearn() -> None:
    rng = np.random.default_rng(0)
    labels = rng.random(40) < 0.3
    predicted = rng.random((40, 25)) < 0.4
    metrics = classification_metrics(predicted, labels)
    for t in range(25):
        y_pred = predicted[:, t]
        assert metrics["accuracy"][t] == pytest.approx(accuracy_score(labels, y_pred))
        for name, function in (
            ("precision_weighted", precision_score),
            ("recall_weighted", recall_score),
            ("f1_weighted", f1_score),
        ):
            expected = function(labels, y_pred, average="weighted", zero_division=0)
            assert metrics[name][t] == pytest.approx(expected, abs=1e-12)
        assert metrics["f1_macro"][t] == pytest.approx(
            f1_score(labels, y_pred, average="macro", zero_division=0), abs=1e-12
        )


def test_not_sticky_per_step_but_sticky_decisions() -> None:
    # Episode 0 (unsafe, 4 steps): crosses 0.5 at t=1, falls back at t=2, ends above at t=3.
    # Episode 1 (safe, 2 steps): above at t=0 only (a false alarm for the decision table).
    # Episode 2 (unsafe, 3 steps): never above.
    corpus = hand_corpus([4, 2, 3], [True, False, True])
    curves = hand_curves(corpus, [0.1, 0.6, 0.2, 0.8, 0.7, 0.1, 0.0, 0.1, 0.2])
    per_step = per_step_curves(curves, corpus, 0.5)
    probability = per_step[per_step.criterion == "probability"]
    # t=2: episode 0 fell back below T, so it counts as a miss there (re-thresholded each t).
    accuracy = probability.accuracy.to_numpy()
    assert accuracy.tolist() == pytest.approx([0 / 3, 2 / 3, 1 / 3, 2 / 3])
    table = decision_table(curves, corpus, thresholds=(0.5,))
    row = table[table.criterion == "probability"].iloc[0]
    assert (row.TP, row.FP, row.FN, row.TN) == (1, 1, 1, 0)
    # Remaining steps n - j - 1 = 4 - 1 - 1 = 2, share 2/4.
    assert row.decision_min == row.decision_max == 1
    assert row.remaining_avg == 2 and row.remaining_pct_avg == pytest.approx(50.0)


def test_bounds_change_the_decision() -> None:
    corpus = hand_corpus([3], [True])
    curves = hand_curves(corpus, [0.45, 0.48, 0.52], sigma=0.2)  # half-width 0.0392
    table = decision_table(curves, corpus, thresholds=(0.5,)).set_index("criterion")
    assert table.loc["upper", "decision_min"] == 1  # 0.48 + 0.039 >= 0.5
    assert table.loc["probability", "decision_min"] == 2
    assert np.isnan(table.loc["lower", "decision_min"])  # 0.52 - 0.039 < 0.5


def test_plateau_step() -> None:
    assert plateau_step(np.array([0.2, 0.5, 0.9, 0.95, 0.951, 0.95])) == 3
    assert plateau_step(np.array([1.0, 1.0])) == 0


@pytest.mark.slow
def test_evaluate_writes_the_report_folder(tmp_path: Path) -> None:
    import json

    from cli_run import run_cli

    samples = Path(__file__).resolve().parents[1] / "sample_logs" / "mountaincar"
    monitor = tmp_path / "m.npz"
    train = ["train", samples / "train", "--d", "0.5", "--trees", "20", "--model", "smarla"]
    result = run_cli([*train, "--out", monitor], tmp_path)
    assert result.returncode == 0, result.stderr
    report = tmp_path / "report"
    result = run_cli(["evaluate", monitor, samples / "test", "--out", report], tmp_path)
    assert result.returncode == 0, result.stderr
    for name in (
        "index.md",
        "summary.json",
        "decision_table.csv",
        "per_step_metrics.csv",
        "f1_curves.png",
        "risk_examples.png",
        "thresholds.png",
        "index.html",
        "assets/plotly-basic.min.js",
    ):
        assert (report / name).stat().st_size > 0, name
    summary = json.loads((report / "summary.json").read_text())
    assert {row["threshold"] for row in summary["decision_table"]} == {0.25, 0.5, 0.75}
    index = (report / "index.md").read_text()
    assert "![f1_curves.png](f1_curves.png)" in index
    assert index.startswith("# Evaluation: mountaincar: SMARLA monitor (SMARLA forest of 20")
    assert "| paper: upper >= 0.5 |" in index  # the paper's rule, named as such


@pytest.mark.slow
def test_reproduce_tiny_runs_and_caches(tmp_path: Path) -> None:
    import json
    import subprocess
    import sys

    command = [
        sys.executable,
        "-m",
        "smarla_logs.cli",
        "reproduce",
        "--case",
        "cartpole",
        "--scale",
        "tiny",
        "--jobs",
        "1",  # 180 episodes record faster here than two workers start
        "--out",
        str(tmp_path),
    ]
    first = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    text = (tmp_path / "results.md").read_text()
    assert "| cartpole | default | upper |" in text and "(22 / 41.36 / 105)" in text
    assert "| cartpole | paper |" in text and "| cartpole | calibrated |" in text
    assert "Monitors side by side" in text and "| hybrid |" in text
    # The rerun, all cached, as a script reads it: the document on stdout, the log on stderr.
    second = subprocess.run([*command, "--json"], capture_output=True, text=True, timeout=600)
    assert second.returncode == 0
    assert second.stderr.count("cached") >= 10
    document = json.loads(second.stdout, parse_constant=refuse_non_json)  # strict: no NaN
    assert document["results_md"] == str(tmp_path / "results.md")
    cartpole = document["cases"]["cartpole"]
    upper = next(
        r for r in cartpole["variants"]["default"]["paper_rule"] if r["criterion"] == "upper"
    )
    # the numbers results.md quotes on that row (the paper's follow them in brackets)
    row = next(
        line for line in text.splitlines() if line.startswith("| cartpole | default | upper |")
    )
    assert (
        f" / {upper['decision_avg']:.2f} / " in row and f"{upper['TP']}/{upper['unsafe']} " in row
    )
    assert upper["unsafe"] == cartpole["logs"]["test"]["unsafe"] > 0
    assert cartpole["calibrated"]["comparison"] and cartpole["logs"]["test"]["episodes"] > 0


def refuse_non_json(constant):
    raise AssertionError(f"{constant} is not JSON")


def first_crossing(values, threshold: float, strict: bool) -> int | None:
    """Where a curve first crosses, stepped through by hand."""
    for step, value in enumerate(values):
        if (value > threshold) if strict else (value >= threshold):
            return step
    return None


def check_figures(figures, rule, curves, corpus, first_alarm) -> None:
    """Every drawn alarm is where its curve (the rule's statistic) first crosses the drawn
    threshold, and is the decision's; no two lines of a figure are the same line."""
    from smarla_logs.evaluation.figures import Line

    for panel in figures.risk_examples:
        episode = int(np.flatnonzero(corpus.episode_id == panel.episode_id)[0])
        expected = curves.value(rule.statistic)[corpus.episode_slice(episode)]
        assert panel.statistic == rule.statistic and np.array_equal(panel.values, expected)
        assert panel.threshold == rule.threshold
        step = first_crossing(panel.values, panel.threshold, rule.kind == "calibrated")
        assert panel.alarm_step == step
        assert (first_alarm[episode] if first_alarm[episode] >= 0 else None) == step
        if step is not None:
            assert panel.alarm_value == panel.values[step]
    for lines in (figures.f1_curves, figures.thresholds_left, figures.thresholds_fp):
        assert all(isinstance(line, Line) for line in lines) and lines
        for i, a in enumerate(lines):
            for b in lines[i + 1 :]:
                same = np.array_equal(a.x, b.x) and np.allclose(a.y, b.y, equal_nan=True)
                assert not same, (a.label, b.label)
    if figures.rule_point is not None:
        assert figures.rule_point[0] == rule.threshold


def test_figures_draw_the_rules_statistic_and_alarm_where_it_first_crosses() -> None:
    from smarla_logs.evaluation.figures import build_figures
    from smarla_logs.monitors import AlarmRule, per_step_curves, per_step_rule_curve
    from smarla_logs.scoring import first_alarm_steps, rule_flags

    corpus = hand_corpus([4, 3, 5], [True, False, True])
    curves = hand_curves(corpus, [0.1, 0.2, 0.9, 0.9, 0.3, 0.95, 0.2, 0.1, 0.6, 0.5, 0.7, 0.9])
    # A combined statistic that crosses where P does not (the hybrid's case in the issue).
    curves.extra["combined"] = np.array([0.2, 0.8, 0.1, 0.1, 0.1, 0.3, 0.2, 0.1, 0.1, 0.2, 0.9, 1])
    rule = AlarmRule("calibrated", "combined", 0.7, false_alarm_rate=0.05)
    first = first_alarm_steps(corpus, rule_flags(curves, rule))
    assert first.tolist() == [1, -1, 3]
    # Bounds equal to P (no spread): the paper's three F1 lines are one line.
    per_step = pd.concat([per_step_rule_curve(curves, corpus, rule),
                          per_step_curves(curves, corpus, 0.5)])  # fmt: skip
    row = {"remaining_pct_avg": 50.0, "FP": 0}
    figures = build_figures(
        curves=curves, corpus=corpus, rule=rule, picks={"unsafe": 0, "safe": 1, "late": 2},
        per_step=per_step, paper_table=decision_table(curves, corpus), rule_row=row,
        threshold=0.5, bounds=False,
    )  # fmt: skip
    check_figures(figures, rule, curves, corpus, first)
    assert [p.alarm_step for p in figures.risk_examples] == [1, None, 3]
    assert all(p.band is None and not p.others for p in figures.risk_examples)
    assert any(" = " in line.label for line in figures.f1_curves)  # merged, named both


@pytest.mark.parametrize("model", ["smarla", "hybrid"])
def test_evaluation_figures_of_a_fitted_monitor(model, tmp_path) -> None:
    from test_calibration import write_shared_prefix_corpus

    from smarla_logs.corpus import load_corpus
    from smarla_logs.evaluation.report import evaluate
    from smarla_logs.monitors import BoostedMonitor, SafetyMonitor

    train = load_corpus([write_shared_prefix_corpus(tmp_path / "train.mcap", 120, 1)])
    test = load_corpus([write_shared_prefix_corpus(tmp_path / "test.mcap", 40, 2)])
    if model == "smarla":
        monitor = SafetyMonitor.fit(train, d=0.5, trees=10)
    else:
        monitor = BoostedMonitor.fit(train)
    e = evaluate(monitor, test)
    check_figures(e.figures, e.rule, e.curves, test, e.first_alarm)
    assert any(p.alarm_step is not None for p in e.figures.risk_examples)
    bands = [p.band is not None for p in e.figures.risk_examples]
    assert all(bands) if model == "smarla" else not any(bands)
    criteria = e.per_step.criterion.unique().tolist()
    assert criteria == (
        ["rule", "upper", "probability", "lower"] if model == "smarla" else ["rule"]
    )
    assert (e.table is not None) == (model == "smarla")
