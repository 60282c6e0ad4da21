"""The HTML report: one self-contained page per evaluation (index.html beside index.md), and
analyse's page linking each case's.

Offline by construction: the page's CSS, script and data are inline; the one library, Plotly,
is copied from the installed `plotly` package into the run folder's assets/ once and referenced
relatively, so the folder opens from file:// with no network. The per-episode curves are the
exact statistic the rule reads (rounded for size, never downsampled), and each episode's alarm
step is the rule's first alarm computed here, as decisions.csv gives it.
"""

from __future__ import annotations

import html
import importlib.util
import json
import math
import os
import re
import shlex
import shutil
from importlib import resources
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_text, save_with
from ..errors import SmarlaError
from ..names import html_text, relative_link
from .describe import design_text, guarantee_text, model_name

ASSETS = "assets"
PLOTLY_FILE = "plotly.min.js"
DIGITS = 5  # decimals kept of each per-step value in the page


def plotly_source() -> Path:
    """plotly.min.js as the installed plotly package ships it (imported nothing)."""
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        raise SmarlaError("the HTML report needs plotly: pip install plotly")
    path = Path(spec.submodule_search_locations[0]) / "package_data" / PLOTLY_FILE
    if not path.is_file():
        raise SmarlaError(f"{path}: plotly's bundled script is missing (reinstall plotly)")
    return path


def copy_plotly(run_folder: Path) -> Path:
    """run_folder/assets/plotly.min.js, copied once (an existing copy of the same size kept)."""
    source = plotly_source()
    target = run_folder / ASSETS / PLOTLY_FILE
    if not (target.is_file() and target.stat().st_size == source.stat().st_size):
        # Atomically: a full disk names this copy (not the installed file) and leaves no .tmp.
        save_with(target, lambda temporary: shutil.copyfile(source, temporary))
    return target


def _template(name: str) -> str:
    return resources.files(__package__).joinpath("templates", name).read_text()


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


def page_data(evaluation, monitor_file: str | Path | None) -> dict:
    """Everything the page's script reads: per episode its row, per episode its curves."""
    e = evaluation
    corpus, curves, rule = e.corpus, e.curves, e.rule
    statistic = curves.value(rule.statistic)
    first = np.asarray(e.first_alarm)
    alarmed = first >= 0
    outcome = np.where(
        corpus.unsafe, np.where(alarmed, "TP", "FN"), np.where(alarmed, "FP", "TN")
    ).tolist()
    peaks = np.maximum.reduceat(statistic, corpus.offsets[:-1])
    stat_curves, p_curves, low_curves, up_curves = [], [], [], []
    for episode in range(corpus.n_episodes):
        part = corpus.episode_slice(episode)
        stat_curves.append(_values(statistic[part]))
        if e.applies.bounds:
            low_curves.append(_values(curves.low[part]))
            up_curves.append(_values(curves.up[part]))
            if rule.statistic != "probability":
                p_curves.append(_values(curves.p[part]))
    curve_data = {"stat": stat_curves}
    if e.applies.bounds:
        curve_data |= {"low": low_curves, "up": up_curves}
        if p_curves:
            curve_data["p"] = p_curves
    monitor = shlex.quote(str(monitor_file)) if monitor_file is not None else "MONITOR"
    caught = np.flatnonzero(corpus.unsafe & alarmed)
    first_shown = int(corpus.episode_id[caught[0] if len(caught) else 0])
    return {
        "statistic": rule.statistic,
        "threshold": _number(rule.threshold),
        "files": list(corpus.files),
        "quoted_files": [shlex.quote(str(f)) for f in corpus.files],
        "episodes": {
            "id": corpus.episode_id.astype(int).tolist(),
            "unsafe": corpus.unsafe.astype(bool).tolist(),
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
        "curves": curve_data,
        "rerun": f"smarla viz {monitor} {{file}} --episode {{id}} --out episode-{{id}}.rrd "
        "&& rerun episode-{id}.rrd",
        "first_shown": first_shown,
    }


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
    ]
    if rule.false_alarm_rate is not None:
        items.append(("false-alarm budget", f"{rule.false_alarm_rate:.1%} of safe episodes"))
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
    guarantee = f'<p class="guarantee">{html.escape(guarantee_text(rule))}</p>'
    return _definitions(items) + guarantee


def confusion_table(row: dict) -> str:
    safe = row["FP"] + row["TN"]
    return (
        '<table class="confusion"><thead><tr><th></th><th>alarm</th><th>no alarm</th>'
        "<th></th></tr></thead><tbody>"
        f'<tr><td>unsafe ({row["unsafe"]})</td><td class="hit">TP {row["TP"]}</td>'
        f'<td class="miss">FN {row["FN"]}</td><td>recall {row["recall"]:.1%}</td></tr>'
        f'<tr><td>safe ({safe})</td><td class="miss">FP {row["FP"]}</td>'
        f'<td class="hit">TN {row["TN"]}</td><td>false alarms {row["fp_rate"]:.1%}</td></tr>'
        "</tbody></table>"
    )


def write_html_report(
    evaluation,
    out: Path,
    *,
    monitor_file: str | Path | None = None,
    assets: Path | None = None,
) -> Path:
    """out/index.html; the library in (assets or out)/assets/plotly.min.js."""
    e = evaluation
    corpus = e.corpus
    run_folder = assets or out
    script = copy_plotly(run_folder)
    data = page_data(e, monitor_file)
    subtitle = (
        f"{corpus.n_episodes} test episodes ({int(corpus.unsafe.sum())} unsafe, mean length "
        f"{corpus.lengths.mean():.1f} steps) from {len(corpus.files)} log(s). Click an "
        "episode for its curve; drag to zoom, double-click to reset."
    )
    warnings = "".join(f'<p class="warning">{html.escape(w)}</p>' for w in e.warnings)
    footer = (
        'The tables and figures of the paper\'s evaluation: <a href="index.md">index.md</a>, '
        '<a href="summary.json">summary.json</a>. Drawn with Plotly, bundled in this folder.'
    )
    page = fill(
        _template("report.html"),
        {
            "TITLE": html.escape(f"Evaluation: {e.title}"),
            "SUBTITLE": html.escape(subtitle),
            "CSS": _template("report.css"),
            "PLOTLY": html.escape(os.path.relpath(script, out).replace(os.sep, "/")),
            "MONITOR": monitor_section(e),
            "CONFUSION": confusion_table(e.rule_row),
            "WARNINGS": warnings,
            "STATISTIC": html.escape(e.rule.statistic),
            "FOOTER": footer,
            "DATA": script_json(data),
            "JS": _template("report.js"),
        },
    )
    target = out / "index.html"
    atomic_write_text(target, page)
    return target


def write_analysis_html(out: Path, cases: list[dict], failed: dict[str, str], command: str) -> Path:
    """out/index.html of `analyse`: one row per case (its rule's decisions), each linking
    CASE/report/index.html. cases: dicts of case, model, design, rule and the rule's
    TP/FP/FN/TN, recall, fp_rate, mean_alarm_step."""

    def number(value, form: str) -> str:
        return "" if value is None or not math.isfinite(value) else format(value, form)

    rows = "".join(
        "<tr>"
        f'<td><a href="{html_text(relative_link(c["case"], "report", "index.html"))}">'
        f"{html_text(c['case'])}</a></td><td>{html_text(c['model'])}</td>"
        f"<td>{html_text(c['design'])}</td>"
        f"<td>{html_text(c['rule'])}</td><td>{c['TP']}</td><td>{c['FP']}</td>"
        f"<td>{c['FN']}</td><td>{c['TN']}</td><td>{number(c['recall'], '.1%')}</td>"
        f"<td>{number(c['fp_rate'], '.1%')}</td><td>{number(c['mean_alarm_step'], '.1f')}</td>"
        "</tr>"
        for c in cases
    )
    failures = "".join(
        f'<p class="warning">{html_text(name)} failed: {html_text(error)}</p>'
        for name, error in failed.items()
    )
    body = (
        "<h1>smarla analysis</h1>"
        f'<p class="subtitle"><code>{html.escape(command)}</code>: per case a monitor '
        "fitted on train/, its alarm rule calibrated on held-out training episodes, "
        "judged on test/. Each case's page shows every test episode.</p>"
        '<table id="cases"><thead><tr><th>case</th><th>model</th><th>design</th>'
        "<th>alarm rule</th><th>TP</th><th>FP</th><th>FN</th><th>TN</th><th>recall</th>"
        "<th>false alarms</th><th>mean alarm step (TP)</th></tr></thead>"
        f"<tbody>{rows}</tbody></table>{failures}"
        '<footer>The same in <a href="index.md">index.md</a> and summary.csv.</footer>'
    )
    page = (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        '<link rel="icon" href="data:,"><title>smarla analysis</title>'
        f"<style>{_template('report.css')}</style></head><body>{body}</body></html>\n"
    )
    target = out / "index.html"
    atomic_write_text(target, page)
    return target
