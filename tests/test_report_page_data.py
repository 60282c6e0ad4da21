"""What the HTML pages embed, without a browser: each monitor's colour, the evaluated monitor's
name and split gains, and each test episode's termination as its log gives it
(test_html_report.py checks the same pages drawn in chromium)."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest
from synthetic import metadata
from test_calibration import write_shared_prefix_corpus

from smarla_logs.corpus import load_corpus
from smarla_logs.evaluation.colours import CRITERIA, OWN, palette_colour
from smarla_logs.evaluation.comparison import (
    CANDIDATES,
    Q_THRESHOLD,
    gains_candidate,
    monitor_colours,
    top_signals,
)
from smarla_logs.evaluation.html_report import (
    comparison_data,
    page_data,
    write_comparison_html,
    write_html_report,
)
from smarla_logs.evaluation.report import evaluate
from smarla_logs.logformat import LogWriter
from smarla_logs.monitors import BoostedMonitor, SafetyMonitor


def embedded(page) -> dict:
    """The JSON a written page carries for its script."""
    text = page.read_text()
    found = re.search(r'<script type="application/json" id="report-data">(.*?)</script>', text)
    return json.loads(found.group(1))


def test_every_monitor_has_a_colour_of_its_own_whatever_it_is_drawn_beside(monkeypatch) -> None:
    from smarla_logs.evaluation import comparison

    # More registered candidates than the palette has colours: plug-ins' beside the shipped.
    plug_ins = [f"plug-in-{k}" for k in range(12)]
    registered = comparison._candidates()
    monkeypatch.setattr(
        comparison, "_candidates", lambda: registered | {name: object for name in plug_ins}
    )
    names = [*CANDIDATES, *plug_ins]
    colours = monitor_colours(names)
    assert len(set(colours.values())) == len(names)  # q-threshold and smarla included
    assert colours[Q_THRESHOLD] != colours[CANDIDATES[0]]
    # Not the page's own monitor's colour, nor a grey its other criteria are drawn in.
    assert not {OWN, *(colour for colour, _, _ in CRITERIA)} & set(colours.values())
    # The same monitor, the same colour: in any order, beside any others, or alone.
    for subset in (names[::-1], names[2:5] + [Q_THRESHOLD], [names[1]], plug_ins):
        assert monitor_colours(subset) == {n: colours[n] for n in subset}
    # A name no registry knows (none should reach a chart) still gets one nobody else has.
    stray = monitor_colours([*names, "unregistered"])["unregistered"]
    assert stray not in colours.values()
    assert all(re.fullmatch(r"#[0-9a-f]{6}", palette_colour(k)) for k in range(40))


def test_the_shown_split_gains_are_the_first_candidate_with_any() -> None:
    candidates = list(CANDIDATES)
    gains = pd.DataFrame(
        [
            {"candidate": candidates[-1], "seed": 0, "feature": "q_0", "gain": 0.7},
            {"candidate": candidates[-1], "seed": 0, "feature": "t", "gain": 0.3},
            {"candidate": candidates[1], "seed": 0, "feature": "q_1", "gain": 1.0},
        ]
    )
    assert gains_candidate(gains) == candidates[1]  # the comparison's order, not the rows'
    assert top_signals(gains).feature.tolist() == ["q_1"]
    assert gains_candidate(gains.iloc[:0]) is None
    data = comparison_data(
        {
            "table": [{"monitor": name} for name in candidates],
            "auc": [{"label": name, "x": [0], "y": [0.5]} for name in candidates],
            "signals": [{"feature": "q_1", "signal": "Q(b)", "gain share %": 100.0}],
            "signals_of": candidates[1],
            "seeds": 3,
            "colours": monitor_colours(candidates),
        }
    )
    assert data["signals_of"] == candidates[1] and data["seeds"] == 3
    assert data["colours"] == monitor_colours(candidates)


def write_ended_corpus(path, n: int, seed: int):
    """Episodes ending three ways: unsafe ones by "crash", safe ones either by "time_limit" or
    by "fell_over" (safe by the rule, as Cart-Pole's fallen pole is)."""
    rng = np.random.default_rng(seed)
    writer = LogWriter(path, metadata(n_actions=2, state_dim=1))
    ended = []
    for episode in range(n):
        unsafe = rng.random() < 0.25
        reason = "crash" if unsafe else str(rng.choice(["time_limit", "fell_over"]))
        writer.begin_episode(seed * 1000 + episode, seed=seed * 1000 + episode)
        for t in range(int(rng.integers(15, 30))):
            q = np.array([4.0, -4.0]) if unsafe and t > 3 else np.array([1.0, 1.0])
            q = q + rng.normal(0, 0.3, 2)
            writer.write_step(t, np.array([float(t)]), int(np.argmax(q)), q, reward=1.0)
        writer.end_episode(unsafe, reason, 0.0, np.array([0.0]))
        ended.append(reason)
    writer.close()
    return path, ended


def test_the_page_embeds_each_episodes_termination_and_the_cases_safety_rule(tmp_path) -> None:
    train, _ = write_ended_corpus(tmp_path / "train.mcap", 120, 1)
    test, ended = write_ended_corpus(tmp_path / "test.mcap", 40, 2)
    assert {"crash", "time_limit", "fell_over"} <= set(ended)
    corpus = load_corpus([test])
    monitor = BoostedMonitor.fit(load_corpus([train]))
    data = page_data(evaluate(monitor, corpus), None)
    assert data["episodes"]["termination"] == ended  # in the table's order, as logged
    assert data["safety_rules"] == [corpus.metadata[0].safety_rule]
    assert data["model"] == monitor.model_label


@pytest.fixture(scope="module")
def smarla_evaluation(tmp_path_factory):
    folder = tmp_path_factory.mktemp("smarla")
    train = load_corpus([write_shared_prefix_corpus(folder / "train.mcap", 120, 1)])
    test = load_corpus([write_shared_prefix_corpus(folder / "test.mcap", 40, 2)])
    return evaluate(SafetyMonitor.fit(train, d=0.5, trees=10), test)


def test_a_monitor_without_split_gains_shows_none_not_another_monitors(
    smarla_evaluation, tmp_path
) -> None:
    """A comparison beside it carries another candidate's split gains: the page embeds them
    for no chart, and says plainly this monitor has none."""
    comparison = {
        "table": [{"monitor": name} for name in CANDIDATES],
        "auc": [{"label": name, "x": [0, 1], "y": [0.1, 0.9]} for name in CANDIDATES],
        "signals": [{"feature": "q_0", "signal": "Q(a)", "gain share %": 100.0}],
        "signals_of": CANDIDATES[2],
        "seeds": 1,
        "colours": monitor_colours(CANDIDATES),
    }
    page = write_html_report(smarla_evaluation, tmp_path, comparison=comparison)
    data = embedded(page)
    monitor = smarla_evaluation.monitor
    assert not monitor.info.feature_importance and data["model"] == monitor.model_label
    assert data["figures"]["gains"] == []
    html = page.read_text()
    assert 'id="no-gains"' in html and 'id="comparison-gains"' not in html
    assert data["comparison"]["colours"] == monitor_colours(CANDIDATES)


def test_the_comparison_page_names_whose_split_gains_it_draws(tmp_path) -> None:
    comparison = {
        "table": [{"monitor": name} for name in CANDIDATES],
        "auc": [],
        "signals": [{"feature": "q_0", "signal": "Q(a)", "gain share %": 100.0}],
        "signals_of": CANDIDATES[2],
        "seeds": 2,
        "rate": 0.05,
        "colours": monitor_colours(CANDIDATES),
    }
    data = embedded(write_comparison_html(tmp_path, comparison, "a comparison"))
    assert data["signals_of"] == CANDIDATES[2]
    assert data["colours"][CANDIDATES[2]] == monitor_colours(CANDIDATES)[CANDIDATES[2]]
    html = (tmp_path / "index.html").read_text()
    assert "the hybrid's" not in html  # the page's heading comes from the data
