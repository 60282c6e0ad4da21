"""docs/results.md: our reproduction beside the paper's numbers, from `smarla reproduce` output."""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence

from ..monitors import (
    ALARM_STEP_COLUMN,
    EPISODE_LEFT_COLUMN,
    FALSE_ALARMS_COLUMN,
    PAPER_THRESHOLD,
    RECALL_COLUMN,
)
from . import paper


def paper_table_rows(decision_table: list[dict]) -> list[dict]:
    """The rows of an evaluation's decision table at the paper's fixed threshold (its Table 1),
    those results.md shows and `smarla reproduce --json` quotes."""
    return [row for row in decision_table if row["threshold"] == PAPER_THRESHOLD]


def _num(value, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _row(cells: Iterable[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _head_rows(columns: Sequence[str]) -> list[str]:
    """A Markdown table's first two rows: its column names and the separator."""
    return [_row(columns), "|" + "---|" * len(columns)]


def _table_head(title: str, columns: str, *, intro: str = "") -> list[str]:
    """A section's lines up to its table's first row: the title, the intro paragraph (if
    any), the table's head (`columns`: their names, "a | b | c")."""
    head = _head_rows(columns.split(" | "))
    return ["", f"## {title}", "", *([intro, ""] if intro else []), *head]


def _variants(results: dict) -> Iterator[tuple[str, str, dict, str]]:
    """(case, variant, its summary, its key in the paper's tables) of every variant."""
    for case, result in results.items():
        for variant, summary in result["variants"].items():
            key = f"{case}-frequency" if summary["features"] == "frequency" else case
            yield case, variant, summary, key


def _paper_setup(summary: dict) -> bool:
    """Whether the paper reported this variant (no lag, whole-episode training)."""
    return not summary["lag"] and summary.get("train_on", "episodes") == "episodes"


def render(
    results: dict, command: str, timings: list[dict], total_seconds: float, *, discussion: str = ""
) -> str:
    """The document; `discussion` (hand-written reading of the numbers) goes after the tables,
    so a rerun regenerates every number and keeps the prose."""
    stage_seconds = sum(t.get("first_run_seconds", t["seconds"]) for t in timings)
    lines = [
        "# SMARLA reproduction: our numbers beside the paper's",
        "",
        f"Produced by `{command}`. The stages took {stage_seconds / 60:.1f} min in all on "
        "this 2-core machine, agent training and recording included (this invocation: "
        f"{total_seconds / 60:.1f} min; cached stages are reused); the paper's "
        "experiments took about four weeks. Every number below is in the run folder's "
        "reports (`CASE/report-*/summary.json`).",
    ]
    lines += _table_head(
        "Agents and corpora",
        "case | agent | unsafe rate (train / test) | our corpora | paper's corpora | "
        "paper's budget",
    )
    for case, result in results.items():
        logs = result["logs"]
        agent = result["agent"]
        training = agent.get("training") or {}
        source = (
            f"trained here, kept {training.get('chosen_steps')} steps"
            if agent.get("source") == "trained"
            else f"shipped ({agent['source']})"
        )
        lines.append(
            f"| {case} | {source} | {logs['train']['unsafe'] / logs['train']['episodes']:.1%} / "
            f"{logs['test']['unsafe'] / logs['test']['episodes']:.1%} | "
            f"{logs['train']['episodes']} train ({logs['train']['unsafe']} unsafe), "
            f"{logs['test']['episodes']} test ({logs['test']['unsafe']} unsafe), mean length "
            f"{logs['test']['mean_length']:.1f} | {paper.CORPORA.get(case, '-')} | "
            f"{paper.BUDGETS.get(case, '-')} |"
        )
    lines += _table_head(
        "Decision table (Table 1), threshold 0.5",
        "case | variant | criterion | d (states) | decision min / avg / max | remaining % | "
        "FP | TP/unsafe",
        intro="Decision step min / avg / max over true positives, remaining % = (n-j-1)/n "
        "averaged, FP = false alarms. Ours first, the paper's in brackets.",
    )
    for case, variant, summary, key in _variants(results):
        for row in paper_table_rows(summary["decision_table"]):
            criterion = row["criterion"]
            ref = paper.DECISIONS.get(key, {}).get(criterion) if _paper_setup(summary) else None
            ref_steps = f" ({ref[0]} / {ref[1]} / {ref[2]})" if ref else ""
            ref_pct = f" ({ref[3]})" if ref else ""
            ref_fp = f" ({ref[4]})" if ref else ""
            ref_tp = (
                f" ({paper.TP_OF_UNSAFE.get(case)})"
                if ref and criterion == "upper" and case in paper.TP_OF_UNSAFE
                else ""
            )
            lines.append(
                f"| {case} | {variant} | {criterion} | {summary['d']:.4g} "
                f"({summary['n_states']}) | {_num(row['decision_min'], 0)} / "
                f"{_num(row['decision_avg'])} / {_num(row['decision_max'], 0)}{ref_steps} | "
                f"{_num(row['remaining_pct_avg'])}{ref_pct} | {row['FP']}{ref_fp} | "
                f"{row['TP']}/{row['unsafe']}{ref_tp} |"
            )
    lines += _table_head(
        "Per-step macro F1 (upper bound), carry-forward",
        "case | variant | ours: F1 >= 0.95 from t | >= 0.99 from t | plateau t | peak F1 | paper",
    )
    for case, variant, summary, key in _variants(results):
        upper = next(m for m in summary["f1_milestones"] if m["criterion"] == "upper")
        lines.append(
            f"| {case} | {variant} | {_num(upper['t_f1_above_0.95'])} | "
            f"{_num(upper['t_f1_above_0.99'])} | {upper['plateau_t']} | "
            f"{upper['peak_f1']:.3f} at t={upper['peak_t']} | "
            f"{paper.F1_MILESTONES.get(key, '-') if _paper_setup(summary) else '-'} |"
        )
    lines += _calibrated_section(results)
    if discussion:
        lines += ["", discussion.strip()]
    lines += _table_head("Wall time per stage", "case | stage | seconds")
    for timing in timings:
        if timing.get("cached"):
            cell = f"{timing['first_run_seconds']:.1f} (when it ran; reused from cache here)"
        else:
            cell = f"{timing['seconds']:.1f}"
        lines.append(f"| {timing['case']} | {timing['stage']} | {cell} |")
    lines.append("")
    return "\n".join(lines)


def _calibrated_section(results: dict) -> list[str]:
    """Beyond the paper: the paper's rule against the calibrated default, and the monitors side
    by side at the 5% budget with their seed spread."""
    cases = {case: r["calibrated"] for case, r in results.items() if "calibrated" in r}
    if not cases:
        return []
    lines = _table_head(
        "SMARLA: the paper's rule and the calibrated rule",
        "case | rule | d (states) | threshold | caught | false alarms | decision step avg | "
        "remaining %",
        intro="Paper: level by RQ4, forest refitted on all training episodes, alarm when the upper "
        "bound >= 0.5. Calibrated: level by early warning at the budget, forest fitted on 70% "
        "of the training episodes, alarm when the upper bound exceeds the split-conformal "
        "threshold set on the other 30% (5% false-alarm budget). Both on the same test logs; "
        "decision step and remaining % over caught unsafe episodes.",
    )
    for case, calibrated in cases.items():
        paper_summary = results[case]["variants"].get("default", {})
        for name, summary in (("paper", paper_summary), ("calibrated", calibrated["summary"])):
            rule = summary.get("rule_decisions")
            if rule is None:
                continue
            threshold = summary["rule"]["threshold"]
            safe = rule["FP"] + rule["TN"]
            lines.append(
                f"| {case} | {name} | {summary['d']:.4g} ({summary['n_states']}) | "
                f"{'never' if threshold is None else f'{threshold:.3f}'} | "
                f"{rule['TP']}/{rule['unsafe']} | {rule['FP']} ({rule['FP'] / max(1, safe):.1%}) "
                f"| {_num(rule['decision_avg'])} | {_num(rule['remaining_pct_avg'])} |"
            )
    lines += [
        "",
        "## Monitors side by side at the 5% budget (5 seeds)",
        "",
        "Each seed draws the fit/calibration split and the models; all at the calibrated "
        "level d above; mean [min-max] over seeds. smarla: the paper's forest on whole "
        "episodes; smarla-prefixes: trained on up to 32 prefixes per episode; hybrid: "
        "`--model hybrid`, the project's default (detail: the design its fit episodes chose, "
        "docs/monitors.md); "
        "step-classifier: boosted trees on (Q-vector, t, Q-gap); q-threshold: the best single "
        "Q statistic (Q-gap or max Q, either sign), chosen on the fit part. Per-step ROC AUC "
        "plots: `CASE/comparison/roc_auc_by_step.png` in the run folder.",
        "",
    ]
    columns = (
        "monitor",
        "caught",
        RECALL_COLUMN,
        FALSE_ALARMS_COLUMN,
        ALARM_STEP_COLUMN,
        EPISODE_LEFT_COLUMN,
        "mean AUC",
        "detail",
    )
    for case, calibrated in cases.items():
        lines += [f"**{case}**", "", *_head_rows(columns)]
        for row in calibrated["comparison"]:
            lines.append(_row(str(row[c]) for c in columns))
        signals = calibrated.get("signals") or []
        if signals:
            lines += [
                "",
                "Hybrid signals (share of split gain, mean over seeds): "
                + ", ".join(f"{s['feature']} {s['gain share %']}%" for s in signals[:5])
                + ".",
            ]
        lines.append("")
    return lines
