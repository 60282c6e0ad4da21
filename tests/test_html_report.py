"""The HTML report in a real browser: Debian's chromium driven by Playwright, from file://.

The page must load with no console error and no request leaving its run folder, list every
test episode, and draw the clicked episode's curve with its alarm marker at the step
decisions.csv gives. SMARLA_DOC_SCREENSHOTS=DIR writes the screenshots docs/ shows into DIR.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
from pathlib import Path
from urllib.parse import unquote, urlparse

import pandas as pd
import pytest

from smarla_logs import api
from smarla_logs.corpus import load_corpus
from smarla_logs.evaluation.comparison import BAR_COLUMNS
from smarla_logs.monitors import EPISODE_LEFT_COLUMN, FALSE_ALARMS_COLUMN, RECALL_COLUMN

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
    charts = drawn_charts(page)  # measured, not made up: titled, clear, every curve shown
    lines = {t["name"]: t["colour"] for t in charts["comparison-auc"]["traces"]}
    assert len(set(lines.values())) == len(monitors)
    assert {t["name"]: t["colour"] for t in charts["comparison-caught"]["traces"]} == lines
    page.check_clean()
    page.page.close()


# -- what every chart must be: titled clear of the toolbar, its axes showing all it draws --------
CHARTS = """() => [...document.querySelectorAll('.js-plotly-plot')].map((chart) => {
    const box = (el) => {
        if (!el) return null;
        const r = el.getBoundingClientRect();
        return r.width && r.height ? [r.left, r.top, r.right, r.bottom] : null;
    };
    const full = chart._fullLayout;
    const axis = (a) => a ? {type: a.type, range: a.range} : null;
    return {
        id: chart.id,
        title: full.title && full.title.text,
        title_box: box(chart.querySelector('.gtitle')),
        toolbar: box(chart.querySelector('.modebar')),
        legend: box(chart.querySelector('.legend')),
        axis_titles: [...chart.querySelectorAll('.xtitle, .ytitle')].map(box).filter(Boolean),
        chart: box(chart),
        xaxis: axis(full.xaxis), yaxis: axis(full.yaxis),
        traces: chart.data.map((t) => ({
            name: t.name, type: t.type || 'scatter', orientation: t.orientation || 'v',
            x: t.x, y: t.y,
            colour: (t.marker && t.type === 'bar' ? t.marker.color : null) ||
                (t.line && t.line.color) || (t.marker && t.marker.color) || null,
        })),
    };
})"""


def _overlap(a, b) -> bool:
    return bool(a and b) and a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _shown(values, axis) -> None:
    """Every finite value along a numeric axis lies inside its drawn range."""
    numbers = [v for v in values or [] if isinstance(v, int | float) and math.isfinite(v)]
    if not numbers or axis is None or axis["type"] not in ("linear", "log"):
        return
    low, high = sorted(axis["range"])
    if axis["type"] == "log":
        numbers = [math.log10(v) for v in numbers if v > 0]
    assert low <= min(numbers) and max(numbers) <= high, (axis, min(numbers), max(numbers))


def drawn_charts(page) -> dict[str, dict]:
    """Every chart drawn on the page, checked: a title, clear of Plotly's toolbar (modebar)
    and inside the chart, no legend under the toolbar, the title or an axis's title, and each
    axis's range
    holding every value its traces draw along it. By id."""
    charts = page.page.evaluate(CHARTS)
    assert charts
    for chart in charts:
        name = chart["id"]
        assert chart["title"] and chart["title_box"], f"{name}: no title"
        assert chart["toolbar"], f"{name}: no toolbar found (the check would see nothing)"
        assert not _overlap(chart["title_box"], chart["toolbar"]), f"{name}: title under toolbar"
        assert not _overlap(chart["legend"], chart["toolbar"]), f"{name}: legend under toolbar"
        assert not _overlap(chart["legend"], chart["title_box"]), f"{name}: legend on title"
        for label in chart["axis_titles"]:
            assert not _overlap(chart["legend"], label), f"{name}: legend on an axis title"
        left, _, right, _ = chart["chart"]
        assert left <= chart["title_box"][0] and chart["title_box"][2] <= right, name
        for trace in chart["traces"]:
            try:
                _shown(trace["x"], chart["xaxis"])
                _shown(trace["y"], chart["yaxis"])
            except AssertionError as error:
                raise AssertionError(f"{name}: {trace['name']} not all shown: {error}") from None
    return {chart["id"]: chart for chart in charts}


def test_every_chart_is_titled_clear_of_the_toolbar_and_shows_all_it_draws(browser, report) -> None:
    """The default monitor's page: each chart as drawn_charts checks it; the split-gain chart
    is this monitor's own, named, in the colour its other lines have on the page."""
    from smarla_logs.monitors import load_monitor

    folder, _ = report
    monitor = load_monitor(folder.parent / "monitor.npz")
    page = Page(browser, folder)
    page.open(folder / "index.html")
    page.page.hover("#sweep-fp")  # the toolbar shown, as a user pointing at a chart sees it
    charts = drawn_charts(page)
    assert {"left-hist", "false-alarms", "sweep-left", "sweep-fp", "f1", "auc", "gains",
            "curve"} <= set(charts)  # fmt: skip
    own = page.page.evaluate("() => JSON.parse(document.getElementById('report-data')"
                             ".textContent).style.own")  # fmt: skip
    gains = charts["gains"]
    assert monitor.model_label in gains["title"] and "own" in gains["title"]
    assert [trace["colour"] for trace in gains["traces"]] == [own]
    # The rule's line is this monitor's colour on each chart that draws it.
    for name in ("sweep-left", "sweep-fp", "f1", "auc"):
        assert charts[name]["traces"][0]["colour"] == own, name
    assert page.page.locator("#no-gains").is_hidden()
    page.check_clean()
    page.page.close()


@pytest.fixture(scope="module")
def smarla_page(tmp_path_factory):
    """A SMARLA monitor (no split gains) on Cart-Pole's sample logs, its page written with a
    comparison beside it whose monitors outnumber the old six-colour palette, one of whose
    AUC curves dips far below 0.3, and whose split gains are another candidate's."""
    from smarla_logs.evaluation.comparison import CANDIDATES, monitor_colours
    from smarla_logs.evaluation.html_report import write_html_report
    from smarla_logs.evaluation.report import evaluate
    from smarla_logs.monitors import SafetyMonitor

    cartpole = SAMPLES.parent / "cartpole"
    folder = tmp_path_factory.mktemp("smarla-page")
    train = load_corpus([cartpole / "train" / "cartpole-seed0-000.mcap"])
    test = load_corpus([cartpole / "test"])
    evaluation = evaluate(SafetyMonitor.fit(train, d=0.35, trees=10), test)
    names = [*CANDIDATES, "another-plug-in"]
    x = list(range(0, 100, 10))
    auc = [{"label": n, "x": x, "y": [0.5 + 0.4 * (k % 2) * (i / 10) for i in range(10)]}
           for k, n in enumerate(names)]  # fmt: skip
    auc[1]["y"] = [0.08, 0.15, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 0.97, 0.98]
    comparison = {
        "table": [{"monitor": n, RECALL_COLUMN: "90.0"} for n in names],
        "columns": BAR_COLUMNS,
        "auc": auc,
        "signals": [{"feature": "q_0", "signal": "Q(push_left)", "gain share %": 60.0},
                    {"feature": "t", "signal": "t", "gain share %": 40.0}],
        "signals_of": CANDIDATES[2],
        "seeds": 1,
        "intro": "",
        "colours": monitor_colours(names),
    }  # fmt: skip
    write_html_report(evaluation, folder, comparison=comparison)
    return folder, evaluation, names


def test_a_monitor_without_split_gains_says_so_and_each_monitor_has_its_colour(
    browser, smarla_page
) -> None:
    folder, evaluation, names = smarla_page
    page = Page(browser, folder)
    page.open(folder / "index.html")
    page.page.hover("#comparison-auc")
    charts = drawn_charts(page)  # the AUC curve down at 0.08 shown, as every other
    # No split-gain chart: a plain line naming this monitor instead, no other monitor's gains.
    assert page.page.locator("#gains .main-svg").count() == 0
    said = page.page.inner_text("#no-gains")
    assert evaluation.monitor.model_label in said and "no split gains" in said
    drawn = {str(v) for chart in charts.values() for t in chart["traces"] for v in t["y"] or []}
    assert "Q(push_left)" not in drawn
    # Each monitor its own colour, the one its row's swatch shows.
    lines = {t["name"]: t["colour"] for t in charts["comparison-auc"]["traces"]}
    assert list(lines) == names and len(set(lines.values())) == len(names)
    swatches = page.page.eval_on_selector_all(
        "#comparison-table-wrap tbody tr td:first-child",
        "cells => cells.map(c => [c.textContent, getComputedStyle(c.querySelector('.swatch'))"
        ".backgroundColor])",
    )
    assert [name for name, _ in swatches] == names
    assert len({colour for _, colour in swatches}) == len(names)
    page.check_clean()
    page.page.close()


def test_the_episode_table_says_how_each_episode_ended(browser, smarla_page) -> None:
    """Each row's termination is its log's; a safe episode that ended another way than by
    the time limit (Cart-Pole's fallen pole) reads as such, beside the case's safety rule."""
    folder, evaluation, _ = smarla_page
    corpus = evaluation.corpus
    ended = dict(zip(corpus.episode_id.tolist(), corpus.termination.tolist(), strict=True))
    page = Page(browser, folder)
    page.open(folder / "index.html")
    assert page.page.inner_text("#episodes th[data-key=termination]").startswith("termination")
    rows = page.page.eval_on_selector_all(
        "#episodes tbody tr",
        "rows => rows.map(r => [Number(r.dataset.episode), r.querySelector('td.termination')"
        ".textContent])",
    )
    assert dict(rows) == ended
    fallen = [i for i, reason in ended.items() if reason == "pole_fell"]
    safe = set(corpus.episode_id[~corpus.unsafe].tolist())
    assert fallen and set(fallen) <= safe  # the user's case: ended early, and safe
    page.page.fill("#filter", "pole_fell")
    assert sorted(page.table_ids()) == sorted(fallen)
    page.page.fill("#filter", "")
    page.page.click(f'#episodes tr[data-episode="{fallen[0]}"]')
    assert "ended: pole_fell" in page.page.inner_text("#episode-title")
    assert corpus.metadata[0].safety_rule in page.page.inner_text("#safety-rule")
    page.check_clean()
    page.page.close()


def test_the_comparison_page_colours_each_monitor_alike_on_every_chart(browser, tmp_path) -> None:
    """`smarla compare`'s page: per monitor one colour on its bars, its AUC line and its
    row; every AUC curve shown; the split-gain chart titled with the candidate it is."""
    from smarla_logs.evaluation.comparison import CANDIDATES, monitor_colours
    from smarla_logs.evaluation.html_report import write_comparison_html

    names = [*CANDIDATES, "another-plug-in"]
    comparison = {
        "table": [{"monitor": n, RECALL_COLUMN: f"{50 + k}.0 [40.0-60.0]",
                   EPISODE_LEFT_COLUMN: "40.0", FALSE_ALARMS_COLUMN: "5.0"}
                  for k, n in enumerate(names)],
        "columns": BAR_COLUMNS,
        "auc": [{"label": n, "x": [0, 10, 20], "y": [0.05 + 0.01 * k, 0.6, 0.9]}
                for k, n in enumerate(names)],
        "signals": [{"feature": "q_0", "signal": "Q(a0)", "gain share %": 100.0}],
        "signals_of": CANDIDATES[2],
        "seeds": 3,
        "rate": 0.05,
        "intro": "",
        "colours": monitor_colours(names),
    }  # fmt: skip
    write_comparison_html(tmp_path, comparison, "a comparison")
    page = Page(browser, tmp_path)
    page.page.goto((tmp_path / "index.html").resolve().as_uri())
    page.page.wait_for_selector("#comparison-gains .main-svg")
    page.page.hover("#comparison-caught")
    charts = drawn_charts(page)
    lines = {t["name"]: t["colour"] for t in charts["comparison-auc"]["traces"]}
    bars = {t["name"]: t["colour"] for t in charts["comparison-caught"]["traces"]}
    assert lines == bars and list(lines) == names and len(set(lines.values())) == len(names)
    gains = charts["comparison-gains"]
    assert CANDIDATES[2] in gains["title"] and "3 seeds" in gains["title"]
    assert [t["colour"] for t in gains["traces"]] == [lines[CANDIDATES[2]]]
    heading = page.page.inner_text("#comparison-gains-title")
    assert heading == f"Which signals carry the {CANDIDATES[2]}'s warning"
    page.check_clean()
    page.page.close()
