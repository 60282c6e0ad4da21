"""A monitor on new logs: calibrate (a new alarm rule, the model kept), check (does it still
hold), and what `smarla inspect` says of a monitor file. Parsing and printing only: the work
is api.calibrate, api.check and the monitor's own record."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from .. import jsonout
from . import LogPaths, app, console, err_console, output_file, warn_lost
from .options import ConfidenceOption, QuietOption

JsonOption = Annotated[bool, typer.Option("--json", help="print JSON instead of text")]
MonitorArgument = Annotated[
    str, typer.Argument(metavar="MONITOR", help="monitor file (or its URL)")
]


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
    as_json: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """A new alarm rule from the episodes of LOGS, the fitted model kept (a new agent version,
    a changed environment): their safe episodes set the threshold, their unsafe ones give its
    recall; the new file records the logs and the rule it replaced. The confidence is the
    monitor's own unless --confidence or --marginal says otherwise."""
    from .. import api
    from ..corpus import load_corpus
    from ..errors import SmarlaError

    if marginal and confidence is not None:
        raise typer.BadParameter(
            "give --confidence or --marginal, not both", param_hint="'--marginal'"
        )
    out = output_file(out)
    monitor = _load(monitor_file)
    if Path(monitor_file).resolve() == out.resolve():
        raise SmarlaError(f"{out}: is the monitor being recalibrated; write the new one elsewhere")
    corpus = load_corpus(logs)
    warn_lost(corpus)
    recalibrated = api.calibrate(
        monitor,
        corpus,
        out,
        false_alarm_rate=false_alarm_rate,
        confidence=None if marginal else (confidence if confidence is not None else "keep"),
    )
    if as_json:
        print(
            jsonout.dumps(
                {
                    "out": str(out),
                    "rule": _rule_record(recalibrated.rule),
                    "replaced_rule": _rule_record(recalibrated.previous),
                    "calibrated_on": recalibrated.record,
                    "notes": recalibrated.notes,
                    "warnings": recalibrated.warnings,
                },
                indent=2,
            )
        )
        return
    rule = recalibrated.rule
    if not quiet:
        console.print(f"replaced: {recalibrated.previous.describe()}")
    console.print(f"alarm rule: {rule.describe()}")
    console.print(f"promise: {rule.guarantee()}")
    if rule.calibration_recall is not None:
        left = rule.calibration_remaining_pct
        console.print(
            f"on the calibration episodes: recall {rule.calibration_recall:.3f}"
            + ("" if left is None else f", {left:.1f}% of a caught episode left at its alarm")
        )
    for note in recalibrated.notes:
        console.print(f"note: {note}")
    for warning in recalibrated.warnings:
        err_console.print(f"warning: {warning}")
    console.print(f"wrote {out}")


@app.command()
def check(
    monitor_file: MonitorArgument,
    logs: LogPaths,
    as_json: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Does the monitor still hold on LOGS: their safe episodes' false alarms against its
    budget, whether the model still separates unsafe from safe, what changed against its
    training corpus, and one verdict: holds, recalibrate or retrain."""
    from .. import api
    from ..corpus import load_corpus

    monitor = _load(monitor_file)
    corpus = load_corpus(logs, allow_mixed_agents=True)
    warn_lost(corpus)
    checked = api.check(monitor, corpus)
    if as_json:
        print(jsonout.dumps(checked.to_dict(), indent=2))
        return
    if not quiet:
        for line in check_lines(checked):
            console.print(line)
    console.print(f"verdict: {checked.verdict}: {'; '.join(checked.reasons)}")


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
    lines.append(checked.false_alarms.describe())
    if checked.unsafe:
        calibration = checked.rule.calibration_auc
        lines.append(
            f"unsafe caught: {checked.caught} of {checked.unsafe}; episode AUC "
            + ("-" if checked.auc is None else f"{checked.auc:.3f}")
            + ("" if calibration is None else f" (calibration episodes: {calibration:.3f})")
        )
    return lines


def _load(monitor_file: str):
    from ..monitors import load_monitor

    return load_monitor(monitor_file)


def _rule_record(rule) -> dict:
    return rule.to_dict() | {"description": rule.describe()}


# -- smarla inspect MONITOR ---------------------------------------------------------------------
def is_monitor_file(path: str) -> bool:
    return str(path).endswith(".npz")


def inspect_monitors(paths: list[str], as_json: bool) -> None:
    """`smarla inspect` of monitor files: where each came from and the promise its rule makes."""
    from dataclasses import asdict

    monitors = [(path, _load(path)) for path in paths]
    if as_json:
        records = [
            {
                "file": str(path),
                "design": monitor.design,
                "info": asdict(monitor.info),
                "rule": _rule_record(monitor.rule),
            }
            for path, monitor in monitors
        ]
        print(jsonout.dumps({"monitors": records}, indent=2))
        return
    for path, monitor in monitors:
        for line in monitor_lines(path, monitor):
            console.print(line)


def monitor_lines(path: str, monitor) -> list[str]:
    from ..monitors import AlarmRule

    info, rule = monitor.info, monitor.rule
    lines = [
        f"{path}: {info.case} monitor ({info.model}: {monitor.design})",
        f"trained on {info.train_episodes} episodes ({info.train_unsafe} unsafe) of agent "
        f"{info.agent_sha256[:12]}, smarla_logs {info.library_version}",
        f"alarm rule: {rule.describe()}",
        f"promise: {rule.guarantee()}",
    ]
    if rule.calibration_recall is not None:
        lines.append(f"on the calibration episodes: recall {rule.calibration_recall:.3f}")
    if not info.q_range:
        lines.append("training Q range: not recorded (a file written before it was)")
    for number, record in enumerate(info.recalibrations, start=1):
        replaced = AlarmRule.from_dict(record["replaced_rule"]).describe()
        lines.append(
            f"recalibration {number}: on {record['episodes']} episodes ({record['safe']} safe) "
            f"of agent {record['agent_sha256'][:12]} from {len(record['logs'])} file(s); "
            f"replaced {replaced}"
        )
    return lines
