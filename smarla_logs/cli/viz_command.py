"""Rerun recordings of chosen episodes: viz."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import LogPaths, app, console, fresh_output_folder, output_file
from .options import FixedThresholdOption


@app.command()
def viz(
    monitor_file: Annotated[Path, typer.Argument(metavar="MONITOR", help="monitor file")],
    logs: LogPaths,
    out: Annotated[Path, typer.Option("--out", help="the .rrd file to write")],
    episodes: Annotated[
        list[int] | None,
        typer.Option(
            "--episode", help="episode id(s); default: a safe, an unsafe and a false-positive one"
        ),
    ] = None,
    threshold: FixedThresholdOption = None,
    pictures: Annotated[
        Path | None,
        typer.Option(help="also render PNGs of each episode (scene at the first alarm) here"),
    ] = None,
    screenshot: Annotated[
        Path | None,
        typer.Option(
            help="also save a screenshot of the Rerun "
            "viewer (headless) at the first episode's first alarm"
        ),
    ] = None,
) -> None:
    """A Rerun recording of the monitor on chosen episodes: the scene the recorder logged,
    risk band, decision lane."""
    from .. import api

    output_file(out)
    if pictures is not None:
        fresh_output_folder(pictures)
    if screenshot is not None:
        output_file(screenshot)
    shown = api.viz(monitor_file, logs, out, episodes, threshold=threshold, pictures=pictures)
    rule = shown.rule
    console.print(f"alarm rule: {rule.describe()}")
    for view in shown.views:
        scene = "" if view.scene_frames else " (no scene in its log)"
        console.print(
            f"episode {view.episode_id} ({view.role}): {view.length} steps, "
            f"{'unsafe' if view.unsafe else 'safe'}, first alarm "
            f"{view.first_alarm[rule.statistic]}{scene}"
        )
    if pictures is not None:
        console.print(f"pictures in {pictures}")
    if screenshot is not None:
        first = shown.views[0]
        step = first.first_alarm[rule.statistic]
        api.viewer_screenshot(out, screenshot, first.length - 1 if step is None else step)
        console.print(f"screenshot: {screenshot}")
    console.print(f"wrote {out} (open with: rerun {out})")
