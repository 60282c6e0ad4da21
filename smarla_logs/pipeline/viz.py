"""viz: a Rerun recording of chosen episodes (scene, risk band, decision lane), PNGs of them,
the real viewer on it (screenshot, open_viewer, serve_web)."""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..base.errors import CorpusError
from ..base.names import file_name
from ..base.words import Named, Worded
from ..monitors import AlarmRule, Monitor, check_corpus_fits
from .inputs import Logs, as_corpus, input_paths, monitor_for


@dataclass
class VizResult:
    rrd: Path
    rule: AlarmRule
    views: list  # viz.episodes.EpisodeView, one per episode drawn
    pictures: list[Path] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # its logs' damage, a line a file

    @property
    def landing(self):
        """The episode the recording opens on (the first alarmed one, a caught unsafe first)
        and the step shown of it: its first alarm, else its last step."""
        from ..viz.recording import landing_view

        view = self.views[landing_view(self.views)]
        return view, (view.length - 1 if view.alarm is None else view.alarm)

    def screenshot(self, png: str | Path) -> Path:
        """A PNG of the real viewer (headless, on 127.0.0.1) on the landing episode's step;
        SmarlaError in one line where no graphics stack lets it paint."""
        from ..viz.recording import TIMELINE
        from ..viz.screenshot import viewer_screenshot
        from .preflight import check_output_file

        check_output_file(png, ".png", option="screenshot", api_name="png")
        _, step = self.landing
        viewer_screenshot(self.rrd, Path(png), TIMELINE, step)
        return Path(png)

    def open_viewer(self) -> dict:
        """A Rerun viewer started on 127.0.0.1 with the recording open and its time cursor
        at the landing episode's step, left running: {pid, port, episode_id, t}."""
        from ..viz.recording import TIMELINE
        from ..viz.viewer import open_at

        view, step = self.landing
        process, port = open_at(self.rrd, TIMELINE, step)
        return {"pid": process.pid, "port": port, "episode_id": view.episode_id, "t": step}

    def serve_web(self):
        """Rerun's web viewer and the recording served on 127.0.0.1, for a machine without a
        desktop (viz.web.WebViewer: its url; close() stops both servers)."""
        from ..viz.web import serve_web

        return serve_web(self.rrd)

    def to_dict(self) -> dict:
        return {
            "recording": str(self.rrd),
            "alarm_rule": self.rule.describe(),
            "warnings": list(self.warnings),
            "episodes": [
                {
                    "episode_id": view.episode_id,
                    "role": view.role,
                    "unsafe": view.unsafe,
                    "steps": view.length,
                    "first_alarm": view.alarm,
                    "scene": bool(view.scene_frames),
                }
                for view in self.views
            ],
            "pictures": [str(path) for path in self.pictures],
        }


def viz(
    monitor: Monitor | str | Path,
    logs: Logs,
    out: str | Path,
    episodes: Sequence[int] | None = None,
    *,
    threshold: float | None = None,
    pictures: str | Path | None = None,
    overwrite: bool = False,
    monitor_file: str | Path | None = None,
) -> VizResult:
    """A Rerun recording of chosen episodes (default: a safe, an unsafe and a false-positive
    one): the scene the recorder logged (none if it logged none), risk band, decision lane.
    With `pictures`, a PNG of each at its first alarm, in a folder of their own. An .rrd or a
    pictures folder there already is refused unless overwrite (then replaced whole; a folder
    holding what smarla did not write even so).
    monitor_file: the monitor's path the recording names (default: `monitor`, a path)."""
    from ..io.staged_outputs import check_file_output, check_output_folder, output_folder
    from ..scoring import pick_examples
    from ..viz.episodes import attach_scenes, episode_views
    from ..viz.render import render_episode
    from .preflight import check_output_file

    check_output_file(out, ".rrd")
    check_file_output(out, overwrite=overwrite)
    inputs = input_paths(logs, monitor)
    if pictures is not None:
        check_output_folder(pictures, overwrite=overwrite, option="pictures", inputs=inputs)
    if monitor_file is None:
        monitor_file = str(monitor) if isinstance(monitor, str | Path) else "(in memory)"
    monitor = monitor_for(monitor, logs, "viz")
    rule = monitor.rule if threshold is None else AlarmRule.fixed(threshold)
    corpus = as_corpus(logs, allow_mixed_agents=True)
    check_corpus_fits(corpus, monitor.info.case, monitor.info.n_actions)
    if pictures is not None:  # the case names the pictures: refused before anything is written
        naming = Worded(f"{monitor_file}: its case, naming the ", Named("pictures"))
        stem = file_name(monitor.info.case, naming)
    if episodes:
        position = {int(e): i for i, e in enumerate(corpus.episode_id.tolist())}
        missing = [e for e in episodes if e not in position]
        if missing:
            raise CorpusError(f"episode {missing[0]} is not in the given logs")
        chosen = corpus.subset([position[e] for e in episodes])
        curves = monitor.risk_curves(chosen)
        indices, roles = list(range(len(episodes))), ["chosen"] * len(episodes)
    else:
        chosen = corpus
        curves = monitor.risk_curves(chosen)
        indices, roles = pick_examples(chosen, curves, rule)
    views = episode_views(
        chosen, curves, indices, roles, rule=rule, abstract_states=monitor.n_states > 0
    )
    attach_scenes(views, chosen)
    written = []
    pictures_folder = contextlib.nullcontext(None)
    if pictures is not None:
        pictures_folder = output_folder(pictures, verb="viz", overwrite=overwrite,
                                        option="pictures", inputs=inputs)  # fmt: skip
    # The pictures staged first, the recording written, then the pictures moved in: a
    # failure of either leaves neither.
    with pictures_folder as output:
        if output is not None:
            for view in views:
                step = view.length - 1 if view.alarm is None else view.alarm
                path = output.folder / f"{stem}-episode{view.episode_id}.png"
                render_episode(path, monitor.info.case, view, step, rule=rule)
                written.append(output.shown(path))
        _write_recording(
            out, monitor, views, rule, overwrite=overwrite, corpus=corpus,
            monitor_file=str(monitor_file),
        )  # fmt: skip
    return VizResult(Path(out), rule, views, written, corpus.damage_warnings())


def _write_recording(out, monitor, views, rule, *, overwrite, corpus, monitor_file) -> None:
    from ..io.staged_outputs import output_file
    from ..viz.recording import write_recording

    with output_file(out, overwrite=overwrite) as temporary:
        write_recording(
            temporary,
            monitor.info.case,
            views,
            rule,
            corpus=corpus,
            monitor_file=monitor_file,
            statistic_meaning=monitor.statistic_description(rule.statistic),
        )
