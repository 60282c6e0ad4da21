"""The evaluation report folder: tables (CSV + Markdown), PNG plots, index.md, summary.json."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .. import jsonout
from ..atomic import atomic_write_text, save_with
from ..corpus import Corpus
from ..monitors import (
    CRITERIA,
    PAPER_THRESHOLD,
    AlarmRule,
    LevelSearch,
    Monitor,
    RiskCurves,
    first_step_above,
    per_step_curves,
    plateau_step,
    rule_warnings,
)
from ..replay import first_alarm_steps, pick_examples, rule_flags
from .decisions import THRESHOLDS, decision_row, decision_table

COLORS = {"upper": "tab:red", "probability": "tab:blue", "lower": "tab:green"}


def _pyplot():
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def markdown_table(frame: pd.DataFrame, digits: int = 3) -> str:
    def cell(value) -> str:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return "-"
        if isinstance(value, float):
            return f"{value:.{digits}f}".rstrip("0").rstrip(".")
        return str(value)

    lines = ["| " + " | ".join(frame.columns) + " |", "|" + "---|" * len(frame.columns)]
    lines += [
        "| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(index=False)
    ]
    return "\n".join(lines)


def milestones(curves: pd.DataFrame) -> pd.DataFrame:
    """Per criterion: when macro F1 first stays above 0.95 and 0.99, its plateau and peak."""
    rows = []
    for criterion in CRITERIA:
        f1 = curves.loc[curves.criterion == criterion, "f1_macro"].to_numpy()
        rows.append(
            {
                "criterion": criterion,
                "t_f1_above_0.95": first_step_above(f1, 0.95),
                "t_f1_above_0.99": first_step_above(f1, 0.99),
                "plateau_t": plateau_step(f1),
                "final_f1": float(f1[-1]),
                "peak_f1": float(f1.max()),
                "peak_t": int(f1.argmax()),
            }
        )
    return pd.DataFrame(rows)


def example_episodes(curves: RiskCurves, corpus: Corpus, rule: AlarmRule | float) -> dict[str, int]:
    """Role -> episode index, in the order the risk plot shows them: safe, unsafe, false
    positive (only an unsafe episode the monitor caught is shown)."""
    indices, roles = pick_examples(corpus, curves, rule, missed_unsafe_if_none_caught=False)
    picked = dict(zip(roles, indices, strict=True))
    return {role: picked[role] for role in ("safe", "unsafe", "false positive") if role in picked}


def plot_f1_curves(curves: pd.DataFrame, path: Path, title: str) -> None:
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(7, 4))
    for criterion in CRITERIA:
        part = curves[curves.criterion == criterion]
        axis.plot(part.t, part.f1_macro, label=f"{criterion}", color=COLORS[criterion])
    axis.set(xlabel="time step t", ylabel="macro F1", ylim=(0, 1.02), title=title)
    axis.grid(alpha=0.3)
    axis.legend()
    figure.tight_layout()
    save_with(path, lambda temporary: figure.savefig(temporary, dpi=110))
    plt.close(figure)


def plot_risk_examples(
    curves: RiskCurves, corpus: Corpus, picks: dict[str, int], rule: AlarmRule, *, path: Path
) -> None:
    plt = _pyplot()
    figure, axes = plt.subplots(
        1, max(1, len(picks)), figsize=(4.2 * max(1, len(picks)), 3.4), squeeze=False
    )
    for axis, (name, episode) in zip(axes[0], picks.items(), strict=False):
        part = corpus.episode_slice(episode)
        t = curves.t[part]
        axis.fill_between(
            t, curves.low[part], curves.up[part], alpha=0.3, color="tab:orange", label="[Low, Up]"
        )
        axis.plot(t, curves.p[part], color="tab:orange", label="P(t)")
        if np.isfinite(rule.threshold):
            axis.axhline(
                rule.threshold, color="black", linestyle="--", linewidth=1, label="threshold"
            )
        axis.set(
            title=f"{name}: episode {corpus.episode_id[episode]}", xlabel="t", ylim=(-0.02, 1.02)
        )
        axis.grid(alpha=0.3)
    axes[0][0].set_ylabel("violation probability")
    axes[0][0].legend(loc="upper left", fontsize=8)
    figure.tight_layout()
    save_with(path, lambda temporary: figure.savefig(temporary, dpi=110))
    plt.close(figure)


def plot_thresholds(table: pd.DataFrame, path: Path) -> None:
    plt = _pyplot()
    figure, (left, right) = plt.subplots(1, 2, figsize=(9, 3.6))
    for criterion in CRITERIA:
        part = table[table.criterion == criterion]
        left.plot(
            part.threshold,
            part.remaining_pct_avg,
            marker="o",
            color=COLORS[criterion],
            label=criterion,
        )
        right.plot(part.threshold, part.FP, marker="o", color=COLORS[criterion], label=criterion)
    left.set(
        xlabel="threshold T",
        ylabel="avg remaining steps after alarm (%)",
        title="how early (true positives)",
    )
    right.set(xlabel="threshold T", ylabel="false positives", title="false alarms")
    for axis in (left, right):
        axis.grid(alpha=0.3)
        axis.set_xticks(list(THRESHOLDS))
    left.legend()
    figure.tight_layout()
    save_with(path, lambda temporary: figure.savefig(temporary, dpi=110))
    plt.close(figure)


def plot_level_search(search: LevelSearch, path: Path) -> None:
    plt = _pyplot()
    trials = sorted(search.trials, key=lambda trial: trial.d)
    figure, axis = plt.subplots(figsize=(7, 4))
    d = [trial.d for trial in trials]
    axis.plot(
        d,
        [trial.holdout_macro_f1 for trial in trials],
        marker="o",
        color="tab:blue",
        label="hold-out macro F1",
    )
    axis.axvline(search.chosen_d, color="tab:red", linestyle="--", label="chosen d")
    axis.set(xscale="log", xlabel="abstraction level d", ylabel="macro F1 (70/30 split)")
    axis.grid(alpha=0.3)
    states = axis.twinx()
    states.plot(
        d,
        [trial.n_states for trial in trials],
        marker="s",
        color="tab:gray",
        label="abstract states",
    )
    states.set(yscale="log", ylabel="abstract states")
    lines = axis.get_legend_handles_labels()
    more = states.get_legend_handles_labels()
    axis.legend(lines[0] + more[0], lines[1] + more[1], loc="lower left", fontsize=8)
    figure.tight_layout()
    save_with(path, lambda temporary: figure.savefig(temporary, dpi=110))
    plt.close(figure)


@dataclass
class Evaluation:
    """The paper's evaluation of a monitor on a corpus, computed (write_evaluation writes it)."""

    monitor: Monitor
    corpus: Corpus
    curves: RiskCurves
    rule: AlarmRule
    threshold: float
    lag: bool
    title: str
    per_step: pd.DataFrame
    table: pd.DataFrame
    marks: pd.DataFrame
    rule_row: dict
    warnings: list[str]
    picks: dict[str, int]
    search: LevelSearch | None = None

    @property
    def summary(self) -> dict:
        monitor, corpus = self.monitor, self.corpus
        return {
            "case": monitor.info.case,
            "monitor": vars(monitor.info) | {"n_states": monitor.n_states},
            "threshold": self.threshold,
            "alarm_rule": self.rule.to_dict() | {"description": self.rule.describe()},
            "rule_decisions": self.rule_row,
            "warnings": self.warnings,
            "lag": self.lag,
            "corpus": {
                "files": corpus.files,
                "episodes": corpus.n_episodes,
                "unsafe": int(corpus.unsafe.sum()),
                "steps": corpus.n_steps,
                "mean_length": float(corpus.lengths.mean()),
            },
            "decision_table": self.table.to_dict(orient="records"),
            "f1_milestones": self.marks.to_dict(orient="records"),
            "example_episodes": {name: int(corpus.episode_id[i]) for name, i in self.picks.items()},
            "level_search": self.search.to_dict() if self.search else None,
        }


def evaluate(
    monitor: Monitor,
    corpus: Corpus,
    *,
    threshold: float | None = None,
    lag: bool = False,
    search: LevelSearch | None = None,
    title: str | None = None,
) -> Evaluation:
    """threshold=None: alarms by the monitor's own rule, and the paper's tables at T=0.5; a
    number T: the paper's fixed rule (upper bound >= T) and its tables at T."""
    rule = monitor.rule if threshold is None else AlarmRule.fixed(threshold)
    threshold = PAPER_THRESHOLD if threshold is None else threshold
    curves = monitor.risk_curves(corpus, lag=lag)
    per_step = per_step_curves(curves, corpus, threshold)
    rule_first = first_alarm_steps(corpus, rule_flags(curves, rule))
    rule_row = decision_row(rule_first, corpus.lengths, corpus.unsafe)
    rule_row["fp_rate"] = rule_row["FP"] / max(1, rule_row["FP"] + rule_row["TN"])
    rule_row["recall"] = rule_row["TP"] / max(1, rule_row["unsafe"])
    level = f"d={monitor.info.d:.4g}, " if monitor.n_states else ""
    return Evaluation(
        monitor=monitor,
        corpus=corpus,
        curves=curves,
        rule=rule,
        threshold=threshold,
        lag=lag,
        title=title or f"{monitor.info.case}: {level}{monitor.info.features} features",
        per_step=per_step,
        table=decision_table(curves, corpus),
        marks=milestones(per_step),
        rule_row=rule_row,
        warnings=rule_warnings(rule, curves, corpus, "test episodes"),
        picks=example_episodes(curves, corpus, rule),
        search=search,
    )


def write_report(
    monitor: Monitor,
    corpus: Corpus,
    out: Path,
    threshold: float | None = None,
    *,
    lag: bool = False,
    search: LevelSearch | None = None,
    title: str | None = None,
) -> dict:
    """Everything `smarla evaluate` promises, into `out`; returns the summary dict."""
    evaluation = evaluate(monitor, corpus, threshold=threshold, lag=lag, search=search, title=title)
    return write_evaluation(evaluation, out)


def write_evaluation(evaluation: Evaluation, out: Path) -> dict:
    """The tables, plots, summary.json and index.md of an evaluation; returns the summary."""
    e = evaluation
    monitor, corpus, rule, search, threshold = e.monitor, e.corpus, e.rule, e.search, e.threshold
    out.mkdir(parents=True, exist_ok=True)
    save_with(out / "per_step_metrics.csv", lambda path: e.per_step.to_csv(path, index=False))
    save_with(out / "decision_table.csv", lambda path: e.table.to_csv(path, index=False))
    save_with(out / "f1_milestones.csv", lambda path: e.marks.to_csv(path, index=False))
    plot_f1_curves(e.per_step, out / "f1_curves.png", e.title)
    plot_risk_examples(e.curves, corpus, e.picks, rule, path=out / "risk_examples.png")
    plot_thresholds(e.table, out / "thresholds.png")
    images = ["f1_curves.png", "risk_examples.png", "thresholds.png"]
    if search is not None:
        plot_level_search(search, out / "level_search.png")
        images.append("level_search.png")
        trials = pd.DataFrame([vars(t) for t in search.trials])
        save_with(out / "level_search.csv", lambda path: trials.to_csv(path, index=False))
    summary = e.summary
    atomic_write_text(out / "summary.json", jsonout.dumps(summary))
    at_threshold = e.table[e.table.threshold == threshold]
    lines = [
        f"# SMARLA evaluation: {e.title}",
        "",
        f"{corpus.n_episodes} episodes ({int(corpus.unsafe.sum())} unsafe, mean length "
        f"{corpus.lengths.mean():.1f}); prefix {'0..t-1 (lagged)' if e.lag else '0..t'}; "
        f"threshold {threshold}.",
        "",
        "## Decisions by the monitor's rule (sticky first alarm)",
        "",
        f"Rule: {rule.describe()}.",
        "",
        markdown_table(pd.DataFrame([e.rule_row])),
        "",
        *[f"**Warning:** {warning}" + "\n" for warning in e.warnings],
        f"## The paper's decisions at T={threshold} (sticky first alarm)",
        "",
        markdown_table(at_threshold.drop(columns=["threshold"])),
        "",
        "## Per-step macro F1 milestones",
        "",
        markdown_table(e.marks),
        "",
        "## Thresholds (RQ3)",
        "",
        markdown_table(e.table),
        "",
    ]
    if monitor.info.feature_importance:
        shares = sorted(monitor.info.feature_importance.items(), key=lambda item: -item[1])
        lines += [
            "## Which signals carry the warning",
            "",
            "The boosted model's share of split gain per feature (top 8).",
            "",
            markdown_table(
                pd.DataFrame(
                    [{"feature": n, "gain share %": round(g * 100, 1)} for n, g in shares[:8]]
                )
            ),
            "",
        ]
    if search is not None:
        lines += [
            "## Abstraction-level search (RQ4)",
            "",
            f"chosen d = {search.chosen_d:.4g}; best range (hold-out F1 within 0.01 of the "
            f"best): {', '.join(f'{d:.4g}' for d in search.best_range)}; plateau measured "
            f"on the {search.operation_set}.",
            "",
            markdown_table(pd.DataFrame([vars(t) for t in search.trials])),
            "",
        ]
    lines += ["## Plots", ""] + [f"![{name}]({name})" for name in images] + [""]
    atomic_write_text(out / "index.md", "\n".join(lines))
    return summary
