"""Rerun recordings of chosen episodes: viz."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import SmarlaError
from . import LogPaths, app, console, fresh_output_folder, output_file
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
    """A Rerun recording of the monitor on chosen episodes: scene, risk band, decision lane."""
    from ..calibration import AlarmRule
    from ..corpus import load_corpus
    from ..logformat.reader import read_vehicles
    from ..monitor import check_corpus_fits, load_monitor
    from ..replay import pick_examples
    from ..viz.episodes import episode_views
    from ..viz.recording import write_recording
    from ..viz.render import render_episode

    output_file(out)
    if pictures is not None:
        fresh_output_folder(pictures)
    if screenshot is not None:
        output_file(screenshot)
    monitor = load_monitor(monitor_file)
    rule = monitor.rule if threshold is None else AlarmRule.fixed(threshold)
    corpus = load_corpus(logs, allow_mixed_agents=True)
    check_corpus_fits(corpus, monitor.info.case, monitor.info.n_actions)
    if episodes:
        position = {int(e): i for i, e in enumerate(corpus.episode_id.tolist())}
        missing = [e for e in episodes if e not in position]
        if missing:
            raise SmarlaError(f"episode {missing[0]} is not in the given logs")
        indices = [position[e] for e in episodes]
        roles = ["chosen"] * len(indices)
        chosen = corpus.subset(indices)
    else:
        indices, roles = None, None
        chosen = corpus
    curves = monitor.risk_curves(chosen)
    if indices is None:
        indices, roles = pick_examples(chosen, curves, rule)
    else:
        indices = list(range(len(indices)))
    views = episode_views(chosen, curves, indices, roles, rule)
    vehicles = None
    if monitor.info.case == "highway":
        vehicles = {}
        for view in views:
            vehicles.update(read_vehicles(view.file, {view.episode_id}))
    out.parent.mkdir(parents=True, exist_ok=True)
    write_recording(out, monitor.info.case, views, rule, corpus, str(monitor_file), vehicles)
    console.print(f"alarm rule: {rule.describe()}")
    for view in views:
        console.print(
            f"episode {view.episode_id} ({view.role}): {view.length} steps, "
            f"{'unsafe' if view.unsafe else 'safe'}, first alarm "
            f"{view.first_alarm[rule.statistic]}"
        )
    if pictures is not None:
        pictures.mkdir(parents=True, exist_ok=True)
        for view in views:
            step = (
                view.first_alarm[rule.statistic]
                if view.first_alarm[rule.statistic] is not None
                else (view.length - 1)
            )
            render_episode(
                pictures / f"{monitor.info.case}-episode{view.episode_id}.png",
                monitor.info.case,
                view,
                step,
                rule,
                (vehicles or {}).get(view.episode_id),
            )
        console.print(f"pictures in {pictures}")
    if screenshot is not None:
        from ..viz.recording import TIMELINE
        from ..viz.screenshot import viewer_screenshot

        first = views[0]
        step = first.first_alarm[rule.statistic]
        viewer_screenshot(out, screenshot, TIMELINE, first.length - 1 if step is None else step)
        console.print(f"screenshot: {screenshot}")
    console.print(f"wrote {out} (open with: rerun {out})")
