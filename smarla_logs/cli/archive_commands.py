"""Runs recorded elsewhere or long ago: annotate, export minari, import minari."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import LogPaths, app, console, fresh_output_folder, progress_bar

AgentSpec = Annotated[
    str, typer.Option("--agent", help="SB3 DQN zip, or package.module:function (obs -> Q-values)")
]
export_app = typer.Typer(no_args_is_help=True, help="Write logs in another format.")
import_app = typer.Typer(no_args_is_help=True, help="Logs from another format.")
app.add_typer(export_app, name="export")
app.add_typer(import_app, name="import")


@app.command()
def annotate(
    logs: LogPaths,
    agent: AgentSpec,
    out: Annotated[Path, typer.Option("--out", help="folder for the annotated logs")],
) -> None:
    """An agent's Q-values for every logged observation (batched, no env needed), as new logs
    beside the originals' metadata, with where they came from; the originals are untouched."""
    from .. import api

    out = fresh_output_folder(out)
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
            on_start=started,
            on_file=lambda one: progress.update(task[0], advance=1, note=Path(one.source).name),
        )
    finally:
        progress.stop()
    for one in done:
        lost = f" ({one.lost} incomplete episode(s) of the source left out)" if one.lost else ""
        console.print(
            f"{one.source} -> {one.written}: {one.episodes} episodes, {one.steps} steps{lost}"
        )


@export_app.command("minari")
def export_minari(
    logs: LogPaths,
    dataset_id: Annotated[
        str, typer.Option("--dataset-id", help="NAMESPACE/NAME-vN, created locally")
    ],
) -> None:
    """A Minari dataset of the logs' episodes (observations, actions, rewards, terminations,
    truncations; the Q-values and the safety label in the infos)."""
    from .. import api

    dataset = api.export_minari(logs, dataset_id)
    console.print(
        f"wrote Minari dataset {dataset_id}: {dataset.total_episodes} episodes, "
        f"{dataset.total_steps} steps (minari.load_dataset({dataset_id!r}))"
    )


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
) -> None:
    """Our logs from a local Minari dataset, ready for `smarla train`."""
    from .. import api

    out = fresh_output_folder(out)
    imported = api.import_minari(dataset_id, out, unsafe_when=unsafe_when, agent=agent)
    console.print(
        f"wrote {len(imported.files)} log(s) to {out}: {imported.episodes} episodes, "
        f"{imported.unsafe} unsafe; Q-values from {imported.q_from}"
    )
