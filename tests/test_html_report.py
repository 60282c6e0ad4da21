"""The HTML report in a real browser: Debian's chromium driven by Playwright, from file://.

The page must load with no console error and no request leaving its run folder, list every
test episode, and draw the clicked episode's curve with its alarm marker at the step
decisions.csv gives. SMARLA_DOC_SCREENSHOTS=DIR writes the screenshots docs/ shows into DIR.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from urllib.parse import unquote, urlparse

import pandas as pd
import pytest

from smarla_logs import api
from smarla_logs.corpus import load_corpus

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs" / "highway"
CHROMIUM = os.environ.get("SMARLA_CHROMIUM", "/usr/bin/chromium")
SCREENSHOTS = os.environ.get("SMARLA_DOC_SCREENSHOTS")

sync_api = pytest.importorskip("playwright.sync_api", reason="the dev extra installs playwright")

if not shutil.which(CHROMIUM):
    if os.environ.get("SMARLA_REQUIRE_BROWSER"):  # CI: a missing browser is a failure
        raise RuntimeError(f"{CHROMIUM}: no chromium (apt-get install -y chromium)")
    pytest.skip(f"{CHROMIUM}: no chromium to test the page in", allow_module_level=True)


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as playwright:
        launched = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--headless=new", "--no-sandbox"]
        )
        yield launched
        launched.close()


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """The default (hybrid) monitor on a third of Highway's sample logs: one training log,
    one test log, copied beside it (so the page's commands read as a user's would, relative
    to the folder they ran in); its evaluation page and its replay's decisions.csv."""
    folder = tmp_path_factory.mktemp("report")
    for part, name in (
        ("train", "highway-seed0-000.mcap"),
        ("test", "highway-seed1000000-000.mcap"),
    ):
        (folder / part).mkdir()
        shutil.copyfile(SAMPLES / part / name, folder / part / name)
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(folder)
        train, test = load_corpus(["train"]), load_corpus(["test"])
        fitted = api.fit(train, out="monitor.npz", settings=api.FitSettings(d=0.15))
        api.replay(fitted.monitor, test, "replay")
        api.evaluate("monitor.npz", test, "report")
    decisions = pd.read_csv(folder / "replay" / "decisions.csv")
    return folder / "report", decisions


class Page:
    """A page opened from file:// with every request recorded, any leaving `root` refused,
    and console errors and page errors kept."""

    def __init__(self, browser, root: Path):
        self.root = root.resolve()
        self.page = browser.new_page(viewport={"width": 1280, "height": 900})
        self.requests: list[str] = []
        self.refused: list[str] = []
        self.errors: list[str] = []
        self.page.on("console", self._console)
        self.page.on("pageerror", lambda error: self.errors.append(f"page error: {error}"))
        self.page.route("**/*", self._route)

    def _console(self, message) -> None:
        if message.type in ("error", "assert"):
            self.errors.append(f"console {message.type}: {message.text}")

    def _route(self, route) -> None:
        url = route.request.url
        self.requests.append(url)
        parsed = urlparse(url)
        inside = parsed.scheme == "file" and Path(unquote(parsed.path)).resolve().is_relative_to(
            self.root
        )
        if inside:
            route.continue_()
        else:
            self.refused.append(url)
            route.abort()

    def open(self, path: Path) -> None:
        self.page.goto(path.resolve().as_uri())
        self.page.wait_for_function("typeof Plotly !== 'undefined'")
        self.page.wait_for_selector("#curve .main-svg")

    def check_clean(self) -> None:
        assert self.requests, "no request recorded: the route saw nothing"
        assert not self.refused, self.refused
        assert not self.errors, self.errors

    def curve(self) -> dict:
        """The drawn curve, read back from Plotly's state on the page."""
        return self.page.evaluate(
            """() => {
                const data = document.getElementById('curve').data;
                const named = (name) => data.find((trace) => trace.name === name);
                const alarm = data.find((trace) => trace.meta === 'alarm');
                const threshold = named('threshold');
                return {
                    names: data.map((trace) => trace.name),
                    alarm: alarm ? {x: alarm.x[0], y: alarm.y[0]} : null,
                    threshold: threshold ? threshold.y[0] : null,
                };
            }"""
        )

    def table_ids(self) -> list[int]:
        return [int(i) for i in self.page.eval_on_selector_all(
            "#episodes tbody tr", "rows => rows.map(row => row.dataset.episode)"
        )]  # fmt: skip


def test_the_page_loads_offline_and_lists_every_test_episode(browser, report) -> None:
    folder, decisions = report
    page = Page(browser, folder)
    page.open(folder / "index.html")
    assert sorted(page.table_ids()) == sorted(decisions.episode_id.tolist())
    assert page.page.inner_text("#shown") == f"{len(decisions)} of {len(decisions)} episodes"
    summary = json.loads((folder / "summary.json").read_text())
    text = page.page.inner_text("dl.monitor")
    assert summary["alarm_rule"]["description"] in text
    assert summary["monitor"]["design"] in text and "hybrid" in text
    # Filter and sort work on the same rows.
    first = int(decisions.episode_id.iloc[0])
    page.page.fill("#filter", str(first))
    assert page.table_ids() == [first]
    page.page.fill("#filter", "")
    page.page.select_option("#outcome", "FP")
    false_alarms = decisions[decisions.alarm.notna() & ~decisions.unsafe.astype(bool)]
    assert sorted(page.table_ids()) == sorted(false_alarms.episode_id.tolist())
    page.page.select_option("#outcome", "")
    page.page.click("th[data-key=alarm]")
    alarmed = decisions.dropna(subset=["alarm"]).sort_values(["alarm"], kind="stable")
    assert (
        page.table_ids()[: len(alarmed)][0]
        in alarmed[alarmed.alarm == alarmed.alarm.min()].episode_id.tolist()
    )
    page.check_clean()
    if SCREENSHOTS:
        Path(SCREENSHOTS).mkdir(parents=True, exist_ok=True)
        page.page.click("th[data-key=id]")
        page.page.evaluate("() => window.scrollTo(0, 0)")  # the page's top: what it opens on
        page.page.screenshot(path=Path(SCREENSHOTS) / "report-page.png", full_page=False)
    page.page.close()


def test_a_clicked_episode_shows_its_curve_with_the_alarm_where_decisions_say(
    browser, report
) -> None:
    folder, decisions = report
    page = Page(browser, folder)
    page.open(folder / "index.html")
    unsafe = decisions.unsafe.astype(bool)
    chosen = [
        decisions[unsafe & decisions.alarm.notna()].iloc[0],  # caught
        decisions[~unsafe & decisions.alarm.notna()].iloc[0],  # a false alarm
        decisions[decisions.alarm.isna()].iloc[0],  # never alarms
    ]
    risk = pd.read_parquet(folder.parent / "replay" / "risk.parquet")
    threshold = None
    for row in chosen:
        page.page.click(f'#episodes tr[data-episode="{row.episode_id}"]')
        curve = page.curve()
        assert "sigma" not in risk.columns and "[Low, Up]" not in curve["names"]  # no bounds
        if pd.isna(row.alarm):
            assert curve["alarm"] is None
            continue
        assert curve["alarm"]["x"] == int(row.alarm)
        score = risk[(risk.episode_id == row.episode_id) & (risk.t == int(row.alarm))].score
        assert curve["alarm"]["y"] == pytest.approx(float(score.iloc[0]), abs=1e-5)
        threshold = curve["threshold"]
        assert float(score.iloc[0]) > threshold  # the marker sits above the drawn threshold
        earlier = risk[(risk.episode_id == row.episode_id) & (risk.t < int(row.alarm))].score
        assert (earlier <= threshold + 1e-5).all()  # and nothing before it crossed
        command = page.page.inner_text("#rerun-command")
        assert command.startswith("smarla viz monitor.npz test/highway-seed1000000-000.mcap")
        assert f"--episode {row.episode_id} --out episode-{row.episode_id}.rrd" in command
    page.check_clean()
    if SCREENSHOTS:
        page.page.click(f'#episodes tr[data-episode="{chosen[0].episode_id}"]')
        page.page.locator("#browse").screenshot(path=Path(SCREENSHOTS) / "report-episode.png")
    page.page.close()


@pytest.mark.slow  # a whole analyse: design choice, replay, report, recording
def test_analyse_links_each_case_page_each_with_its_own_script(browser, tmp_path) -> None:
    from test_calibration import write_shared_prefix_corpus

    samples = tmp_path / "samples" / "synthetic"
    for part, n, seed in (("train", 120, 1), ("test", 40, 2)):
        (samples / part).mkdir(parents=True)
        write_shared_prefix_corpus(samples / part / f"{part}.mcap", n, seed)
    out = tmp_path / "analysis"
    analysis = api.analyse(tmp_path / "samples", out)
    assert not analysis.failed
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*.js")) == [
        "synthetic/report/assets/plotly-basic.min.js"
    ]
    page = Page(browser, out)
    page.page.goto((out / "index.html").resolve().as_uri())
    page.page.click("#cases a")
    page.page.wait_for_selector("#curve .main-svg")
    assert urlparse(page.page.url).path.endswith("/synthetic/report/index.html")
    assert len(page.table_ids()) == 40
    page.check_clean()
    summary = pd.read_csv(out / "summary.csv")
    assert summary.criterion.tolist() == ["rule"]  # a hybrid: its own rule, once
    page.page.close()


def test_a_report_folder_copied_alone_works_offline(browser, report, tmp_path) -> None:
    """The folder copied anywhere else (nothing above it) draws every chart with no request
    leaving it; page and script together stay under 2 MB; the footer says what is true and
    links no Markdown."""
    folder, _ = report
    copied = tmp_path / "elsewhere" / "copied-report"
    shutil.copytree(folder, copied)
    page = Page(browser, copied)
    page.open(copied / "index.html")
    for chart in ("left-hist", "false-alarms", "sweep-left", "sweep-fp", "f1", "auc", "gains"):
        assert page.page.locator(f"#{chart} .main-svg").count() >= 1, chart
    page.check_clean()
    assert page.page.locator("#no-plotly").is_hidden()
    scripts = page.page.eval_on_selector_all("script[src]", "s => s.map(e => e.src)")
    assert scripts and all(Path(unquote(urlparse(src).path)).is_relative_to(copied)
                           for src in scripts)  # fmt: skip
    size = (copied / "index.html").stat().st_size + sum(
        (copied / "assets" / Path(unquote(urlparse(src).path)).name).stat().st_size
        for src in scripts
    )
    assert size <= 2_000_000, size
    links = page.page.eval_on_selector_all("footer a", "a => a.map(e => e.getAttribute('href'))")
    assert links and not any(link.endswith(".md") for link in links)
    assert all((copied / link).is_file() for link in links)
    footer = page.page.inner_text("footer")
    assert "in this folder" in footer and "assets/plotly-basic.min.js" in footer
    page.page.close()
    # Without its assets/ the page still lists every episode and says what is missing.
    shutil.rmtree(copied / "assets")
    bare = Page(browser, copied)
    bare.page.goto((copied / "index.html").resolve().as_uri())
    bare.page.wait_for_selector("#episodes tbody tr")
    assert bare.page.locator("#no-plotly").is_visible()
    bare.page.close()


def _confusion(page) -> dict:
    return page.page.eval_on_selector_all(
        "#confusion [data-cell]",
        "cells => Object.fromEntries(cells.map(c => [c.dataset.cell, c.textContent]))",
    )


def _marker(page, chart: str):
    return page.page.evaluate(
        """(chart) => {
            const trace = document.getElementById(chart).data.find((t) => t.meta === 'marker');
            return trace ? [trace.x[0], trace.y[0]] : null;
        }""",
        chart,
    )


def test_the_threshold_control_recomputes_the_decisions(browser, report) -> None:
    """Another threshold typed in: the confusion table and the markers on the trade-off
    curves are the first-alarm decisions at that threshold (computed here from the risk
    curves, as replay decides); back at the rule's threshold they are the rule's own."""
    from dataclasses import replace

    import numpy as np

    from smarla_logs.monitors import decision_row, first_flagged, load_monitor

    folder, decisions = report
    monitor = load_monitor(folder.parent / "monitor.npz")
    corpus = load_corpus([folder.parent / "test"])
    rule = monitor.rule
    values = monitor.risk_curves(corpus).value(rule.statistic)
    peaks = np.unique(np.round(np.maximum.reduceat(values, corpus.offsets[:-1]), 5))
    gaps = np.diff(peaks)
    # A threshold well between two episodes' peaks, below the rule's (more alarms), so the
    # page's rounded curves decide as the full-precision ones do.
    below = np.flatnonzero((peaks[1:] < rule.threshold) & (gaps > 1e-3))
    assert len(below), "no threshold to try below the rule's"
    k = below[len(below) // 2]
    tried = float((peaks[k] + peaks[k + 1]) / 2)
    first = first_flagged(replace(rule, threshold=tried).fires(values), corpus.offsets)
    expected = decision_row(first, corpus.lengths, corpus.unsafe)
    own = decision_row(np.asarray(decisions.alarm.fillna(-1), int), corpus.lengths,
                       corpus.unsafe)  # fmt: skip

    page = Page(browser, folder)
    page.open(folder / "index.html")
    at_rule = _confusion(page)
    assert {k: int(at_rule[k]) for k in ("TP", "FP", "FN", "TN")} == {
        k: own[k] for k in ("TP", "FP", "FN", "TN")
    }
    assert _marker(page, "sweep-fp") == [pytest.approx(rule.threshold, abs=1e-5), own["FP"]]
    page.page.fill("#threshold-value", repr(tried))
    page.page.dispatch_event("#threshold-value", "change")
    shown = _confusion(page)
    assert {k: int(shown[k]) for k in ("TP", "FP", "FN", "TN")} == {
        k: expected[k] for k in ("TP", "FP", "FN", "TN")
    }
    assert (expected["TP"], expected["FP"]) != (own["TP"], own["FP"])  # it did move
    assert _marker(page, "sweep-fp") == [pytest.approx(tried), expected["FP"]]
    x, left = _marker(page, "sweep-left")
    assert left == pytest.approx(expected["remaining_pct_avg"], abs=1e-6)
    assert "threshold tried" in page.curve()["names"]
    page.page.click("#threshold-reset")
    assert _confusion(page) == at_rule
    page.check_clean()
    page.page.close()


def test_the_page_defines_its_statistic_and_names_actions(browser, report) -> None:
    """The rule's statistic in one sentence, the design and the signals in the case's words
    (Q(slower), not q_4), the alarm timing beside the alarm step: on the page, in index.md and
    in summary.json (which keeps the file's feature names too)."""
    from smarla_logs.monitors import load_monitor

    folder, _ = report
    monitor = load_monitor(folder.parent / "monitor.npz")
    meaning = monitor.statistic_description(monitor.rule.statistic)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["alarm_rule"]["statistic_meaning"] == meaning
    gains = summary["signal_gains"]
    actions = list(monitor.info.action_names)
    for gain in gains:
        if gain["feature"].startswith("q_") and gain["feature"][2:].isdigit():
            assert gain["name"] == f"Q({actions[int(gain['feature'][2:])]})"
    index = (folder / "index.md").read_text()
    # The alarm timing by the summary's names (the vocabulary's).
    assert meaning in index and "Alarm timing: caught unsafe episodes: mean alarm step" in index
    assert re.search(r"mean episode left \d+\.\d%", index)
    page = Page(browser, folder)
    page.open(folder / "index.html")
    assert meaning in page.page.inner_text("dl.monitor")
    assert "features +" not in page.page.inner_text("dl.monitor")  # the design in words
    names = page.page.evaluate("() => document.getElementById('gains').data[0].y")
    assert set(names) == {g["name"] for g in gains[:12]} and not any(
        n.startswith("q_") and n[2:].isdigit() for n in names
    )
    assert "% of the episode left" in page.page.inner_text("#episode-title") or (
        "no alarm" in page.page.inner_text("#episode-title")
    )
    page.check_clean()
    page.page.close()


@pytest.mark.slow  # five monitors fitted
def test_compare_writes_a_page_with_the_monitors_side_by_side(browser, tmp_path) -> None:
    from cli_run import run_cli
    from test_calibration import write_shared_prefix_corpus

    logs = tmp_path / "logs"
    for part, n, seed in (("train", 120, 1), ("test", 40, 2)):
        (logs / part).mkdir(parents=True)
        write_shared_prefix_corpus(logs / part / f"{part}.mcap", n, seed)
    out = tmp_path / "cmp"
    result = run_cli(
        ["compare", logs / "train", "--test", logs / "test", "--out", out, "--seeds", "1",
         "--json"], tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    document = json.loads(result.stdout)
    monitors = [row["monitor"] for row in document["table"]]
    from smarla_logs.evaluation.comparison import CANDIDATES

    # Every installed model's candidates (the tests install examples/qgap_monitor too).
    assert document["page"] == str(out / "index.html") and sorted(monitors) == sorted(CANDIDATES)
    copied = tmp_path / "elsewhere"
    shutil.copytree(out, copied)
    page = Page(browser, copied)
    page.page.goto((copied / "index.html").resolve().as_uri())
    page.page.wait_for_selector("#comparison-auc .main-svg")
    shown = page.page.eval_on_selector_all(
        "#monitors tbody tr", "r => r.map(e => e.dataset.monitor)"
    )
    assert shown == monitors
    drawn = page.page.evaluate("() => document.getElementById('comparison-auc').data.length")
    assert drawn == len(monitors)
    assert page.page.locator("#comparison-caught .main-svg").count() >= 1
    page.check_clean()
    page.page.close()
