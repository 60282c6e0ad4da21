"""Runs recorded elsewhere or long ago: annotate, export minari, import minari."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import (
    LogPaths,
    SmarlaTyper,
    app,
    console,
    emit_json,
    err_console,
    progress_bar,
)
from .options import PRINT_OPTIONS, OverwriteOption, TrustAgentOption

AgentSpec = Annotated[
    str, typer.Option("--agent", help="SB3 DQN zip, or package.module:function (obs -> Q-values)")
]
export_app = SmarlaTyper(no_args_is_help=True, help="Write logs in another format.")
import_app = SmarlaTyper(no_args_is_help=True, help="Logs from another format.")
app.add_typer(export_app, name="export")
app.add_typer(import_app, name="import")


@app.command()
def annotate(
    logs: LogPaths,
    agent: AgentSpec,
    out: Annotated[Path, typer.Option("--out", help="folder for the annotated logs")],
    overwrite: OverwriteOption = False,
    trust_agent: TrustAgentOption = False,
    printing=PRINT_OPTIONS,
) -> None:
    """An agent's Q-values for every logged observation (batched, no env needed), as new logs
    beside the originals' metadata, with where they came from; the originals are untouched.
    A damaged source exits as `inspect --check` would for it (2, or 3: episodes lost), its
    loss recorded in the new log's provenance."""
    from .. import api

    progress = progress_bar()
    task = []

    def started(files: int) -> None:  # every log fits the agent: the bar starts now
        progress.start()
        task.append(progress.add_task("annotating", total=files, note=""))

    try:
        done = api.annotate(
            logs,
            agent,
            out,
            overwrite=overwrite,
            trust_agent=trust_agent,
            on_start=started,
            on_file=lambda one: progress.update(task[0], advance=1, note=Path(one.source).name),
        )
    finally:
        progress.stop()
    for one in done:
        console.print(f"{one.source} -> {one.written}: {one.episodes} episodes, {one.steps} steps")
        if one.damage.exit_code:
            err_console.print(f"warning: {one.source}: {one.damage.describe()}", soft_wrap=True)
    emit_json(
        {
            "out": str(out),
            "files": [
                {
                    "source": str(one.source),
                    "written": str(one.written),
                    "episodes": one.episodes,
                    "steps": one.steps,
                    "lost": one.lost,
                    "damage": one.damage.describe() if one.damage.exit_code else None,
                }
                for one in done
            ],
        }
    )
    worst = max((one.damage.exit_code for one in done), default=0)
    if worst:
        raise typer.Exit(worst)


@export_app.command("minari")
def export_minari(
    logs: LogPaths,
    dataset_id: Annotated[
        str, typer.Option("--dataset-id", help="NAMESPACE/NAME-vN, created locally")
    ],
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="replace a local dataset of that id (whole)")
    ] = False,
    printing=PRINT_OPTIONS,
) -> None:
    """A Minari dataset of the logs' episodes (observations, actions, rewards, terminations,
    truncations; the Q-values and the safety label in the infos). Damaged logs exit as
    `inspect --check` would for them (2, or 3: episodes lost), their loss in the dataset's
    metadata."""
    from .. import api

    exported = api.export_minari(logs, dataset_id, overwrite=overwrite)
    dataset = exported.dataset
    console.print(
        f"wrote Minari dataset {dataset_id}: {dataset.total_episodes} episodes, "
        f"{dataset.total_steps} steps (minari.load_dataset({dataset_id!r}))"
    )
    emit_json(
        {
            "dataset_id": dataset_id,
            "episodes": int(dataset.total_episodes),
            "steps": int(dataset.total_steps),
            "damage": exported.damage.describe() if exported.damage.exit_code else None,
        }
    )
    if exported.damage.exit_code:
        err_console.print(f"warning: {exported.damage.describe()}", soft_wrap=True)
        raise typer.Exit(exported.damage.exit_code)


@import_app.command("minari")
def import_minari(
    dataset_id: Annotated[str, typer.Argument(help="a local Minari dataset id")],
    out: Annotated[Path, typer.Option("--out", help="folder for the logs")],
    unsafe_when: Annotated[
        str | None,
        typer.Option(
            help="the safety rule on the logged steps: terminated, info:KEY, or "
            "package.module:function (f(None, obs, terminated, truncated, info, t) -> bool); "
            "leave it out where the infos carry the label (an export's)"
        ),
    ] = None,
    agent: Annotated[
        str | None,
        typer.Option(help="the agent whose Q-values to log (default: the dataset's infos')"),
    ] = None,
    overwrite: OverwriteOption = False,
    trust_agent: TrustAgentOption = False,
    printing=PRINT_OPTIONS,
) -> None:
    """Our logs from a local Minari dataset, ready for `smarla train`."""
    from .. import api

    imported = api.import_minari(
        dataset_id,
        out,
        unsafe_when=unsafe_when,
        agent=agent,
        overwrite=overwrite,
        trust_agent=trust_agent,
    )
    console.print(
        f"wrote {len(imported.files)} log(s) to {out}: {imported.episodes} episodes, "
        f"{imported.unsafe} unsafe; Q-values from {imported.q_from}"
    )
    emit_json(
        {
            "out": str(out),
            "files": [str(file) for file in imported.files],
            "episodes": imported.episodes,
            "unsafe": imported.unsafe,
            "q_values_from": imported.q_from,
        }
    )
