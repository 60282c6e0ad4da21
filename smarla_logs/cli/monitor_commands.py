"""Monitors: train, replay, and the whole analysis of a samples folder."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from .common import (
    LogPaths,
    app,
    backend_opened,
    complete_bars,
    console,
    emit_json,
    err_console,
    fit_progress_bar,
    fit_progress_updater,
    print_rule,
    progress_bar,
    section,
    settings_as_options,
    show_table,
    warn,
)
from .options import (
    BACKEND_OPTIONS,
    FIT_OPTIONS,
    FIT_OPTIONS_WITHOUT_LEVEL,
    OUTPUT_OPTIONS,
    PRINT_OPTIONS,
    AllowTrainingOption,
    FixedThresholdOption,
    LagOption,
    MonitorArgument,
    ThresholdOption,
)
from .words import said


def fit_monitor(corpus, out: Path, settings, *, quiet: bool = False, overwrite: bool = False):
    """api.fit with `settings` (an api.FitSettings) behind a progress bar, then its report and
    warnings printed (with `quiet`, only the result lines and the warnings)."""
    from .. import api

    with fit_progress_bar(quiet) as progress:
        fitted = api.fit(
            corpus, out, settings=settings, on_progress=fit_progress_updater(progress),
            overwrite=overwrite,
        )  # fmt: skip
        complete_bars(progress)
    if fitted.search is not None and not quiet:
        print_warning_search(fitted.search)
    print_fit(fitted, quiet)
    return fitted


def fit_document(fitted) -> dict:
    """A fit's results for --json: the monitor, where it went, its level search, warnings."""
    from ..monitors import describe as describe_monitor

    rule = fitted.monitor.rule
    return {
        "monitor": describe_monitor(fitted.monitor),
        "file": None if fitted.saved_to is None else str(fitted.saved_to),
        "calibration": {
            "recall": rule.calibration_recall,
            "episode_left_pct": rule.calibration_remaining_pct,
        },
        "level_search": None if fitted.search is None else fitted.search.to_dict(),
        "sample": fitted.monitor.info.sample,
        "warnings": [said(warning) for warning in fitted.warnings],
    }


def replay_document(replayed, out) -> dict:
    """A replay's results for --json: the per-criterion summary and what it wrote."""
    return {
        "out": str(out),
        "summary": replayed.summary.to_dict("records"),
        "training_episodes": replayed.training_episodes,
        "warnings": [said(warning) for warning in replayed.warnings],
    }


def print_fit(fitted, quiet: bool = False) -> None:
    monitor, corpus = fitted.monitor, fitted.corpus
    info = monitor.info
    report = info.holdout_report
    rows = [] if report is None else report.rows  # none: no split, or no whole-episode scores
    if rows and not quiet:
        table = Table(
            title=f"{info.case}: hold-out ({report.n_test or 0} episodes) of the "
            f"{corpus.n_episodes}-episode corpus"
        )
        for column in ("class", "precision", "recall", "F1", "support"):
            table.add_column(column, justify="right")
        for name, row in rows:
            table.add_row(
                name,
                f"{row['precision']:.3f}",
                f"{row['recall']:.3f}",
                f"{row['f1-score']:.3f}",
                str(int(row["support"])),
            )
        console.print(table)
    kind = monitor.model_text
    level = (
        f"d={info.d:.4g}, {monitor.n_states} abstract states"
        if monitor.n_states
        else "no abstract states"
    )
    console.print(
        f"monitor: {level}, {kind}, trained on {info.train_episodes} episodes "
        f"({info.train_unsafe} unsafe)" + (f" -> {fitted.saved_to}" if fitted.saved_to else "")
    )
    if info.feature_importance and not quiet:
        from ..monitors import signals_text

        console.print(signals_text(info.feature_importance, info.action_names))
    rule = monitor.rule
    print_rule(rule, monitor.statistic_description(rule.statistic))
    for warning in fitted.warnings:
        warn(warning)


def run_warning_level_search(corpus, settings):
    """The calibrated level search of a fit with `settings` behind a progress bar."""
    from .. import api

    with progress_bar() as progress:
        task = progress.add_task("choosing level d", total=None, note="")
        return api.select_level(
            corpus,
            settings=settings,
            on_trial=lambda trial: progress.update(task, advance=1, note=trial_note(trial)),
        )


def trial_note(trial) -> str:
    return f"d={trial.d:.4g}: {trial.n_states} states, recall {trial.recall:.3f}"


def edge_warning(search) -> str:
    from ..pipeline.fit import level_edge_warning

    return f"warning: {level_edge_warning(search)}"


def print_warning_search(search) -> None:
    table = Table(
        title=f"abstraction level by early warning at a {search.false_alarm_rate:.0%} "
        "false-alarm budget (calibration episodes)"
    )
    from ..monitors import name_of, percent_text, rate_text, threshold_text

    for column in (
        "stage",
        "d",
        "abstract states",
        name_of("recall"),
        name_of("episode_left_pct"),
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
            rate_text(trial.recall),
            percent_text(trial.remaining_pct),
            "never" if trial.threshold is None else threshold_text(trial.threshold),
            "" if math.isnan(trial.holdout_macro_f1) else f"{trial.holdout_macro_f1:.3f}",
            "<-" if trial.d == search.chosen_d else "",
        )
    show_table(table)
    console.print(
        f"chose d={search.chosen_d:.4g}: best recall at the budget, then the most of the "
        "episode left at the alarm (ties within 1 point go to the coarser level)"
    )


def print_replay(replayed, monitor, out: Path, threshold: float, rule=None, *, csv=False) -> None:
    print_summary(replayed, monitor, episodes_text(replayed), threshold, rule)
    risk = "risk.parquet, risk.csv" if csv else "risk.parquet"
    console.print(f"wrote {out}/{risk} ({len(replayed.risk)} steps), decisions.csv")


def print_summary(replayed, monitor, episodes: str, threshold: float, rule=None) -> None:
    """The decisions' table: the rule's row first and, for SMARLA, the paper's rule's; every
    column the summary has, each row's cell of each (summary_cells)."""
    from ..evaluation.describe import monitor_text

    for warning in replayed.warnings:
        warn(warning)
    summary = replayed.summary
    console.print(
        f"{monitor_text(monitor)}; alarm (its rule): {(rule or monitor.rule).describe()}",
        highlight=False,
    )
    if len(summary) > 1:
        console.print(
            f"alarm_CRITERION: the paper's rule, a fixed threshold T={threshold:g} on each "
            "criterion",
            highlight=False,
        )
    table = Table(title=f"{monitor.info.case}: {episodes}")
    columns, rows = summary_cells(summary)
    for column in columns:
        table.add_column(column, justify="right")
    for row in rows:
        table.add_row(*row)
    show_table(table)


def summary_cells(summary) -> tuple[list[str], list[list[str]]]:
    """(column names, rows of cells) of a summary table: each column by its name and each
    number as every surface shows it (the vocabulary's; "-" where there is none: the timing
    of a decision that caught no unsafe episode); one cell per column in every row, so no
    column is declared and left blank."""
    from ..monitors import name_of, shown

    columns = [str(column) for column in summary.columns]
    rows = [
        [shown(column, value) for column, value in zip(columns, row, strict=True)]
        for row in summary.itertuples(index=False)
    ]
    return [name_of(column) for column in columns], rows


@app.command()
def train(
    logs: LogPaths,
    out: Annotated[Path, typer.Option("--out", help="monitor file to write (.npz)")],
    settings=FIT_OPTIONS,
    output=OUTPUT_OPTIONS,
    backend=BACKEND_OPTIONS,
    printing=PRINT_OPTIONS,
) -> None:
    """Train a monitor: fit on 70% of the episodes, calibrate its alarm rule to the
    false-alarm budget on the other 30% (on average over calibration draws, or with
    --confidence C for this monitor with probability C); without --d, choose the level by
    early warning where the monitor's design reads abstract states. The hybrid judges its
    designs out of fold (2 folds) on the fit episodes, past 30,000 steps on a sample of whole
    episodes (every unsafe one, safe ones drawn to fill a tenth of the steps, 30,000 at
    least), then fits the chosen one on all of them; where it reads abstract states, each
    level is judged by a probe (the coarsest, middle and finest first; the others where those
    do not tie) and the chosen level alone is fitted (docs/monitors.md). Logs holding more
    than --max-steps steps are read as an episode-stratified sample of them (said in one
    line, kept in the monitor file)."""
    from .. import api
    from ..pipeline.fit import check_monitor_output

    overwrite, strict = output.overwrite, output.strict
    quiet, as_json = printing.quiet, printing.as_json
    check_monitor_output(out, overwrite=overwrite)  # before the fit, not after it
    with backend_opened(backend), api.strict_reading(strict):
        # its damage said in the fit's warnings
        corpus = api.load_logs(logs, max_steps=settings.max_steps, seed=settings.seed)
        if corpus.sample is not None:  # the memory bound, in one line (as warnings are)
            note = said(corpus.sample.describe())
            err_console.print(f"note: {note}", highlight=False, soft_wrap=True)
        fitted = fit_monitor(corpus, out, settings, quiet=quiet or as_json, overwrite=overwrite)
    emit_json(fit_document(fitted))


@app.command()
def replay(
    monitor_file: MonitorArgument,
    logs: LogPaths,
    out: Annotated[
        str, typer.Option("--out", help="output folder, or URL (then by file, as --jobs)")
    ],
    threshold: ThresholdOption = 0.5,
    lag: LagOption = False,
    alarm_on_unseen: Annotated[bool, typer.Option(help="an unseen abstract state alarms")] = False,
    csv: Annotated[
        bool, typer.Option("--csv", help="also write risk.csv (the rows of risk.parquet)")
    ] = False,
    allow_training_episodes: AllowTrainingOption = False,
    overlay: Annotated[
        bool,
        typer.Option(
            "--overlay",
            help="also write risk.mcap (the risk per step on the logs' own times, to open "
            "with them in Foxglove) and foxglove-layout.json",
        ),
    ] = False,
    output=OUTPUT_OPTIONS,
    backend=BACKEND_OPTIONS,
    printing=PRINT_OPTIONS,
) -> None:
    """Replay logs through a monitor: risk.parquet (with --csv risk.csv too), decisions.csv,
    summary table; with --overlay risk.mcap and a Foxglove layout; with --backend or --jobs,
    one task per log and risk/ with one Parquet file per log."""
    from .. import api
    from ..io.staged_outputs import check_output_folder
    from ..pipeline.inputs import open_monitor

    overwrite, strict = output.overwrite, output.strict
    # Before the monitor is read; the api sees the monitor only once loaded, not its file.
    check_output_folder(out, overwrite=overwrite, inputs=[monitor_file, *logs])
    monitor = open_monitor(monitor_file, logs, verb="replay")
    if alarm_on_unseen and monitor.n_states == 0:
        err_console.print(
            "warning: this monitor uses no abstract states (its design chose the step "
            "features), so --alarm-on-unseen never fires"
        )
    # api.replay chooses in one process or by file (the backend open around it decides).
    with settings_as_options(), backend_opened(backend), api.strict_reading(strict):
        replayed = api.replay(
            monitor, logs, out, threshold=threshold, lag=lag, alarm_on_unseen=alarm_on_unseen,
            csv=csv, allow_training_episodes=allow_training_episodes, overlay=overlay,
            overwrite=overwrite,
        )  # fmt: skip
    if replayed.risk is None:
        print_summary(replayed, monitor, episodes_text(replayed), threshold)
        console.print(
            f"wrote {out}/risk/ ({len(replayed.partitions)} file(s), {replayed.steps} steps), "
            "decisions.csv"
        )
        emit_json(replay_document(replayed, out) | {"files": len(replayed.partitions)})
        return
    print_replay(replayed, monitor, out, threshold, csv=csv)
    if overlay:
        console.print(f"wrote {out}/risk.mcap (open it with the logs), foxglove-layout.json")
    emit_json(replay_document(replayed, out) | {"steps": len(replayed.risk)})


def episodes_text(replayed) -> str:
    decisions = replayed.decisions
    return f"{len(decisions)} episodes ({int(decisions['unsafe'].sum())} unsafe)"


@app.command()
def analyse(
    samples: Annotated[Path, typer.Argument(help="folder of CASE/train and CASE/test corpora")],
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    threshold: FixedThresholdOption = None,
    settings=FIT_OPTIONS_WITHOUT_LEVEL,
    allow_training_episodes: AllowTrainingOption = False,
    output=OUTPUT_OPTIONS,
    printing=PRINT_OPTIONS,
) -> None:
    """The whole analysis per CASE: train (level chosen automatically), replay, evaluate, and a
    Rerun recording of a safe, an unsafe and a false-positive test episode. A case that fails
    is reported and the others go on (exit 1 if any failed)."""
    from .. import api
    from ..io.staged_outputs import check_output_folder
    from ..pipeline.replay import fixed_rule
    from .viz_command import print_views

    overwrite, strict = output.overwrite, output.strict
    quiet, as_json = printing.quiet, printing.as_json
    quiet = quiet or as_json
    check_output_folder(out, overwrite=overwrite, inputs=[samples])
    with fit_progress_bar(quiet) as progress, api.strict_reading(strict):
        case = {"name": ""}  # each case's fit, its phases' bars as train's, named by the case
        analysis = api.analyse(
            samples,
            out,
            settings=settings,
            threshold=threshold,
            on_case=lambda name: case.update(name=name),
            on_progress=fit_progress_updater(progress, where=lambda: case["name"]),
            allow_training_episodes=allow_training_episodes,
            overwrite=overwrite,
        )
        complete_bars(progress)
    cases = {}
    for name, result in analysis.cases.items():
        section(name)
        if result.fitted.search is not None and not quiet:
            print_warning_search(result.fitted.search)
        print_fit(result.fitted, quiet)
        print_replay(
            result.replayed,
            result.fitted.monitor,
            out / name / "replay",
            result.replayed.threshold,
            fixed_rule(result.fitted.monitor, threshold),
        )
        console.print(f"recording: {result.shown.rrd} (open with: rerun {result.shown.rrd})")
        print_views(result.shown)
        cases[name] = {
            **fit_document(result.fitted),
            "replay": replay_document(result.replayed, out / name / "replay"),
            "report": str(out / name / "report" / "index.md"),
            "recording": result.shown.to_dict(),
        }
    for name, error in analysis.failed.items():
        err_console.print(f"error: {name} failed: {said(error)}")
    console.print(f"wrote {out}/index.md, summary.csv and index.html (open it in a browser)")
    emit_json(
        {
            "out": str(out),
            "index": str(out / "index.md"),
            "page": str(out / "index.html"),
            "summary": str(out / "summary.csv"),
            "cases": cases,
            "failed": {name: said(error) for name, error in analysis.failed.items()},
        }
    )
    if analysis.failed:
        raise typer.Exit(1)
