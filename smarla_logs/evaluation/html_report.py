"""The HTML report: one self-contained page per evaluation (index.html beside index.md), and
analyse's page linking each case's.

The page is the whole report: every figure of index.md is drawn on it from data it embeds (the
threshold trade-off with a threshold control that recomputes the decisions, macro F1 and ROC
AUC by step, the measured false-alarm interval, the signals' gains), beside every test
episode's curve. The per-episode curves are the exact statistic the rule reads (rounded for
size, never downsampled), and each episode's alarm step is the rule's first alarm computed
here, as decisions.csv gives it.

It travels: the CSS, script and data are inline, and the one library, plotly.js's basic bundle
(shipped as package data, assets/README.md), is copied into the report folder's own assets/
and referenced relatively, so the folder opens from file://, copied anywhere, with no network.
"""

from __future__ import annotations

import html
import json
import math
import os
import re
import shlex
from importlib import resources
from pathlib import Path

import numpy as np

from ..base.names import html_text, relative_link
from ..io.atomic import atomic_write_text, save_with
from ..monitors import SUMMARY, name_of, rate_text, shown, threshold_text
from .colours import CRITERIA, OWN
from .describe import (
    alarm_timing,
    design_text,
    first_step_text,
    guarantee_text,
    model_name,
    signal_gains,
)

ASSETS = "assets"
PLOTLY_FILE = "plotly-basic.min.js"
PLOTLY_VERSION = "4.2.0"
DIGITS = 5  # decimals kept of each per-step value in the page
GAINS_SHOWN = 12  # features drawn in the signals' chart


def plotly_source():
    """The shipped plotly.js basic bundle (package data)."""
    return resources.files(__package__).joinpath(ASSETS, PLOTLY_FILE)


def copy_plotly(folder: Path) -> Path:
    """folder/assets/plotly-basic.min.js (an existing copy of the same size kept)."""
    data = plotly_source().read_bytes()
    target = folder / ASSETS / PLOTLY_FILE
    if not (target.is_file() and target.stat().st_size == len(data)):
        # Atomically: a full disk names this copy and leaves no .tmp.
        save_with(target, lambda temporary: temporary.write_bytes(data))
    return target


ROW = re.compile(r"^__ROW__ (.+)\n", re.MULTILINE)


def chart_row(ids: list[str]) -> str:
    """The pages' row of half-width charts, one empty chart element per id (the script draws
    into it)."""
    charts = "".join(f'<div id="{chart}" class="chart half"></div>\n' for chart in ids)
    return f'<div class="row">\n{charts}</div>\n'


def _template(name: str) -> str:
    """A template, with the pages' shared head (head.html: the document's head, the title and
    the subtitle) in place of its first line __HEAD__, their shared foot (foot.html: the
    footer, the embedded data and the script) in place of its last line __FOOT__, and a row of
    half-width charts (chart_row) in place of each line `__ROW__ ID ID...`."""
    text = resources.files(__package__).joinpath("templates", name).read_text()
    if text.startswith("__HEAD__\n"):
        text = _template("head.html") + text.removeprefix("__HEAD__\n")
    if text.endswith("__FOOT__\n"):
        text = text.removesuffix("__FOOT__\n") + _template("foot.html")
    return ROW.sub(lambda match: chart_row(match.group(1).split()), text)


def fill(template: str, parts: dict[str, str]) -> str:
    """The template with each __NAME__ replaced in one pass (inserted text is not rescanned)."""
    return re.sub(r"__([A-Z]+)__", lambda match: parts[match.group(1)], template)


def script_json(data) -> str:
    """JSON safe inside a <script> element: every "<" escaped (so no name in it can close the
    element or open a comment), which JSON reads back as the same string."""
    return json.dumps(data, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")


def _values(values: np.ndarray) -> list:
    rounded = np.round(np.asarray(values, dtype=float), DIGITS)
    return [float(v) if math.isfinite(v) else None for v in rounded]


def _number(value) -> float | None:
    return None if value is None or not math.isfinite(value) else round(float(value), DIGITS)


def _line(line) -> dict:
    return {"label": line.label, "x": _values(line.x), "y": _values(line.y)}


def episode_curves(evaluation) -> dict:
    """Per episode the rule's statistic ("stat") and, where the model has a band, P and its
    bounds (a bound that is the statistic itself is not repeated: the script reads "stat")."""
    e = evaluation
    corpus, curves, rule = e.corpus, e.curves, e.rule
    names = {"stat": rule.statistic}
    if e.applies.bounds:
        names |= {"low": "lower", "up": "upper", "p": "probability"}
    arrays = {key: curves.value(name) for key, name in names.items()}
    kept = {k: v for k, v in arrays.items() if k == "stat" or names[k] != rule.statistic}
    return {
        key: [_values(values[corpus.episode_slice(i)]) for i in range(corpus.n_episodes)]
        for key, values in kept.items()
    } | {"repeats": next((k for k in names if k != "stat" and names[k] == rule.statistic), None)}


def page_data(evaluation, monitor_file: str | Path | None) -> dict:
    """Everything the page's script reads: per episode its row and its curves, the figures'
    data, the rule (its statistic in words, threshold and comparison), the measured promise."""
    e = evaluation
    corpus, rule, figures = e.corpus, e.rule, e.figures
    statistic = e.curves.value(rule.statistic)
    first = np.asarray(e.first_alarm)
    alarmed = first >= 0
    outcome = np.where(
        corpus.unsafe, np.where(alarmed, "TP", "FN"), np.where(alarmed, "FP", "TN")
    ).tolist()
    peaks = np.maximum.reduceat(statistic, corpus.offsets[:-1])
    monitor = shlex.quote(str(monitor_file)) if monitor_file is not None else "MONITOR"
    caught = np.flatnonzero(corpus.unsafe & alarmed)
    first_shown = int(corpus.episode_id[caught[0] if len(caught) else 0])
    check = e.false_alarm_check
    return {
        "model": model_name(e.monitor),
        "statistic": rule.statistic,
        "meaning": e.monitor.statistic_description(rule.statistic),
        # In full precision (the script compares with it) and as every surface shows it.
        "threshold": None if not math.isfinite(rule.threshold) else float(rule.threshold),
        "threshold_text": threshold_text(rule.threshold),
        "strict": rule.kind == "calibrated",  # the calibrated rule fires above, a fixed one at
        "files": list(corpus.files),
        "quoted_files": [shlex.quote(str(f)) for f in corpus.files],
        "episodes": {
            "id": corpus.episode_id.astype(int).tolist(),
            "unsafe": corpus.unsafe.astype(bool).tolist(),
            "termination": [str(reason) for reason in corpus.termination],
            "length": corpus.lengths.astype(int).tolist(),
            "alarm": [int(j) if j >= 0 else None for j in first],
            "left": [
                int(n - j - 1) if j >= 0 else None
                for n, j in zip(corpus.lengths, first, strict=True)
            ],
            "peak": [_number(v) for v in peaks],
            "outcome": outcome,
            "file": corpus.file_index.astype(int).tolist(),
        },
        "curves": episode_curves(e),
        "figures": {
            "f1": [_line(line) for line in figures.f1_curves],
            "auc": _line(figures.auc_by_step),
            "sweep_left": [_line(line) for line in figures.thresholds_left],
            "sweep_fp": [_line(line) for line in figures.thresholds_fp],
            "gains": signal_gains(e.monitor)[:GAINS_SHOWN],
            "false_alarms": None if check is None else check.to_dict(),
            "search": None if e.search is None else [vars(t) for t in e.search.trials],
        },
        "picks": {role: int(corpus.episode_id[i]) for role, i in e.picks.items()},
        "rerun": f"smarla viz {monitor} {{file}} --episode {{id}} --out episode-{{id}}.rrd "
        "&& rerun episode-{id}.rrd",
        "first_shown": first_shown,
        "safety_rules": list(dict.fromkeys(m.safety_rule for m in corpus.metadata)),
        "style": page_style(),
    }


def page_style() -> dict:
    """The colours the page's script draws with (colours.py's, as the PNGs draw)."""
    criteria = [{"color": colour, "dash": dash} for colour, dash, _ in CRITERIA]
    return {"own": OWN, "criteria": criteria}


def _definitions(items: list[tuple[str, str]]) -> str:
    rows = "".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(v)}</dd>" for k, v in items)
    return f'<dl class="monitor">{rows}</dl>'


def monitor_section(evaluation) -> str:
    e = evaluation
    monitor, rule = e.monitor, e.rule
    items = [
        ("case", monitor.info.case),
        ("model", model_name(monitor)),
        ("design", design_text(monitor)),
        ("alarm rule", rule.describe()),
        # read as one line, the words every other surface says (vocabulary.reads_text)
        ("the rule reads", f"{rule.statistic}: {monitor.statistic_description(rule.statistic)}"),
    ]
    if rule.false_alarm_rate is not None:
        items.append(("false-alarm budget", f"{rate_text(rule.false_alarm_rate)} of safe episodes"))
        items.append(
            (
                "calibration",
                f"{rule.calibration_episodes} episodes held out of the fit, "
                f"{rule.calibration_safe} of them safe",
            )
        )
    items.append(
        (
            "trained on",
            f"{monitor.info.train_episodes} episodes ({monitor.info.train_unsafe} unsafe)",
        )
    )
    actions = ", ".join(f"{i}: {name}" for i, name in enumerate(monitor.info.action_names))
    items.append(("actions", actions))
    guarantee = f'<p class="guarantee">{html.escape(guarantee_text(rule))}</p>'
    return _definitions(items) + guarantee


def confusion_table(row: dict) -> str:
    """The rule's confusion table (the page's script redraws it for another threshold)."""
    safe = row["FP"] + row["TN"]
    return (
        '<table class="confusion" id="confusion"><thead><tr><th></th><th>alarm</th>'
        "<th>no alarm</th><th></th></tr></thead><tbody>"
        f'<tr><td>unsafe (<span data-cell="unsafe">{row["unsafe"]}</span>)</td>'
        f'<td class="hit">TP <span data-cell="TP">{row["TP"]}</span></td>'
        f'<td class="miss">FN <span data-cell="FN">{row["FN"]}</span></td>'
        f'<td>recall <span data-cell="recall">{rate_text(row["recall"])}</span></td></tr>'
        f'<tr><td>safe (<span data-cell="safe">{safe}</span>)</td>'
        f'<td class="miss">FP <span data-cell="FP">{row["FP"]}</span></td>'
        f'<td class="hit">TN <span data-cell="TN">{row["TN"]}</span></td>'
        f'<td>{name_of("fp_rate")} <span data-cell="fp_rate">{rate_text(row["fp_rate"])}</span>'
        "</td></tr>"
        "</tbody></table>"
    )


def timing_section(evaluation) -> str:
    """The rule's alarm timing and its alarms at t=0, in words, under the confusion table."""
    e = evaluation
    row = e.rule_row
    lines = [alarm_timing(row)]
    start = first_step_text(row["alarms_at_t0"], row["TP"] + row["FP"])
    if start:
        lines.append(start)
    if e.false_alarm_check is not None:
        lines.append("Measured " + e.false_alarm_check.describe("safe test episodes"))
    return "".join(f'<p class="timing">{html.escape(line)}.</p>' for line in lines)


def footer(out: Path, script: Path) -> str:
    """What the folder holds, as it is: the script's own copy, the Markdown and data files."""
    library = html.escape(os.path.relpath(script, out).replace(os.sep, "/"))
    return (
        f"Drawn with plotly.js {PLOTLY_VERSION} (basic bundle, MIT licence), its script in this "
        f"folder ({library}): the folder opens offline, copied anywhere. The same report as "
        "Markdown, for a Markdown viewer: <code>index.md</code> (with its PNG figures); its "
        'numbers as data: <a href="summary.json">summary.json</a> and the CSV tables beside it.'
    )


def write_html_report(
    evaluation,
    out: Path,
    *,
    monitor_file: str | Path | None = None,
    comparison: dict | None = None,
) -> Path:
    """out/index.html, its library in out/assets/ (comparison: evaluate --train's result,
    drawn as its own section)."""
    e = evaluation
    corpus = e.corpus
    script = copy_plotly(out)
    data = page_data(e, monitor_file)
    data["comparison"] = comparison_data(comparison)
    subtitle = (
        f"{corpus.n_episodes} test episodes ({int(corpus.unsafe.sum())} unsafe, mean length "
        f"{corpus.lengths.mean():.1f} steps) from {len(corpus.files)} log(s). Every chart is "
        "interactive: hover for values, drag to zoom, double-click to reset."
    )
    warnings = "".join(f'<p class="warning">{html.escape(w)}</p>' for w in e.warnings)
    page = fill(
        _template("report.html"),
        {
            "TITLE": html.escape(f"Evaluation: {e.title}"),
            "SUBTITLE": html.escape(subtitle),
            "CSS": _template("report.css"),
            "PLOTLY": html.escape(os.path.relpath(script, out).replace(os.sep, "/")),
            "MONITOR": monitor_section(e),
            "CONFUSION": confusion_table(e.rule_row),
            "TIMING": timing_section(e),
            "WARNINGS": warnings,
            "STATISTIC": html.escape(e.rule.statistic),
            "FOOTER": footer(out, script),
            "DATA": script_json(data),
            "JS": _template("charts.js") + _template("report.js"),
        },
    )
    target = out / "index.html"
    atomic_write_text(target, page)
    return target


def comparison_data(comparison: dict | None) -> dict | None:
    """evaluate --train's monitors side by side, as the page draws them (None without)."""
    if comparison is None:
        return None
    signals = [
        {"name": row.get("signal", row["feature"]), "share": row["gain share %"] / 100}
        for row in comparison.get("signals", [])
    ]
    return {
        "table": comparison["table"],
        "signals": signals,
        "signals_of": comparison.get("signals_of"),
        "seeds": comparison.get("seeds"),
        "auc": comparison.get("auc", []),
        "colours": comparison.get("colours", {}),  # comparison.monitor_colours'
        "columns": comparison.get("columns", {}),  # the table's columns the bars draw
        "intro": comparison.get("intro", ""),
    }


def write_comparison_html(out: Path, comparison: dict, title: str) -> Path:
    """out/index.html of `smarla compare`: the monitors side by side (the table, how many
    each caught and how early against its false alarms, per-step AUC, the split gains of the
    candidate that has them, each monitor in its colour),
    its library in out/assets/ as a report page's."""
    script = copy_plotly(out)
    subtitle = (
        f"Each monitor fitted and calibrated at a {comparison['rate']:.0%} false-alarm "
        "budget on the same split of the training logs, measured on the test logs. Hover for "
        "values, drag to zoom."
    )
    page = fill(
        _template("comparison.html"),
        {
            "TITLE": html.escape(title),
            "SUBTITLE": html.escape(subtitle),
            "CSS": _template("report.css"),
            "PLOTLY": html.escape(os.path.relpath(script, out).replace(os.sep, "/")),
            "FOOTER": footer(out, script).replace("summary.json", "comparison.csv"),
            "DATA": script_json(comparison_data(comparison) | {"rate": comparison["rate"]}),
            "JS": _template("charts.js") + _template("comparison.js"),
            "WARNINGS": "".join(
                f'<p class="warning">{html.escape(w)}</p>' for w in comparison.get("warnings", ())
            ),
        },
    )
    target = out / "index.html"
    atomic_write_text(target, page)
    return target


# The analysis page's columns of a case's rule's decisions: the summary's, by their names.
CASE_STATISTICS = tuple(s for s in SUMMARY if s.key != "criterion")


def _case_row(c: dict) -> str:
    """One case's row of the analysis page: its link, model, design and rule, then a cell for
    each of its rule's summary statistics, shown as every surface shows them."""
    cells = "".join(
        f'<td title="{html.escape(c["start_note"])}">{shown(s.key, c[s.key])}</td>'
        if s.key == "alarms_at_t0" and c["start_note"]
        else f"<td>{shown(s.key, c[s.key])}</td>"
        for s in CASE_STATISTICS
    )
    return (
        "<tr>"
        f'<td><a href="{html_text(relative_link(c["case"], "report", "index.html"))}">'
        f"{html_text(c['case'])}</a></td><td>{html_text(c['model'])}</td>"
        f"<td>{html_text(c['design'])}</td>"
        f"<td>{html_text(c['rule'])}</td>{cells}</tr>"
    )


def _case_rule(c: dict) -> str:
    """A case's rule in words under the table: what it reads (its statistic in one sentence)
    and its promise, as the case's own page states them."""
    return (
        f"<li><strong>{html_text(c['case'])}</strong>: alarm rule {html_text(c['rule'])}; "
        f"{html_text(c['reads'])}. Promise: {html_text(c['promise'])}</li>"
    )


def write_analysis_html(out: Path, cases: list[dict], failed: dict[str, str], command: str) -> Path:
    """out/index.html of `analyse`: one row per case (its rule's decisions), each linking
    CASE/report/index.html, then each case's rule in words. cases: dicts of case, model,
    design, rule, reads (its statistic in one sentence), promise, the rule's summary
    statistics (SUMMARY's keys) and start_note (the t=0 alarms in words, or "")."""

    rows = "".join(_case_row(c) for c in cases)
    notes = "".join(
        f"<li>{html.escape(c['case'])}: {html.escape(c['start_note'])}.</li>"
        for c in cases
        if c["start_note"]
    )
    failures = "".join(
        f'<p class="warning">{html_text(c["case"])}: {html_text(warning)}</p>'
        for c in cases
        for warning in c.get("warnings", ())
    ) + "".join(
        f'<p class="warning">{html_text(name)} failed: {html_text(error)}</p>'
        for name, error in failed.items()
    )
    body = (
        "<h1>smarla analysis</h1>"
        f'<p class="subtitle"><code>{html.escape(command)}</code>: per case a monitor '
        "fitted on train/, its alarm rule calibrated on held-out training episodes, "
        "judged on test/. Each case's page shows every test episode.</p>"
        '<table id="cases"><thead><tr><th>case</th><th>model</th><th>design</th>'
        "<th>alarm rule</th>"
        + "".join(f"<th>{html.escape(s.name)}</th>" for s in CASE_STATISTICS)
        + f"</tr></thead><tbody>{rows}</tbody></table>"
        + (f'<ul class="notes">{notes}</ul>' if notes else "")
        + '<dl class="statistics">'
        + "".join(
            f"<dt>{html.escape(s.name)}</dt><dd>{html.escape(s.sentence)}</dd>"
            for s in CASE_STATISTICS
        )
        + "</dl>"
        + (f'<ul class="rules">{"".join(_case_rule(c) for c in cases)}</ul>' if cases else "")
        + failures
        + "<footer>The same as Markdown, for a Markdown viewer: <code>index.md</code>; as "
        'data: <a href="summary.csv">summary.csv</a>.</footer>'
    )
    page = (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        '<link rel="icon" href="data:,"><title>smarla analysis</title>'
        f"<style>{_template('report.css')}</style></head><body>{body}</body></html>\n"
    )
    target = out / "index.html"
    atomic_write_text(target, page)
    return target
