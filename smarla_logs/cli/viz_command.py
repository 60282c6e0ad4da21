"""Rerun recordings of chosen episodes: viz."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import (
    LogPaths,
    app,
    console,
    emit_json,
    warn,
)
from .options import (
    OUTPUT_OPTIONS,
    PRINT_OPTIONS,
    FixedThresholdOption,
    MonitorFileArgument,
)


@app.command()
def viz(
    monitor_file: MonitorFileArgument,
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
            "viewer (headless) at the first alarm of the episode it opens on"
        ),
    ] = None,
    open_viewer: Annotated[
        bool,
        typer.Option(
            "--open",
            help="also open the recording in a Rerun viewer (on 127.0.0.1) with its time "
            "cursor at the first alarm of the episode it opens on",
        ),
    ] = False,
    web: Annotated[
        bool,
        typer.Option(
            "--web",
            help="also serve the recording in Rerun's web viewer on 127.0.0.1 and print its "
            "URL (a machine without a desktop: forward the two ports); Ctrl-C stops it",
        ),
    ] = False,
    output=OUTPUT_OPTIONS,
    printing=PRINT_OPTIONS,
) -> None:
    """A Rerun recording of the monitor on chosen episodes: the scene the recorder logged,
    risk (with its band where the model has one), decision lane; it opens on the first alarmed
    episode with the steps around its alarm selected (--open: the cursor at the alarm)."""
    from .. import api
    from ..pipeline.preflight import check_monitor_first, check_output_file

    overwrite, strict = output.overwrite, output.strict
    check_output_file(out, ".rrd")
    if screenshot is not None:
        check_output_file(screenshot, ".png", option="screenshot")
    check_monitor_first(monitor_file, logs, verb="viz")  # before any folder is made
    # The .rrd and --pictures themselves (there already, --overwrite) api.viz refuses first.
    with api.strict_reading(strict):
        shown = api.viz(
            monitor_file, logs, out, episodes, threshold=threshold, pictures=pictures,
            overwrite=overwrite,
        )  # fmt: skip
    for warning in shown.warnings:
        warn(warning)
    console.print(f"alarm rule: {shown.rule.describe()}")
    print_views(shown)
    if pictures is not None:
        console.print(f"pictures in {pictures}")
    document = shown.to_dict()
    if screenshot is not None:
        shown.screenshot(screenshot)
        console.print(f"screenshot: {screenshot}")
        document["screenshot"] = str(screenshot)
    console.print(f"wrote {out} (open with: rerun {out})")
    if open_viewer:
        opened = shown.open_viewer()
        console.print(
            f"opened in a Rerun viewer (pid {opened['pid']}, 127.0.0.1:{opened['port']}) at "
            f"episode {opened['episode_id']}, t={opened['t']}"
        )
        document["viewer"] = opened
    if web:
        _serve_web(shown, document)
        return
    emit_json(document)


def _serve_web(shown, document: dict) -> None:
    """Serves until Ctrl-C: the URL (and the step to go to) printed first, in JSON too."""
    import signal
    import time

    served = shown.serve_web()
    view, step = shown.landing
    document["web_viewer"] = {"url": served.url, "episode_id": view.episode_id, "t": step}
    console.print(f"web viewer on 127.0.0.1: open {served.url}")
    console.print(
        f"  episode {view.episode_id} is the first tab; its first alarm is at t={step} (the web "
        f"viewer opens at t=0: type {step} in the time field). From another machine: "
        f"{served.ssh_forward()}, then the same URL. Ctrl-C stops it."
    )
    emit_json(document)

    def terminated(*_) -> None:  # a kill (not Ctrl-C) stops the servers too
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        while served.process.poll() is None:
            time.sleep(0.5)
    except KeyboardInterrupt:
        console.print("stopped the web viewer")
    finally:
        served.close()
        signal.signal(signal.SIGTERM, previous)


def print_views(shown) -> None:
    """A line per episode drawn: its label and its first alarm (or "no alarm"), as its card
    in the recording and the report page say it."""
    from ..monitors import episode_alarm_text

    for view in shown.views:
        scene = "" if view.scene_frames else " (no scene in its log)"
        alarm = (
            "no alarm"
            if view.alarm is None
            else f"first alarm at {episode_alarm_text(view.alarm, view.length)}"
        )
        console.print(
            f"episode {view.episode_id} ({view.role}): {view.length} steps, "
            f"{'unsafe' if view.unsafe else 'safe'}, {alarm}{scene}"
        )
