"""Monitors: train, replay, and the whole analysis of a samples folder."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ..atomic import atomic_write_text, save_with
from ..calibration import DEFAULT_FALSE_ALARM_RATE
from ..errors import SmarlaError
from . import LogPaths, app, console, err_console, fresh_output_folder, progress_bar, warn_lost
from .options import (
    FalseAlarmRateOption,
    Features,
    FeaturesOption,
    FixedThresholdOption,
    ForestSeedOption,
    LagOption,
    LevelOption,
    Model,
    ModelOption,
    ThresholdOption,
    TrainOn,
    TrainOnOption,
    TreesOption,
)


def fit_monitor(
    corpus,
    d: float | None,
    features: str,
    trees: int,
    seed: int,
    out: Path,
    train_on: str = "episodes",
    false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
    model: str = "smarla",
):
    """Chooses d when none is given, fits, calibrates, saves, prints the report and warnings."""
    from ..evaluation.rule_checks import rule_warnings
    from ..evaluation.warning_level_search import fit_calibrated

    if d is None:
        search = run_warning_level_search(
            corpus, features, trees, seed, false_alarm_rate, train_on, model
        )
        print_warning_search(search)
        d = search.chosen_d
        if search.at_edge:
            err_console.print(edge_warning(search))
    monitor = fit_calibrated(corpus, d, model, features, trees, seed, false_alarm_rate, train_on)
    try:
        monitor.save(out)
    except OSError as exc:
        raise SmarlaError(f"{out}: cannot write the monitor ({exc.strerror or exc})") from None
    info = monitor.info
    report = info.holdout_report
    table = Table(
        title=f"{info.case}: hold-out ({report.get('n_test', 0)} episodes) of the "
        f"{corpus.n_episodes}-episode corpus"
    )
    for column in ("class", "precision", "recall", "F1", "support"):
        table.add_column(column, justify="right")
    for name in ("safe", "unsafe", "macro avg", "weighted avg"):
        if name in report:
            row = report[name]
            table.add_row(
                name,
                f"{row['precision']:.3f}",
                f"{row['recall']:.3f}",
                f"{row['f1-score']:.3f}",
                str(int(row["support"])),
            )
    if "macro avg" in report:
        console.print(table)
    kind = (
        f"{info.features} features, {info.n_trees} trees"
        if info.model == "smarla"
        else f"hybrid model on its {info.features} features, {info.n_trees} boosted trees"
    )
    level = (
        f"d={info.d:.4g}, {monitor.n_states} abstract states"
        if monitor.n_states
        else "no abstract states (its fit episodes chose the step features)"
    )
    console.print(
        f"monitor: {level}, {kind}, trained on {info.train_episodes} episodes "
        f"({info.train_unsafe} unsafe) -> {out}"
    )
    if info.feature_importance:
        top = sorted(info.feature_importance.items(), key=lambda item: -item[1])[:5]
        console.print("signals (share of split gain): " + ", ".join(f"{n} {g:.0%}" for n, g in top))
    rule = monitor.rule
    console.print(f"alarm rule: {rule.describe()}")
    if rule.calibration_recall is not None:
        left = rule.calibration_remaining_pct
        console.print(
            f"on the calibration episodes: recall {rule.calibration_recall:.3f}"
            + ("" if left is None else f", {left:.1f}% of a caught episode left at its alarm")
        )
    if "test_episodes" in report:
        held_out = corpus.subset(report["test_episodes"])
        curves = monitor.risk_curves(held_out)
        for warning in rule_warnings(rule, curves, held_out, "hold-out episodes"):
            err_console.print(f"warning: {warning}")
    return monitor


def run_warning_level_search(
    corpus,
    features: str,
    trees: int,
    seed: int,
    false_alarm_rate: float,
    train_on: str,
    model: str = "smarla",
):
    """The calibrated level search behind a progress bar."""
    from ..evaluation.warning_level_search import search_warning_levels

    with progress_bar() as progress:
        task = progress.add_task("choosing level d", total=None, note="")

        def on_trial(trial) -> None:
            progress.update(
                task,
                advance=1,
                note=f"d={trial.d:.4g}: {trial.n_states} states, recall {trial.recall:.3f}",
            )

        return search_warning_levels(
            corpus,
            features,
            n_trees=trees,
            seed=seed,
            false_alarm_rate=false_alarm_rate,
            train_on=train_on,
            on_trial=on_trial,
            model=model,
        )


def edge_warning(search) -> str:
    return (
        f"warning: the chosen level d={search.chosen_d:.4g} ({search.chosen.n_states} abstract "
        "states) is at the edge of the searched range; a level outside it may warn better"
    )


def print_warning_search(search) -> None:
    table = Table(
        title=f"abstraction level by early warning at a {search.false_alarm_rate:.0%} "
        "false-alarm budget (calibration episodes)"
    )
    for column in (
        "stage",
        "d",
        "abstract states",
        "recall",
        "episode left %",
        "threshold",
        "hold-out macro F1",
        "",
    ):
        table.add_column(column, justify="right")
    for trial in search.trials:
        table.add_row(
            trial.stage,
            f"{trial.d:.4g}",
            str(trial.n_states),
            f"{trial.recall:.3f}",
            f"{trial.remaining_pct:.1f}",
            "never" if trial.threshold is None else f"{trial.threshold:.4f}",
            "" if math.isnan(trial.holdout_macro_f1) else f"{trial.holdout_macro_f1:.3f}",
            "<-" if trial.d == search.chosen_d else "",
        )
    console.print(table)
    console.print(
        f"chose d={search.chosen_d:.4g}: best recall at the budget, then the most of the "
        "episode left at the alarm (ties within 1 point go to the coarser level)"
    )


def replay_to_folder(
    monitor, corpus, out: Path, threshold: float, lag: bool, alarm_on_unseen: bool
):
    """Writes risk.parquet, risk.csv, decisions.csv and prints the per-criterion summary."""
    from ..monitor import check_corpus_fits
    from ..replay import confusion_summary
    from ..replay import replay as run_replay

    check_corpus_fits(corpus, monitor.info.case, monitor.info.n_actions)
    if corpus.metadata[0].agent_sha256 != monitor.info.agent_sha256:
        err_console.print(
            "warning: these logs were recorded with another agent than the monitor's training logs"
        )
    states = monitor.abstraction.transform(corpus.q_values) if monitor.abstraction else None
    if states is not None and (states < 0).mean() > 0.5:
        unseen = states < 0
        err_console.print(
            f"warning: {unseen.mean():.0%} of the steps are in abstract states the monitor "
            "never saw in training (another agent's logs, or a d too fine for this corpus?); "
            "their risk comes from the states it knows, or the empty prefix"
        )
    risk, decisions = run_replay(
        monitor, corpus, threshold, lag=lag, alarm_on_unseen=alarm_on_unseen
    )
    try:
        out.mkdir(parents=True, exist_ok=True)
        save_with(out / "risk.parquet", lambda path: risk.to_parquet(path, index=False))
        save_with(out / "risk.csv", lambda path: risk.to_csv(path, index=False))
        save_with(out / "decisions.csv", lambda path: decisions.to_csv(path, index=False))
    except OSError as exc:
        raise SmarlaError(f"{out}: cannot write results ({exc.strerror or exc})") from None
    summary = confusion_summary(decisions)
    console.print(
        f"alarm (the monitor's rule): {monitor.rule.describe()}; "
        f"alarm_CRITERION: fixed T={threshold}"
    )
    table = Table(
        title=f"{monitor.info.case}: {corpus.n_episodes} episodes "
        f"({int(corpus.unsafe.sum())} unsafe), T={threshold}"
    )
    for column in summary.columns:
        table.add_column(column, justify="right")
    for row in summary.itertuples(index=False):
        table.add_row(
            row.criterion,
            str(row.TP),
            str(row.FP),
            str(row.FN),
            str(row.TN),
            f"{row.recall:.3f}",
            f"{row.fp_rate:.3f}",
            f"{row.mean_alarm_step:.1f}",
        )
    console.print(table)
    console.print(f"wrote {out}/risk.parquet, risk.csv ({len(risk)} steps), decisions.csv")
    return summary


def check_model_options(model: Model, features: Features, train_on: TrainOn) -> None:
    if model is Model.hybrid and features is not Features.presence:
        raise typer.BadParameter("the hybrid model has its own features", param_hint="'--features'")
    if model is Model.hybrid and train_on is not TrainOn.episodes:
        raise typer.BadParameter(
            "the hybrid model always trains on prefixes", param_hint="'--train-on'"
        )


@app.command()
def train(
    logs: LogPaths,
    out: Annotated[Path, typer.Option("--out", help="monitor file to write (.npz)")],
    d: LevelOption = None,
    features: FeaturesOption = Features.presence,
    trees: TreesOption = 100,
    seed: ForestSeedOption = 0,
    train_on: TrainOnOption = TrainOn.episodes,
    false_alarm_rate: FalseAlarmRateOption = DEFAULT_FALSE_ALARM_RATE,
    model: ModelOption = Model.hybrid,
) -> None:
    """Train a monitor: fit on 70% of the episodes, calibrate its alarm rule to the
    false-alarm budget on the other 30%; without --d, choose the level by early warning."""
    from ..corpus import load_corpus

    check_model_options(model, features, train_on)
    corpus = load_corpus(logs)
    warn_lost(corpus)
    fit_monitor(
        corpus, d, features.value, trees, seed, out, train_on.value, false_alarm_rate, model.value
    )


@app.command()
def replay(
    monitor_file: Annotated[Path, typer.Argument(metavar="MONITOR", help="monitor file")],
    logs: LogPaths,
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    threshold: ThresholdOption = 0.5,
    lag: LagOption = False,
    alarm_on_unseen: Annotated[bool, typer.Option(help="an unseen abstract state alarms")] = False,
) -> None:
    """Replay logs through a monitor: risk.parquet/.csv, decisions.csv, summary table."""
    from ..corpus import load_corpus
    from ..monitor import load_monitor

    monitor = load_monitor(monitor_file)
    if alarm_on_unseen and monitor.n_states == 0:
        err_console.print(
            "warning: this monitor uses no abstract states (its design chose the step "
            "features), so --alarm-on-unseen never fires"
        )
    corpus = load_corpus(logs, allow_mixed_agents=True)
    warn_lost(corpus)
    replay_to_folder(monitor, corpus, fresh_output_folder(out), threshold, lag, alarm_on_unseen)


@app.command()
def analyse(
    samples: Annotated[Path, typer.Argument(help="folder of CASE/train and CASE/test corpora")],
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    threshold: FixedThresholdOption = None,
    features: FeaturesOption = Features.presence,
    trees: TreesOption = 100,
    seed: ForestSeedOption = 0,
    train_on: TrainOnOption = TrainOn.episodes,
    false_alarm_rate: FalseAlarmRateOption = DEFAULT_FALSE_ALARM_RATE,
    model: ModelOption = Model.hybrid,
) -> None:
    """The whole analysis per CASE: train (level chosen automatically), replay, evaluate, and a
    Rerun recording of a safe, an unsafe and a false-positive test episode."""
    import pandas as pd

    from ..corpus import load_corpus
    from ..evaluation.report import markdown_table, write_report
    from .viz_command import viz

    check_model_options(model, features, train_on)
    if not samples.is_dir():
        raise SmarlaError(f"{samples}: no such folder")
    fresh_output_folder(out)
    cases = sorted(p for p in samples.iterdir() if (p / "train").is_dir() and (p / "test").is_dir())
    if not cases:
        raise SmarlaError(f"{samples}: no CASE/train and CASE/test folders")
    summaries = []
    for case_dir in cases:
        console.rule(case_dir.name)
        case_out = out / case_dir.name
        monitor_file = case_out / "monitor.npz"
        monitor = fit_monitor(
            load_corpus([case_dir / "train"]),
            None,
            features.value,
            trees,
            seed,
            monitor_file,
            train_on.value,
            false_alarm_rate,
            model.value,
        )
        test = load_corpus([case_dir / "test"])
        summary = replay_to_folder(
            monitor, test, case_out / "replay", threshold or 0.5, False, False
        )
        write_report(monitor, test, case_out / "report", threshold)
        viz(
            monitor_file,
            [case_dir / "test"],
            case_out / f"{case_dir.name}.rrd",
            None,
            threshold,
            case_out / "pictures",
            None,
        )
        summary.insert(0, "case", case_dir.name)
        summary.insert(1, "d", monitor.info.d)
        summary.insert(2, "abstract_states", monitor.n_states)
        summaries.append(summary)
    table = pd.concat(summaries, ignore_index=True)
    save_with(out / "summary.csv", lambda path: table.to_csv(path, index=False))
    lines = [
        "# smarla analysis",
        "",
        f"`smarla analyse {samples} --out {out}`; alarms by "
        + ("each monitor's calibrated rule" if threshold is None else f"threshold {threshold}")
        + ". Per case: `monitor.npz`, `replay/` (risk and decisions), `report/` "
        "(evaluation with plots), `CASE.rrd` (open with `rerun`), `pictures/`.",
        "",
        markdown_table(table),
        "",
    ]
    lines += [f"- [{c.name} report]({c.name}/report/index.md)" for c in cases]
    atomic_write_text(out / "index.md", "\n".join(lines) + "\n")
    console.print(f"wrote {out}/index.md and summary.csv")
