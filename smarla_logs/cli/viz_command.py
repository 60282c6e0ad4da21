"""Rerun recordings of chosen episodes: viz."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from . import LogPaths, app, console, emit_json, fresh_output_folder, output_file, output_mode
from .options import FixedThresholdOption, JsonOption, QuietOption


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
    quiet: QuietOption = False,
    as_json: JsonOption = False,
) -> None:
    """A Rerun recording of the monitor on chosen episodes: the scene the recorder logged,
    risk (with its band where the model has one), decision lane; it opens at the first alarm's
    steps, and each alarm's viewer URL (its #when= fragment) goes to the alarm."""
    from .. import api

    output_mode(quiet=quiet, as_json=as_json)
    output_file(out)
    if pictures is not None:
        fresh_output_folder(pictures)
    if screenshot is not None:
        output_file(screenshot)
    shown = api.viz(monitor_file, logs, out, episodes, threshold, pictures)
    console.print(f"alarm rule: {shown.rule.describe()}")
    print_views(shown)
    if pictures is not None:
        console.print(f"pictures in {pictures}")
    document = shown.to_dict()
    if screenshot is not None:
        from ..viz.recording import TIMELINE
        from ..viz.screenshot import viewer_screenshot

        first = shown.views[0]
        step = first.length - 1 if first.alarm is None else first.alarm
        viewer_screenshot(out, screenshot, TIMELINE, step)
        console.print(f"screenshot: {screenshot}")
        document["screenshot"] = str(screenshot)
    console.print(f"wrote {out} (open with: rerun {out})")
    emit_json(document)


def print_views(shown) -> None:
    """A line per episode drawn: its label, its first alarm (or "no alarm") and the viewer URL
    that opens the recording at it."""
    for view in shown.views:
        scene = "" if view.scene_frames else " (no scene in its log)"
        alarm = "no alarm" if view.alarm is None else f"first alarm at t={view.alarm}"
        console.print(
            f"episode {view.episode_id} ({view.role}): {view.length} steps, "
            f"{'unsafe' if view.unsafe else 'safe'}, {alarm}{scene}"
        )
        url = shown.viewer_url(view)
        if url is not None:
            console.print(f"  at the alarm: {url}")
