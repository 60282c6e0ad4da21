"""The evaluation report folder: tables (CSV + Markdown), PNG plots, index.md, index.html,
summary.json. The monitor's own rule comes first and alone; the paper's fixed-threshold tables
(Table 1, RQ3) are SMARLA's only."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..base import jsonout
from ..base.names import markdown_text
from ..corpus import Corpus
from ..io.atomic import atomic_write_text, save_with
from ..monitors import (
    PAPER_THRESHOLD,
    AlarmRule,
    FalseAlarms,
    LevelSearch,
    Monitor,
    RiskCurves,
    decision_row,
    false_alarms,
    first_step_above,
    in_words,
    is_number,
    name_of,
    per_step_curves,
    per_step_rule_curve,
    plateau_step,
    rates,
    rule_warnings,
    shown,
    threshold_text,
)
from ..scoring import (
    Applies,
    first_alarm_steps,
    paper_rule_name,
    paper_twin,
    pick_examples,
    rule_flags,
)
from .decisions import decision_table
from .describe import (
    alarm_timing,
    design_text,
    first_step_text,
    guarantee_text,
    model_name,
    monitor_text,
    reads_sentence,
    sentence_case,
    signal_gains,
)
from .figures import Figures, build_figures
from .plots import (
    plot_f1_curves,
    plot_level_search,
    plot_risk_examples,
    plot_thresholds,
)


def markdown_table(frame: pd.DataFrame, digits: int = 3, missing: str = "-") -> str:
    """A Markdown table of `frame`: a statistic's column by its name, its numbers as every
    surface shows them (the vocabulary's); any other column as it is, floats to `digits`."""

    def cell(column: str, value) -> str:
        if is_number(column):
            return shown(column, value)
        if value is None or value is pd.NA or (isinstance(value, float) and math.isnan(value)):
            return missing
        if isinstance(value, float):
            return f"{value:.{digits}f}".rstrip("0").rstrip(".")
        return markdown_text(value)  # a case, a model's or a design's name: text, not markup

    columns = [str(column) for column in frame.columns]
    lines = [
        "| " + " | ".join(name_of(c) for c in columns) + " |",
        "|" + "---|" * len(columns),
    ]
    lines += [
        "| " + " | ".join(cell(c, v) for c, v in zip(columns, row, strict=True)) + " |"
        for row in frame.itertuples(index=False)
    ]
    return "\n".join(lines)


def milestones(curves: pd.DataFrame) -> pd.DataFrame:
    """Per decision in the per-step table: when macro F1 first stays above 0.95 and 0.99, its
    plateau and peak."""
    rows = []
    for criterion, part in curves.groupby("criterion", sort=False):
        f1 = part.f1_macro.to_numpy()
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


def criterion_label(criterion: str, e: Evaluation) -> str:
    """A decision as a reader should see it: the monitor's rule, or the paper's
    fixed-threshold criterion at T (both, when the rule is that criterion)."""
    rule = f"the monitor's rule: {e.rule.statistic}"
    if criterion == "rule":
        return rule
    paper = paper_rule_name(criterion, e.threshold)
    return f"{rule} = {paper}" if criterion == e.twin else paper


def named_criteria(frame: pd.DataFrame, e: Evaluation) -> pd.DataFrame:
    frame = frame.copy()
    frame["criterion"] = [criterion_label(c, e) for c in frame.criterion]
    return frame


@dataclass
class Evaluation:
    """The paper's evaluation of a monitor on a corpus, computed (write_evaluation writes it).
    per_step and marks hold the monitor's rule (criterion "rule") and, for SMARLA, the paper's
    criteria at T; table (the paper's Table 1 sweep) is None for other monitors. marks and
    figures are drawn from the rest when it is made."""

    monitor: Monitor
    corpus: Corpus
    curves: RiskCurves
    rule: AlarmRule
    threshold: float
    lag: bool
    title: str
    per_step: pd.DataFrame
    table: pd.DataFrame | None
    marks: pd.DataFrame = field(init=False)  # per decision of per_step: its F1 milestones
    rule_row: dict
    false_alarm_check: FalseAlarms | None  # the test false-alarm rate against the budget
    first_alarm: np.ndarray  # per episode: the rule's first alarm step, -1 where none
    warnings: list[str]
    picks: dict[str, int]
    figures: Figures = field(init=False)  # every plot's and the page's figures
    applies: Applies
    twin: str | None = None  # the paper's criterion the rule is, when it is one (no "rule" rows)
    search: LevelSearch | None = None
    # The test episodes the monitor was fitted or calibrated on (monitors' SeenEpisodes
    # to_dict, with their ids), allowed by the caller; None: not checked.
    training_episodes: dict | None = None

    def __post_init__(self) -> None:
        self.marks = milestones(self.per_step)
        self.figures = build_figures(
            curves=self.curves,
            corpus=self.corpus,
            rule=self.rule,
            picks=self.picks,
            per_step=self.per_step,
            paper_table=self.table,
            rule_row=self.rule_row,
            threshold=self.threshold,
            bounds=self.applies.bounds,
            twin=self.twin,
        )

    def with_seen(self, seen) -> Evaluation:
        """This evaluation saying, in its summary and warnings, which of its episodes the
        monitor was fitted or calibrated on (`seen`, a monitors.SeenEpisodes)."""
        ids = [int(i) for i in seen.ids[seen.mask]]
        self.training_episodes = seen.to_dict() | {"episode_ids": ids}
        if seen.note():
            self.warnings = [seen.note(), *self.warnings]
        return self

    @property
    def paper(self) -> bool:
        """Whether the paper's fixed-threshold criteria apply (SMARLA's monitors)."""
        return self.table is not None

    @property
    def summary(self) -> dict:
        monitor, corpus = self.monitor, self.corpus
        summary = {
            "case": monitor.info.case,
            "monitor": monitor.info.to_record()
            | {
                "n_states": monitor.n_states,
                "model_name": model_name(monitor),
                "design": design_text(monitor),
            },
            "alarm_rule": self.rule.to_dict()
            | {
                "description": self.rule.describe(),
                "statistic_meaning": monitor.statistic_description(self.rule.statistic),
                "threshold_text": threshold_text(self.rule.threshold),
                "reads": reads_sentence(monitor, self.rule),
            },
            "signal_gains": signal_gains(monitor),
            "rule_decisions": self.rule_row,
            # the same numbers as a person reads them: each statistic's name and its text
            "rule_decisions_shown": in_words(self.rule_row),
            "false_alarm_check": (
                None if self.false_alarm_check is None else self.false_alarm_check.to_dict()
            ),
            "warnings": self.warnings,
            "lag": self.lag,
            "corpus": {
                "files": corpus.files,
                "episodes": corpus.n_episodes,
                "unsafe": int(corpus.unsafe.sum()),
                "steps": corpus.n_steps,
                "mean_length": float(corpus.lengths.mean()),
            },
            "f1_milestones": self.marks.to_dict(orient="records"),
            "example_episodes": {name: int(corpus.episode_id[i]) for name, i in self.picks.items()},
            "level_search": self.search.to_dict() if self.search else None,
            "training_episodes": self.training_episodes,
        }
        if self.paper:  # the paper's tables, at its fixed threshold T
            summary["threshold"] = self.threshold
            summary["decision_table"] = self.table.to_dict(orient="records")
        return summary


def evaluate(
    monitor: Monitor,
    corpus: Corpus,
    *,
    threshold: float | None = None,
    lag: bool = False,
    search: LevelSearch | None = None,
    title: str | None = None,
) -> Evaluation:
    """threshold=None: alarms by the monitor's own rule, and (SMARLA) the paper's tables at
    T=0.5; a number T: the paper's fixed rule (SMARLA: upper bound >= T; others: P >= T) and
    its tables at T."""
    applies = Applies.of(monitor)
    paper = bool(monitor.paper_criteria)
    if threshold is None:
        rule = monitor.rule
    else:
        rule = AlarmRule.fixed(threshold, monitor.fixed_statistic)
    threshold = PAPER_THRESHOLD if threshold is None else threshold
    curves = monitor.risk_curves(corpus, lag=lag)
    twin = paper_twin(rule, threshold) if paper else None
    parts = [] if twin else [per_step_rule_curve(curves, corpus, rule)]
    table = None
    if paper:
        parts.append(per_step_curves(curves, corpus, threshold))
        table = decision_table(curves, corpus)
    per_step = pd.concat(parts, ignore_index=True)
    first = first_alarm_steps(corpus, rule_flags(curves, rule))
    rule_row = decision_row(first, corpus.lengths, corpus.unsafe)
    measured = rates(rule_row)
    rule_row["fp_rate"], rule_row["recall"] = measured["fp_rate"], measured["recall"]
    measured = false_alarms(rule, rule_row["FP"], rule_row["FP"] + rule_row["TN"])
    return Evaluation(
        monitor=monitor,
        corpus=corpus,
        curves=curves,
        rule=rule,
        threshold=threshold,
        lag=lag,
        title=title or f"{monitor.info.case}: {monitor_text(monitor)}",
        per_step=per_step,
        table=table,
        rule_row=rule_row,
        false_alarm_check=measured,
        first_alarm=first,
        warnings=corpus.damage_warnings() + rule_warnings(rule, curves, corpus, "test episodes"),
        picks=example_episodes(curves, corpus, rule),
        applies=applies,
        twin=twin,
        search=search,
    )


def write_evaluation(
    evaluation: Evaluation,
    out: Path,
    *,
    monitor_file: str | Path | None = None,
    comparison: dict | None = None,
) -> dict:
    """Everything `smarla evaluate` promises, into `out`: the tables, plots, summary.json,
    index.md and index.html (its plotting library in out/assets/) of an evaluation; returns
    the summary. monitor_file: the monitor's path, for the commands the HTML page gives;
    comparison: the comparison of monitors already written beside (api.compare's result), its
    section in index.md, summary.json and the page."""
    from .html_report import write_html_report

    e = evaluation
    search = e.search
    out.mkdir(parents=True, exist_ok=True)
    save_with(out / "per_step_metrics.csv", lambda path: e.per_step.to_csv(path, index=False))
    if e.paper:
        save_with(out / "decision_table.csv", lambda path: e.table.to_csv(path, index=False))
    save_with(out / "f1_milestones.csv", lambda path: e.marks.to_csv(path, index=False))
    plot_f1_curves(e.figures, out / "f1_curves.png", e.title)
    plot_risk_examples(e.figures, out / "risk_examples.png")
    plot_thresholds(e.figures, out / "thresholds.png")
    images = ["f1_curves.png", "risk_examples.png", "thresholds.png"]
    if search is not None:
        plot_level_search(search, out / "level_search.png")
        images.append("level_search.png")
        trials = pd.DataFrame([vars(t) for t in search.trials])
        save_with(out / "level_search.csv", lambda path: trials.to_csv(path, index=False))
    summary, index = e.summary, index_markdown(e, images)
    if comparison is not None:
        summary = {**summary, "comparison": comparison["table"]}
        index += "\n" + comparison["markdown"]
    atomic_write_text(out / "summary.json", jsonout.dumps(summary))
    write_html_report(e, out, monitor_file=monitor_file, comparison=comparison)
    # The page a reader opens first comes last: a run that failed before it leaves no index.md
    # that looks like a whole report.
    atomic_write_text(out / "index.md", index)
    return summary


def index_markdown(e: Evaluation, images: list[str]) -> str:
    monitor, corpus, rule, search, threshold = e.monitor, e.corpus, e.rule, e.search, e.threshold
    start = first_step_text(e.rule_row["alarms_at_t0"], e.rule_row["TP"] + e.rule_row["FP"])
    lines = [
        f"# Evaluation: {markdown_text(e.title)}",
        "",
        f"Model {model_name(monitor)}, design: {design_text(monitor)}. "
        f"{corpus.n_episodes} test episodes ({int(corpus.unsafe.sum())} unsafe, mean length "
        f"{corpus.lengths.mean():.1f}); prefix {'0..t-1 (lagged)' if e.lag else '0..t'}. "
        "Interactive: [index.html](index.html) (every figure below, a threshold to try, "
        "every episode's curve).",
        "",
        "## Decisions by the monitor's rule (sticky first alarm)",
        "",
        f"Rule: {rule.describe()}.",
        "",
        f"{sentence_case(reads_sentence(monitor, rule))}.",
        "",
        f"Promise: {guarantee_text(rule)}",
        "",
        markdown_table(pd.DataFrame([e.rule_row])),
        "",
        f"Alarm timing: {alarm_timing(e.rule_row)}.",
        "",
        *([f"{start}.", ""] if start else []),
        *(
            []
            if e.false_alarm_check is None
            else [f"Measured: {e.false_alarm_check.describe('safe test episodes')}.", ""]
        ),
        *[f"**Warning:** {warning}" + "\n" for warning in e.warnings],
    ]
    if e.paper:
        at_threshold = e.table[e.table.threshold == threshold].drop(columns=["threshold"])
        lines += [
            f"## The paper's rule: a fixed threshold T={threshold:g} on each criterion (sticky "
            "first alarm)",
            "",
            markdown_table(named_criteria(at_threshold, e)),
            "",
        ]
    lines += [
        "## Per-step macro F1 milestones",
        "",
        "Every episode classified at each t by the decision (carry-forward after it ends).",
        "",
        markdown_table(named_criteria(e.marks, e)),
        "",
    ]
    if e.paper:
        lines += [
            "## The paper's thresholds (RQ3)",
            "",
            markdown_table(e.table),
            "",
        ]
    if gains := signal_gains(monitor):
        lines += [
            "## Which signals carry the warning",
            "",
            "The boosted model's share of split gain per feature (top 8; Q-values by the "
            "case's action names, the file's feature name beside).",
            "",
            markdown_table(
                pd.DataFrame(
                    [
                        {
                            "signal": g["name"],
                            "feature": g["feature"],
                            "gain share %": round(g["share"] * 100, 1),
                        }
                        for g in gains[:8]
                    ]  # fmt: skip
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
    return "\n".join(lines)
