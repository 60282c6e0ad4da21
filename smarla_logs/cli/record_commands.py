"""Recording and inspecting logs: record, train-agent, inspect."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ..base.errors import RecordingError
from .common import (
    app,
    check_address,
    console,
    emit_json,
    err_console,
    output_mode,
    progress_bar,
    quiet,
    settings_as_options,
    show_table,
)
from .options import (
    MAX_FOREST_SEED,
    MAX_RECORD_SEED,
    PRINT_OPTIONS,
    AddressOption,
    Backend,
    QuietOption,
    ReplaceOutputOption,
    TrustAgentOption,
)
from .words import said

CaseArgument = Annotated[
    str | None,
    typer.Argument(
        help="a registered case (a shipped one or a plug-in's) or package.module:CASE; omit "
        "it with --env"
    ),
]


@app.command()
def record(
    out: Annotated[str, typer.Option("--out", help="output folder or URL")],
    case: CaseArgument = None,
    episodes: Annotated[
        int | None, typer.Option(min=1, help="number of episodes (default 100, or one per start)")
    ] = None,
    seed: Annotated[
        int,
        typer.Option(
            min=0,
            max=MAX_RECORD_SEED,
            help="base seed: episode i uses seed + i (its id); the same seed records the same "
            "episodes, so give test logs their own (e.g. --seed 1000000 after a training run "
            "at the default 0)",
        ),
    ] = 0,
    agent: Annotated[
        str | None,
        typer.Option(
            help="SB3 DQN zip, or package.module:function (obs -> Q-values); default: the "
            "shipped agent of a shipped case"
        ),
    ] = None,
    env: Annotated[
        str | None,
        typer.Option(help="a gymnasium env id (module:EnvId imports its package): no case code"),
    ] = None,
    env_config: Annotated[
        str | None, typer.Option(help="--env only: gym.make's keyword arguments, as JSON")
    ] = None,
    unsafe_when: Annotated[
        str | None,
        typer.Option(
            help="--env only: the safety rule: crashed, terminated, info:KEY, or "
            "package.module:function, called as f(env, obs, terminated, truncated, info, t) "
            "-> bool; an unsafe step ends the episode"
        ),
    ] = None,
    name: Annotated[
        str | None, typer.Option(help="--env only: the case name in the logs (default: env id)")
    ] = None,
    start_states: Annotated[
        Path | None,
        typer.Option(
            help='JSON list of starts, one per episode: a state [..], or {"state": [..]} '
            'and/or {"options": {..}} for env.reset; or a .npy of states (rows)'
        ),
    ] = None,
    shard_size: Annotated[int, typer.Option(min=1, help="episodes per file")] = 500,
    jobs: Annotated[
        int, typer.Option(min=1, help="parallel recording processes (or local Ray CPUs)")
    ] = 1,
    overwrite: Annotated[bool, typer.Option(help="replace existing files")] = False,
    append: Annotated[
        bool,
        typer.Option(
            "--append",
            help="add to an --out folder that holds another recording's logs (seeds they "
            "hold, and logs of another case, safety rule or agent, are refused still)",
        ),
    ] = False,
    resume: Annotated[
        bool,
        typer.Option(
            help="keep the files an earlier, interrupted run of this same recording left "
            "complete (same case, agent, library versions and seeds) and record the rest"
        ),
    ] = False,
    scene: Annotated[
        bool,
        typer.Option(
            help="log the case's scene for `smarla viz` and the channels for Foxglove (the "
            "scene as foxglove.SceneUpdate, each step's values by name); they cost time per "
            "step and most of a log's size, and the monitor never reads them"
        ),
    ] = True,
    foxglove: Annotated[
        bool,
        typer.Option(
            help="with the scene, the channels for Foxglove; --no-foxglove keeps the scene "
            "for `smarla viz` and leaves them out (they cost about as much as the steps)"
        ),
    ] = True,
    start_time: Annotated[
        str | None,
        typer.Option(
            help="the wall-clock start the logs' times count from: seconds since 1970 or ISO "
            "8601 (2026-12-23T19:00:00Z); default: SOURCE_DATE_EPOCH if set, else now"
        ),
    ] = None,
    backend: Annotated[
        Backend | None,
        typer.Option(help='ray: the shards as Ray tasks (pip install -e ".[ray]")'),
    ] = None,
    address: AddressOption = None,
    trust_agent: TrustAgentOption = False,
    printing=PRINT_OPTIONS,
) -> None:
    """Record greedy episodes of a trained agent to MCAP logs: of a case, or of any gymnasium
    env with --env and --unsafe-when. --out may be a URL (s3://, gs://, file://)."""
    from .. import api
    from ..pipeline.record import check_record, shipped_agent

    check_address(backend, address)
    starts = load_starts(start_states) if start_states is not None else None
    if episodes is None:
        episodes = len(starts) if starts is not None else 100
    with settings_as_options():  # the api's refusals, before the case or agent is loaded
        check_record(
            seed=seed, episodes=episodes, resume=resume, overwrite=overwrite,
            start_time=start_time,
        )  # fmt: skip
    study = _case_from_options(case, env, env_config, unsafe_when, name)
    if agent is None:
        if env is not None:
            raise typer.BadParameter("--env needs --agent", param_hint="'--agent'")
        agent = str(shipped_agent(study.name))
    unsafe_count = [0, 0]
    # Started on the first finished episode, so set-up errors print alone, without a bar.
    progress = progress_bar()
    task = progress.add_task(f"recording {study.name}", total=episodes, note="")

    def on_episode(unsafe: bool) -> None:
        if unsafe_count[0] == 0:
            progress.start()
        unsafe_count[0] += 1
        unsafe_count[1] += int(unsafe)
        progress.update(task, advance=1, note=f"{unsafe_count[1]} unsafe")

    try:
        files = api.record(
            study,
            agent,
            episodes,
            out,
            seed=seed,
            shard_size=shard_size,
            jobs=jobs,
            overwrite=overwrite,
            resume=resume,
            on_note=lambda line: None if printing.quiet else console.print(line),
            on_episode=on_episode,
            starts=starts,
            on_warning=lambda line: err_console.print(f"warning: {line}"),
            scenes=scene,
            foxglove=foxglove,
            start_time=start_time,
            backend=None if backend is None else backend.value,
            address=address,
            trust_agent=trust_agent,
            append=append,
        )
    finally:
        progress.stop()
    rate = unsafe_count[1] / max(1, unsafe_count[0])
    console.print(
        f"wrote {len(files)} file(s) to {out}: {unsafe_count[0]} episodes, "
        f"{unsafe_count[1]} unsafe ({rate:.1%})"
    )
    emit_json(
        {
            "out": out,
            "case": study.name,
            "files": [str(file) for file in files],
            "episodes": unsafe_count[0],
            "unsafe": unsafe_count[1],
            "unsafe_rate": rate,
        }
    )


def _case_from_options(case, env, env_config, unsafe_when, name):
    from ..pipeline.record import case as find_case
    from ..pipeline.record import env_case

    if env is None:
        for option, value in (("--env-config", env_config), ("--unsafe-when", unsafe_when)):
            if value is not None:
                raise typer.BadParameter(f"{option} goes with --env", param_hint=f"'{option}'")
        if name is not None:
            raise typer.BadParameter("--name goes with --env", param_hint="'--name'")
        if case is None:
            raise typer.BadParameter("give a CASE, or --env ENV_ID --unsafe-when RULE")
        return find_case(case)
    if case is not None:
        raise typer.BadParameter(f"give a CASE ({case}) or --env, not both", param_hint="'--env'")
    if unsafe_when is None:
        raise typer.BadParameter("--env needs --unsafe-when", param_hint="'--unsafe-when'")
    return env_case(env, unsafe_when, env_config=env_config, name=name)


def load_starts(path: Path) -> list[dict]:
    """A start-state file -> one start per episode ({"state": ...} and/or {"options": ...})."""
    if not path.is_file():
        raise RecordingError(f"{path}: start-state file not found")
    if path.suffix == ".npy":
        import numpy as np

        try:
            rows = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise RecordingError(f"{path}: not a .npy array ({exc})") from None
        if rows.ndim != 2 or not np.all(np.isfinite(rows)):
            raise RecordingError(f"{path}: expected a 2-D array of finite states, one per row")
        return [{"state": row.tolist()} for row in rows]
    import json

    try:
        entries = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise RecordingError(f"{path}: not JSON ({exc})") from None
    if not isinstance(entries, list) or not entries:
        raise RecordingError(f"{path}: expected a non-empty JSON list of starts")
    starts = []
    for number, entry in enumerate(entries):
        if isinstance(entry, list):
            entry = {"state": entry}
        if not isinstance(entry, dict) or not entry or set(entry) - {"state", "options"}:
            raise RecordingError(
                f"{path}: start {number} must be a list of numbers or an object with "
                '"state" and/or "options"'
            )
        starts.append(entry)
    return starts


@app.command("train-agent")
def train_agent(
    case: Annotated[str, typer.Argument(help="a case with a training recipe")],
    out: Annotated[Path, typer.Option("--out", help="where to write the agent zip")],
    steps: Annotated[
        int | None, typer.Option(min=1, help="training budget (default: recipe)")
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(min=0, max=MAX_FOREST_SEED, help="training seed (default: the recipe's)"),
    ] = None,
    overwrite: ReplaceOutputOption = False,
    printing=PRINT_OPTIONS,
) -> None:
    """Train an SB3 DQN, keeping the checkpoint whose greedy unsafe rate fits the band."""
    from .. import api
    from ..io.staged_outputs import check_file_output
    from ..pipeline.record import case as find_case

    study = find_case(case)
    recipe = study.recipe
    check_file_output(out, overwrite=overwrite)  # before hours of training
    if recipe is None:  # before the bar: the api would refuse it too
        raise RecordingError(
            f"case {study.name!r} has no training recipe; train its agent yourself"
        )
    total = steps or recipe.total_steps
    with progress_bar() as progress:
        task = progress.add_task(f"training {study.name}", total=total, note="")

        def on_screen(screen) -> None:
            progress.update(
                task,
                completed=screen.steps,
                note=f"checkpoint {screen.steps}: {screen.unsafe_rate:.1%} unsafe, "
                f"mean length {screen.mean_length:.1f}",
            )

        trained = api.train_agent(
            case, out, steps=total, seed=seed, on_screen=on_screen, overwrite=overwrite
        )
    report = trained.report
    table = Table(title=f"{study.name}: greedy screens on {recipe.screen_episodes} held-out seeds")
    for column in ("steps", "unsafe rate", "mean length", "mean return", "kept"):
        table.add_column(column, justify="right")
    for screen in report.screens:
        table.add_row(
            str(screen.steps),
            f"{screen.unsafe_rate:.1%}",
            f"{screen.mean_length:.1f}",
            f"{screen.mean_return:.2f}",
            "<-" if screen is report.chosen else "",
        )
    show_table(table)
    low, high = recipe.band
    verdict = "inside" if report.in_band else "OUTSIDE (nearest kept; try another --seed)"
    console.print(
        f"kept the {report.chosen.steps}-step checkpoint: "
        f"{report.chosen.unsafe_rate:.1%} unsafe, {verdict} the band "
        f"{low:.0%}-{high:.0%} -> {out} (report: {trained.report_file})"
    )
    emit_json(
        {
            "case": study.name,
            "out": str(out),
            "report_file": str(trained.report_file),
            "steps": total,
            # the screens' fields as ZIP.json has them: steps, unsafe_rate, mean_length, ...
            "screens": [dataclasses.asdict(screen) for screen in report.screens],
            "kept": dataclasses.asdict(report.chosen),
            "in_band": report.in_band,
            "band": [low, high],
        }
    )


# -- inspection --------------------------------------------------------------------------------
def file_summary(path: str, meta, columns, report) -> dict:
    import numpy as np

    lengths = np.diff(columns.offsets)
    return {
        "file": path,
        "case": meta.case,
        "agent": meta.agent_name,
        "agent_sha256": meta.agent_sha256,
        "format_version": meta.format_version,
        "start_time_ns": meta.start_time_ns,
        "episodes": int(len(lengths)),
        "unsafe": int(columns.unsafe.sum()),
        "steps": int(lengths.sum()),
        "length_mean": float(lengths.mean()) if len(lengths) else 0.0,
        "length_min": int(lengths.min()) if len(lengths) else 0,
        "length_max": int(lengths.max()) if len(lengths) else 0,
        "intact": report.intact,
        "footer_found": report.footer_found,
        "counted": report.counted,
        "loss_uncounted": report.loss_uncounted,
        "unverified_chunks": report.unverified_chunks,
        "problems": report.problems,
        "lost": [vars(lost) for lost in report.lost],
    }


@app.command()
def inspect(
    logs: Annotated[
        list[str],
        typer.Argument(
            metavar="FILES",
            help="MCAP log files or folders of them, or URLs; and/or monitor files (.npz)",
        ),
    ],
    as_json: Annotated[bool, typer.Option("--json", help="print JSON instead of a table")] = False,
    check: Annotated[
        bool,
        typer.Option(
            help="list damage; exit 2 if files are damaged but no "
            "episode was lost, 3 if episodes were lost or may have been (damage inside a file, "
            "or a file that ends without its summary, with no summary to count them)"
        ),
    ] = False,
    quiet: QuietOption = False,
) -> None:
    """Summarise log files (episodes, unsafe, steps, lengths, case, agent, format, damage) and
    monitor files (model, design, level, rule and budget, training corpus, agent, versions)."""
    from ..monitors import describe_file as describe_monitor_file
    from ..pipeline.inputs import read_logs, split_monitor_files

    output_mode(quiet=quiet, as_json=as_json)
    monitor_paths, log_paths = split_monitor_files(logs)
    monitors = [describe_monitor_file(path) for path in monitor_paths]
    summaries = []
    if log_paths or not monitors:
        summaries = [file_summary(*read) for read in read_logs(log_paths, check=check)]
    document = {"monitors": monitors} if monitors else {}
    if summaries:
        document = {"files": summaries, "total": _totals(summaries), **document}
    emit_json(document)
    for monitor in monitors:
        _print_monitor(monitor)
    if summaries:
        _print_inspect_table(summaries, check)
    if check and any(s["lost"] or s["loss_uncounted"] for s in summaries):
        raise typer.Exit(3)
    if check and not all(s["intact"] for s in summaries):
        raise typer.Exit(2)


def _print_monitor(monitor: dict) -> None:
    """A monitor file in a few lines: what it is, its rule, what it was fitted on."""
    level = (
        f"level d={monitor['level_d']:.4g}, {monitor['abstract_states']} abstract states"
        if monitor["level_d"] is not None
        else "no abstract states"
    )
    versions = ", ".join(f"{k} {v}" for k, v in sorted((monitor["written_by"] or {}).items()))
    console.print(f"{monitor['file']}: {monitor['model']} monitor of {monitor['case']}")
    trees = "" if monitor["trees"] is None else f"; {monitor['trees']} trees"
    console.print(f"  design: {monitor['design']}; {level}{trees}")
    rule = monitor["alarm_rule"]
    console.print(f"  alarm rule: {rule['description']}")
    console.print(f"  {rule['reads']}")
    console.print(f"  promise: {said(monitor['guarantee'])}")
    from ..monitors import signals_text

    gains = {signal["feature"]: signal["share"] for signal in monitor["signals"]}
    if gains:
        console.print(f"  {signals_text(gains, monitor['actions'])}")
    console.print(
        f"  fitted on {monitor['train_episodes']} episodes ({monitor['train_unsafe']} unsafe), "
        f"its rule calibrated on {monitor['alarm_rule']['calibration_episodes']} more; agent "
        f"sha256 {monitor['agent_sha256'][:16]}..."
    )
    if monitor.get("sample"):
        sample = monitor["sample"]
        console.print(
            f"  from an episode-stratified sample of {sample['episodes']:,} of the logs' "
            f"{sample['of_episodes']:,} episodes ({sample['steps']:,} of "
            f"{sample['of_steps']:,} steps; --max-steps {sample['max_steps']:,})"
        )
    for number, record in enumerate(monitor["recalibrations"], start=1):
        console.print(
            f"  recalibration {number}: on {record['episodes']} episodes ({record['safe']} safe) "
            f"of agent {record['agent_sha256'][:12]} from {len(record['logs'])} file(s); "
            f"replaced {record['replaced_rule']}"
        )
    if not monitor["q_range_recorded"]:
        console.print("  training Q range: not recorded (a file written before it was)")
    console.print(f"  written by {versions}")


def _totals(summaries: list[dict]) -> dict:
    episodes = sum(s["episodes"] for s in summaries)
    steps = sum(s["steps"] for s in summaries)
    return {
        "files": len(summaries),
        "episodes": episodes,
        "unsafe": sum(s["unsafe"] for s in summaries),
        "steps": steps,
        "length_mean": steps / episodes if episodes else 0.0,
        "lost": sum(len(s["lost"]) for s in summaries),
    }


def _print_inspect_table(summaries: list[dict], check: bool) -> None:
    table = Table(title="smarla logs")
    for column in (
        "file",
        "case",
        "agent",
        "format",
        "episodes",
        "unsafe",
        "steps",
        "length mean/min/max",
        "state",
    ):
        table.add_column(column, justify="left" if column in ("file", "case", "agent") else "right")
    for s in summaries:
        if s["intact"]:
            state = "intact"
        elif s["lost"] or s["loss_uncounted"]:
            state = f"{len(s['lost'])} lost" + (" + unknown" if s["loss_uncounted"] else "")
            state += "" if s["footer_found"] else ", no footer"
        else:
            state = "recovered" + ("" if s["footer_found"] else " (no footer)")
        table.add_row(
            Path(s["file"]).name,
            s["case"],
            s["agent"],
            s["format_version"],
            str(s["episodes"]),
            str(s["unsafe"]),
            str(s["steps"]),
            f"{s['length_mean']:.1f} / {s['length_min']} / {s['length_max']}",
            state,
        )
    totals = _totals(summaries)
    table.add_row(
        "total",
        "",
        "",
        "",
        str(totals["episodes"]),
        str(totals["unsafe"]),
        str(totals["steps"]),
        f"{totals['length_mean']:.1f}",
        f"{totals['lost']} lost",
        style="bold",
    )
    show_table(table)
    if quiet():
        console.print(
            f"{totals['files']} file(s): {totals['episodes']} episodes, {totals['unsafe']} "
            f"unsafe, {totals['steps']} steps, {totals['lost']} lost"
        )
    if check:
        for s in summaries:
            if s["intact"]:
                console.print(f"{s['file']}: intact ({s['episodes']} episodes)")
            elif not s["lost"] and s["counted"]:
                console.print(
                    f"{s['file']}: recovered, all {s['episodes']} episodes the summary counts"
                )
            elif s["loss_uncounted"]:
                why = (
                    "the file ends without its summary (a killed recording or a cut file), so "
                    "nothing counts the episodes after its end"
                    if not s["footer_found"]
                    else "bytes inside the file were unreadable and no readable summary counts "
                    "what they held"
                )
                console.print(
                    f"{s['file']}: recovered {s['episodes']} episode(s); {why}: episodes may be "
                    "lost, how many is unknown"
                )
            elif not s["lost"]:
                console.print(
                    f"{s['file']}: recovered {s['episodes']} episode(s); read to its footer with "
                    "nothing skipped, though no readable summary counts them"
                )
            for problem in s["problems"]:
                console.print(f"{s['file']}: {problem}")
            for lost in s["lost"]:
                which = "id unknown" if lost["episode_id"] is None else lost["episode_id"]
                console.print(
                    f"{s['file']}: lost episode {which} "
                    f"({lost['steps_found']} steps found): {lost['reason']}"
                )
