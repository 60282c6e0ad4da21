"""A monitor on new logs: calibrate (a new alarm rule, the model kept) and check (does it
still hold). Parsing and printing only: the work is api.calibrate and api.check."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from ..base.errors import OutputError
from .common import (
    EXIT_RECALIBRATE,
    EXIT_RETRAIN,
    LogPaths,
    app,
    console,
    emit_json,
    err_console,
    print_rule,
    warn,
    warn_lost,
)
from .options import (
    OUTPUT_OPTIONS,
    PRINT_OPTIONS_JSON_FIRST,
    AllowTrainingOption,
    ConfidenceOption,
    MonitorArgument,
    StrictOption,
)

# What `smarla check` exits with per verdict, so that a pipeline can gate on it.
VERDICT_EXIT = {"holds": 0, "recalibrate": EXIT_RECALIBRATE, "retrain": EXIT_RETRAIN}


def _open_share(value: float | None) -> float | None:
    if value is not None and not (math.isfinite(value) and 0.0 < value < 1.0):
        raise typer.BadParameter(f"must be a number strictly between 0 and 1, got {value}")
    return value


@app.command()
def calibrate(
    monitor_file: MonitorArgument,
    logs: LogPaths,
    out: Annotated[Path, typer.Option("--out", help="the new monitor file to write (.npz)")],
    false_alarm_rate: Annotated[
        float | None,
        typer.Option(
            callback=_open_share, help="false-alarm budget A [default: the monitor's own]"
        ),
    ] = None,
    confidence: ConfidenceOption = None,
    marginal: Annotated[
        bool,
        typer.Option(help="the marginal rule even where the monitor's own rule has a confidence"),
    ] = False,
    output=OUTPUT_OPTIONS,
    printing=PRINT_OPTIONS_JSON_FIRST,
) -> None:
    """A new alarm rule from the episodes of LOGS, the fitted model kept (a new agent version,
    a changed environment): their safe episodes set the threshold, their unsafe ones give its
    recall; the new file records the logs and the rule it replaced. The confidence is the
    monitor's own unless --confidence or --marginal says otherwise."""
    from .. import api
    from ..pipeline.fit import check_monitor_output
    from ..pipeline.inputs import open_monitor

    overwrite, strict = output.overwrite, output.strict
    quiet, as_json = printing.quiet, printing.as_json
    if marginal and confidence is not None:
        raise typer.BadParameter(
            "give --confidence or --marginal, not both", param_hint="'--marginal'"
        )
    if Path(monitor_file).resolve() == out.resolve():
        raise OutputError(f"{out}: is the monitor being recalibrated; write the new one elsewhere")
    check_monitor_output(out, overwrite=overwrite)
    monitor = open_monitor(monitor_file, logs, verb="calibrate")
    with api.strict_reading(strict):
        corpus = api.load_logs(logs)  # its damage in the calibration's warnings
    recalibrated = api.calibrate(
        monitor,
        corpus,
        out,
        false_alarm_rate=false_alarm_rate,
        confidence=None if marginal else (confidence if confidence is not None else "keep"),
        overwrite=overwrite,
    )
    if as_json:
        emit_json(
            {
                "out": str(out),
                "rule": _rule_record(recalibrated.rule),
                "replaced_rule": _rule_record(recalibrated.previous),
                "calibrated_on": recalibrated.record,
                "notes": recalibrated.notes,
                "warnings": recalibrated.warnings,
            }
        )
        return
    rule = recalibrated.rule
    if not quiet:
        console.print(f"replaced: {recalibrated.previous.describe()}")
    print_rule(rule, monitor.statistic_description(rule.statistic))
    for note in recalibrated.notes:
        console.print(f"note: {note}")
    for warning in recalibrated.warnings:
        warn(warning)
    console.print(f"wrote {out}")


@app.command()
def check(
    monitor_file: MonitorArgument,
    logs: LogPaths,
    allow_training_episodes: AllowTrainingOption = False,
    strict: StrictOption = False,
    printing=PRINT_OPTIONS_JSON_FIRST,
) -> None:
    """Does the monitor still hold on LOGS: their safe episodes' false alarms against its
    budget, whether the model still separates unsafe from safe, what changed against its
    training corpus, and one verdict: holds (exit 0), recalibrate (exit 4) or retrain
    (exit 5); an error exits 1."""
    from .. import api
    from ..pipeline.inputs import open_monitor

    quiet, as_json = printing.quiet, printing.as_json
    monitor = open_monitor(monitor_file, logs, verb="check")
    with api.strict_reading(strict):
        corpus = api.load_logs(logs, allow_mixed_agents=True)
    warn_lost(corpus)  # one line per damaged file
    checked = api.check(monitor, corpus, allow_training_episodes=allow_training_episodes)
    if checked.seen_note:
        err_console.print(f"warning: {checked.seen_note}")
    if as_json:
        emit_json(checked.to_dict() | {"warnings": corpus.damage_warnings()})
    else:
        if not quiet:
            for line in check_lines(checked):
                console.print(line)
        console.print(f"verdict: {checked.verdict}: {'; '.join(checked.reasons)}")
    if VERDICT_EXIT[checked.verdict]:
        raise typer.Exit(VERDICT_EXIT[checked.verdict])


def check_lines(checked) -> list[str]:
    """What `smarla check` shows before its verdict."""
    lines = [
        f"{checked.episodes} episodes ({checked.unsafe} unsafe, {checked.safe} safe)",
        f"alarm rule: {checked.rule.describe()}",
    ]
    logs_agents = ", ".join(sha[:12] for sha in checked.agents)
    if checked.agents == [checked.training_agent]:
        lines.append(f"agent: {logs_agents}, as in the training corpus")
    else:
        lines.append(f"agent: {logs_agents}; the training corpus's: {checked.training_agent[:12]}")
    if checked.rule_agent != checked.training_agent:
        lines.append(f"the rule in force was calibrated on agent {checked.rule_agent[:12]}")
    if checked.q_outside_share is None:
        lines.append(
            "Q-values outside the training range: not known (this monitor file records no "
            "training Q range; files written from this version on do)"
        )
    else:
        lines.append(
            f"Q-values outside the training range: {checked.q_outside_share:.1%} of the steps"
        )
    if checked.unseen_share is not None:
        lines.append(f"steps in unseen abstract states: {checked.unseen_share:.1%}")
    seen = checked.training_episodes or {}
    if seen.get("count"):
        lines.append(
            f"training episodes among them: {seen['count']} of {seen['of']} (the monitor was "
            "fitted or calibrated on them: not test results)"
        )
    lines.append(checked.false_alarms.describe())
    if checked.unsafe:
        calibration = checked.rule.calibration_auc
        lines.append(
            f"unsafe caught: {checked.caught} of {checked.unsafe}; episode AUC "
            + ("-" if checked.auc is None else f"{checked.auc:.3f}")
            + ("" if calibration is None else f" (calibration episodes: {calibration:.3f})")
        )
    return lines


def _rule_record(rule) -> dict:
    return rule.to_dict() | {"description": rule.describe()}
