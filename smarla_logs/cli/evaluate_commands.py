"""The paper's evaluation: evaluate, select-level, reproduce."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ..monitors import (
    ALARM_STEP_COLUMN,
    DEFAULT_FALSE_ALARM_RATE,
    DEFAULT_SEED,
    DEFAULT_TREES,
    EPISODE_LEFT_COLUMN,
    FALSE_ALARMS_COLUMN,
    PAPER_MODEL,
)
from .common import (
    LogPaths,
    app,
    backend_opened,
    console,
    emit_json,
    err_console,
    output_mode,
    progress_bar,
    settings_as_options,
    show_table,
    warn,
    warn_lost,
)
from .monitor_commands import edge_warning, print_warning_search, run_warning_level_search
from .options import (
    BACKEND_OPTIONS,
    DEFAULT_FEATURES_OPTION,
    DEFAULT_TRAIN_ON_OPTION,
    OUTPUT_OPTIONS,
    PRINT_OPTIONS,
    AllowTrainingOption,
    FalseAlarmRateOption,
    FeaturesOption,
    FixedThresholdOption,
    ForestSeedOption,
    LagOption,
    LevelMethod,
    MonitorFileArgument,
    QuietOption,
    Scale,
    StrictOption,
    TrainOnOption,
    TreesOption,
)
from .words import said


@app.command()
def evaluate(
    monitor_file: MonitorFileArgument,
    logs: LogPaths,
    out: Annotated[Path, typer.Option("--out", help="report folder")],
    threshold: FixedThresholdOption = None,
    lag: LagOption = False,
    train: Annotated[
        list[str] | None,
        typer.Option(
            help="the monitor's training logs: also compare SMARLA, prefix training, the "
            "hybrid and two Q-value baselines at the monitor's budget (see --seeds)"
        ),
    ] = None,
    seeds: Annotated[
        int, typer.Option(min=1, max=20, help="seeds of the comparison (split and model)")
    ] = 5,
    allow_training_episodes: AllowTrainingOption = False,
    output=OUTPUT_OPTIONS,
    backend=BACKEND_OPTIONS,
    printing=PRINT_OPTIONS,
) -> None:
    """The paper's evaluation of a monitor on test logs: tables, plots, index.md, summary.json;
    with --train, monitors side by side at one false-alarm budget."""
    from .. import api

    overwrite, strict = output.overwrite, output.strict
    with backend_opened(backend), api.strict_reading(strict):
        _evaluate(
            monitor_file, logs, out, threshold, lag, train, seeds, allow_training_episodes,
            overwrite,
        )  # fmt: skip


def _evaluate(monitor_file, logs, out, threshold, lag, train, seeds, allow, overwrite) -> None:
    from .. import api
    from ..io.staged_outputs import check_output_folder
    from ..pipeline.compare import comparison_fits
    from ..pipeline.inputs import open_monitor

    inputs = [monitor_file, *logs, *(train or [])]
    check_output_folder(out, overwrite=overwrite, inputs=inputs)  # before any log is read
    monitor = open_monitor(monitor_file, logs, verb="evaluate")
    corpus = api.load_logs(logs, allow_mixed_agents=True)  # its damage in summary's warnings
    train_corpus = api.load_logs(train) if train else None
    if train_corpus is not None:  # before the output folder is made
        monitor.check_fits(train_corpus)
    with progress_bar(shown=train_corpus is not None) as progress:
        task = progress.add_task("comparing monitors", total=comparison_fits(seeds), note="")
        evaluated = api.evaluate(
            monitor,
            corpus,
            out,
            threshold=threshold,
            lag=lag,
            train=train_corpus,
            seeds=tuple(range(seeds)),
            on_fit=lambda name, seed: progress.update(task, advance=1, note=f"{name}, seed {seed}"),
            monitor_file=monitor_file,
            allow_training_episodes=allow,
            overwrite=overwrite,
        )
    summary = evaluated.summary
    _print_decisions(summary)
    for warning in summary["warnings"]:
        warn(warning)
    if evaluated.comparison is not None:
        _print_comparison(
            evaluated.comparison["table"], monitor.rule.false_alarm_rate or DEFAULT_FALSE_ALARM_RATE
        )
    console.print(f"report: {evaluated.index}; open {evaluated.page} in a browser")
    emit_json({"report": str(evaluated.index), "page": str(evaluated.page), **summary})


@app.command()
def compare(
    train: Annotated[list[str], typer.Argument(metavar="TRAIN", help="training logs (or folders)")],
    test: Annotated[list[str], typer.Option("--test", help="test logs (or folders)")],
    out: Annotated[Path, typer.Option("--out", help="comparison folder")],
    seeds: Annotated[
        int, typer.Option(min=1, max=20, help="seeds of the comparison (split and model)")
    ] = 5,
    false_alarm_rate: FalseAlarmRateOption = DEFAULT_FALSE_ALARM_RATE,
    allow_training_episodes: AllowTrainingOption = False,
    output=OUTPUT_OPTIONS,
    printing=PRINT_OPTIONS,
) -> None:
    """SMARLA, prefix training, the hybrid and two Q-value baselines side by side at one
    false-alarm budget, each fitted per seed on the same split of TRAIN and measured on
    --test: comparison*.csv, roc_auc_by_step.png, index.md and index.html (the page)."""
    from .. import api
    from ..io.staged_outputs import check_output_folder
    from ..pipeline.compare import comparison_fits

    overwrite, strict = output.overwrite, output.strict
    check_output_folder(out, overwrite=overwrite, inputs=[*train, *test])
    with api.strict_reading(strict):
        train_corpus = api.load_logs(train)
        test_corpus = api.load_logs(test, allow_mixed_agents=True)
    warn_lost(train_corpus)
    warn_lost(test_corpus)
    with progress_bar(shown=True) as progress:
        task = progress.add_task("comparing monitors", total=comparison_fits(seeds), note="")
        compared = api.compare_page(
            train_corpus,
            test_corpus,
            out,
            seeds=tuple(range(seeds)),
            false_alarm_rate=false_alarm_rate,
            on_fit=lambda name, seed: progress.update(task, advance=1, note=f"{name}, seed {seed}"),
            allow_training_episodes=allow_training_episodes,
            overwrite=overwrite,
        )
    seen = compared["training_episodes"]
    if seen["count"]:
        err_console.print(
            f"warning: {seen['count']} of the {seen['of']} test episodes are episodes of the "
            "training logs: not test results"
        )
    _print_comparison(compared["table"], false_alarm_rate)
    page = out / "index.html"
    console.print(f"comparison: {out / 'index.md'}; open {page} in a browser")
    emit_json(
        {
            "page": str(page),
            "table": compared["table"],
            "signals": compared["signals"],
            "training_episodes": seen,
            "warnings": compared["warnings"],
        }
    )


def _print_comparison(rows: list[dict], rate: float) -> None:
    table = Table(title=f"monitors at a {rate:.0%} false-alarm budget (mean [min-max] over seeds)")
    columns = ("monitor", "caught", FALSE_ALARMS_COLUMN, ALARM_STEP_COLUMN, EPISODE_LEFT_COLUMN)
    columns += ("mean AUC",)
    for column in columns:
        table.add_column(column, justify="right")
    for row in rows:
        table.add_row(*(str(row[c]) for c in columns))
    show_table(table)


@app.command("select-level")
def select_level(
    ctx: typer.Context,
    logs: LogPaths,
    method: Annotated[
        LevelMethod,
        typer.Option(
            help="calibrated: early warning at the false-alarm budget on the calibration "
            "episodes (what `smarla train` uses); paper: RQ4, hold-out F1 then the plateau"
        ),
    ] = LevelMethod.calibrated,
    test: Annotated[
        list[str] | None,
        typer.Option(help="paper method only: test logs for step 2 (default: the hold-out)"),
    ] = None,
    features: FeaturesOption = DEFAULT_FEATURES_OPTION,
    train_on: TrainOnOption = DEFAULT_TRAIN_ON_OPTION,
    trees: TreesOption = DEFAULT_TREES,
    seed: ForestSeedOption = DEFAULT_SEED,
    false_alarm_rate: FalseAlarmRateOption = DEFAULT_FALSE_ALARM_RATE,
    as_json: Annotated[bool, typer.Option("--json", help="print only the search, as JSON")] = False,
    strict: StrictOption = False,
    backend=BACKEND_OPTIONS,
    quiet: QuietOption = False,
) -> None:
    """Chooses the abstraction level d: by calibrated early warning (default) or the paper's RQ4."""
    from .. import api
    from ..pipeline.fit import check_level_search

    output_mode(quiet=quiet, as_json=as_json)
    settings = api.FitSettings(
        model=PAPER_MODEL,
        features=features.value,
        trees=trees,
        seed=seed,
        train_on=train_on.value,
        false_alarm_rate=false_alarm_rate,
    )
    # The paper's search scores hold-out F1 and calibrates no rule: a budget given to it
    # would be silently unused, so it is refused (the default is not "given"; by the source's
    # name, as typer brings its own copy of click and so of click's ParameterSource).
    rate_given = ctx.get_parameter_source("false_alarm_rate").name != "DEFAULT"
    with settings_as_options():
        check_level_search(method.value, settings, test_given=bool(test), budget_given=rate_given)
    with backend_opened(backend), api.strict_reading(strict):
        _select_level(logs, method, test, settings)


def _select_level(logs, method, test, settings) -> None:
    from .. import api

    corpus = api.load_logs(logs)
    test_corpus = api.load_logs(test) if test else None
    for read in (corpus, test_corpus):
        if read is not None:
            warn_lost(read)
    if method is LevelMethod.calibrated:
        search = run_warning_level_search(corpus, settings)
        print_warning_search(search)
        if search.at_edge:
            err_console.print(edge_warning(search))
    else:
        search = run_level_search(corpus, test_corpus, settings)
    emit_json(search.to_dict())


def run_level_search(train_corpus, test_corpus, settings):
    from .. import api

    table = Table(title="abstraction-level search")
    for column in ("stage", "d", "abstract states", "hold-out macro F1", "plateau t", "final F1"):
        table.add_column(column, justify="right")
    with progress_bar() as progress:
        task = progress.add_task("level search", total=None, note="")

        def on_trial(trial) -> None:
            progress.update(task, advance=1, note=f"d={trial.d:.4g} ({trial.n_states} states)")

        search = api.select_level(
            train_corpus, settings=settings, method="paper", test=test_corpus, on_trial=on_trial
        )
    for trial in sorted(search.trials, key=lambda trial: trial.d):
        table.add_row(
            trial.stage,
            f"{trial.d:.4g}",
            str(trial.n_states),
            f"{trial.holdout_macro_f1:.3f}",
            "" if trial.plateau_t is None else str(trial.plateau_t),
            "" if trial.final_macro_f1 is None else f"{trial.final_macro_f1:.3f}",
        )
    show_table(table)
    console.print(
        f"chosen d={search.chosen_d:.4g}: earliest plateau among the levels within "
        f"0.01 of the best hold-out F1 (plateau on the {search.operation_set})"
    )
    return search


@app.command()
def reproduce(
    out: Annotated[Path, typer.Option("--out", help="run folder (stages are cached in it)")],
    case: Annotated[
        list[str] | None, typer.Option(help="the paper's case(s); default: all three")
    ] = None,
    scale: Annotated[
        Scale, typer.Option(help="paper (2200/1000, 4000/1000), small (400/200) or tiny")
    ] = Scale.paper,
    train_agents: Annotated[
        bool, typer.Option(help="train fresh agents (default: the shipped ones)")
    ] = False,
    jobs: Annotated[int, typer.Option(min=1, help="parallel recording processes")] = 2,
    docs: Annotated[Path | None, typer.Option(help="also write results.md here")] = None,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite",
            help="take a folder that holds another smarla command's output, emptied first "
            "(an earlier reproduce's is resumed; one holding files smarla did not write is "
            "refused even so)",
        ),
    ] = False,
    printing=PRINT_OPTIONS,
) -> None:
    """The paper's pipeline end to end per case; writes OUT/results.md beside the paper. The
    stage log always goes to OUT/run.log; on the console it is silenced with --quiet (which
    prints only the results.md line) and goes to stderr with --json (the files and each case's
    headline numbers on stdout)."""
    import time as time_module

    from .. import api
    from ..pipeline.reproduce import check_reproduce

    quiet, as_json = printing.quiet, printing.as_json

    with settings_as_options(cases="--case"):
        check_reproduce(case, scale.value)
    bars: dict[str, tuple] = {}

    def on_progress(description: str, done: int, total: int) -> None:
        if description not in bars:  # one bar per recording or training, closed when full
            bar = progress_bar()
            bars[description] = (bar, bar.add_task(description, total=total, note=""))
            bar.start()
        bar, task = bars[description]
        bar.update(task, completed=done)
        if done >= total:
            bar.stop()

    # Opened at the first line, once api.reproduce has taken the folder (not before its
    # refusals: a run.log would make a new folder one that holds files).
    log_file = []

    def log(line: str) -> None:
        stamp = time_module.strftime("%H:%M:%S")
        if as_json:  # stdout holds the one document
            err_console.print(f"[{stamp}] {line}", highlight=False)
        elif not quiet:
            console.print(f"[{stamp}] {line}", highlight=False)
        if not log_file:
            log_file.append(open(out / "run.log", "a"))  # noqa: SIM115 (closed below)
        log_file[0].write(f"{stamp} {line}\n")
        log_file[0].flush()

    try:
        reproduced = api.reproduce(
            out,
            case,
            scale.value,
            train_agents,
            jobs=jobs,
            docs=docs,
            log=log,
            on_progress=on_progress,
            overwrite=overwrite,
        )
    finally:
        for bar, _ in bars.values():
            bar.stop()
        for opened in log_file:
            opened.close()
    if quiet:  # otherwise the log's last line said it
        console.print(f"results: {reproduced.results_md}")
    emit_json(reproduced.to_dict())


def _print_decisions(summary: dict) -> None:
    """The rule's decisions, then (SMARLA) the paper's rule's at its fixed T."""
    monitor = summary["monitor"]
    shown = summary["rule_decisions_shown"]
    numbers = ", ".join(
        f"{shown[key]['name']} {shown[key]['text']}"
        for key in (
            "TP",
            "FP",
            "FN",
            "TN",
            "recall",
            "fp_rate",
            "decision_avg",
            "remaining_pct_avg",
        )
    )
    console.print(
        f"{summary['case']}: {monitor['model_name']} monitor ({monitor['design']}), its rule "
        f"({summary['alarm_rule']['description']}): {numbers}",
        highlight=False,
    )
    console.print(summary["alarm_rule"]["reads"], highlight=False)
    console.print(f"promise: {said(summary['alarm_rule']['guarantee'])}")
    measured = summary["false_alarm_check"]
    if measured is not None:
        verdict = (
            ""
            if measured["budget"] is None
            else f", {'consistent with' if measured['consistent'] else 'above'} the "
            f"{measured['budget']:.1%} budget"
        )
        console.print(
            f"false alarms on the {measured['safe']} safe test episodes: {measured['rate']:.1%} "
            f"(95% interval {measured['low']:.1%}-{measured['high']:.1%}){verdict}"
        )
    if "decision_table" not in summary:  # the paper's fixed-threshold criteria are SMARLA's
        return
    threshold = summary["threshold"]
    table = Table(title=f"{summary['case']}: the paper's rule, a fixed threshold T={threshold:g}")
    from ..monitors import name_of, shown

    columns = (
        "TP",
        "FP",
        "FN",
        "decision_min",
        "decision_avg",
        "decision_max",
        "remaining_pct_avg",
    )
    table.add_column("criterion", justify="right")
    for column in columns:
        table.add_column(name_of(column), justify="right")
    for row in summary["decision_table"]:
        if row["threshold"] == threshold:
            table.add_row(row["criterion"], *[shown(c, row[c]) for c in columns])
    show_table(table)
