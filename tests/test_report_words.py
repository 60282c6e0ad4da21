"""Every number in words where it is shown (cheap: hand-made decisions, no fit): the alarm
timing beside the alarm step, the alarms at t=0 counted and explained, Q-values by the case's
action names."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from smarla_logs.evaluation.describe import alarm_timing, first_step_text, signal_name
from smarla_logs.evaluation.html_report import write_analysis_html
from smarla_logs.monitors import decision_row
from smarla_logs.scoring import confusion_summary

# Four unsafe episodes (alarms at t=0, t=3, t=0, none) and three safe ones (t=0, none, none).
FIRST = np.array([0, 3, 0, -1, 0, -1, -1])
LENGTHS = np.array([10, 8, 4, 6, 20, 20, 20])
UNSAFE = np.array([True, True, True, True, False, False, False])


def test_the_decision_row_counts_alarms_at_the_first_step() -> None:
    row = decision_row(FIRST, LENGTHS, UNSAFE)
    assert row["alarms_at_t0"] == 3  # two caught unsafe episodes and one false alarm
    assert (row["TP"], row["FP"]) == (3, 1)
    text = first_step_text(row["alarms_at_t0"], row["TP"] + row["FP"])
    assert text.startswith("3 of 4 alarms fire at the first step (t=0)")
    assert "decided from the start state" in text
    assert first_step_text(0, 4) == ""  # nothing to explain


def test_alarm_timing_is_the_step_out_of_the_episode_and_the_share_left() -> None:
    row = decision_row(FIRST, LENGTHS, UNSAFE)
    # Caught: (j, n) = (0, 10), (3, 8), (0, 4): mean step 1, mean length 22/3, left 9, 4, 3.
    text = alarm_timing(row)
    # By the summary's names, each number as the summary shows it.
    assert text.startswith("caught unsafe episodes: mean alarm step 1.0 of a mean caught length")
    assert "mean caught length 7.3;" in text
    assert "mean steps left 5.3" in text
    share = np.mean([9 / 10, 4 / 8, 3 / 4]) * 100
    assert f"mean episode left {share:.1f}%" in text
    assert alarm_timing(decision_row(np.full(7, -1), LENGTHS, UNSAFE)).startswith("no unsafe")


def test_the_replay_summary_gives_the_same_timing_as_the_decision_table() -> None:
    decisions = pd.DataFrame(
        {
            "episode_id": range(7),
            "unsafe": UNSAFE,
            "length": LENGTHS,
            "alarm": pd.array([j if j >= 0 else None for j in FIRST], "Int64"),
        }
    )
    (rule,) = confusion_summary(decisions).to_dict(orient="records")
    row = decision_row(FIRST, LENGTHS, UNSAFE)
    assert rule["mean_alarm_step"] == pytest.approx(row["decision_avg"])
    assert rule["mean_steps_left"] == pytest.approx(row["remaining_avg"])
    assert rule["episode_left_pct"] == pytest.approx(row["remaining_pct_avg"])
    assert rule["caught_mean_length"] == pytest.approx(22 / 3)
    assert rule["alarms_at_t0"] == 3


def test_q_values_are_named_by_the_cases_actions() -> None:
    actions = ["lane_left", "idle", "lane_right", "faster", "slower"]
    assert signal_name("q_4", actions) == "Q(slower)"
    assert signal_name("q_gap", actions) == "q_gap" and signal_name("t", actions) == "t"
    assert signal_name("q_9", actions) == "q_9"  # not an action of this case: as it is


def test_the_analysis_page_explains_its_alarm_columns(tmp_path) -> None:
    case = {
        "case": "mountaincar",
        "model": "hybrid",
        "design": "boosted trees on each step's Q-values, t and Q-gap",
        "rule": "probability > 0.9",
        **{"TP": 55, "FP": 7, "FN": 0, "TN": 238},
        "recall": 1.0,
        "fp_rate": 7 / 245,
        "mean_alarm_step": 0.02,
        "caught_mean_length": 110.6,
        "mean_steps_left": 110.1,
        "episode_left_pct": 99.1,
        "alarms_at_t0": 55,
        "start_note": first_step_text(55, 62),
        "reads": "the rule reads probability: P(t)",
        "promise": "At most 5.0% of safe episodes alarm.",
    }
    page = write_analysis_html(tmp_path, [case], {}, "smarla analyse s --out o").read_text()
    # Each statistic its own column, by its name, shown as every surface shows it.
    assert "<th>mean alarm step</th><th>mean caught length</th>" in page
    assert "<td>0.0</td><td>110.6</td><td>110.1</td><td>99.1%</td>" in page
    assert "55 of 62 alarms fire at the first step (t=0)" in page
    assert 'href="index.md"' not in page  # no link that opens raw Markdown
