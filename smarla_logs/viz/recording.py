"""Writes the .rrd: per episode a timeline (states, Q-values, P with its band, threshold, decision
lane, first alarms) and the case's scene, plus a blueprint that opens ready to read.

Entity layout, one subtree per episode (`/episode_<id>/...`), all on the sequence timeline "t":
  scene/static, scene/dynamic    2D scene, as the recorder logged it (none if it logged none)
  risk/p, risk/low, risk/up, risk/threshold     Scalars (low/up only where they differ from P)
  rule/<statistic>, rule/threshold  Scalars of a rule on a Q statistic (the hybrid may choose one)
  state/<field>, q/<action>      Scalars; a large grouped state as state/<first group>/<field>
                                 and state/others/<group>/<field> (state_groups.py)
  decision                       StateChange lane: safe / warning / alarm; ends with its episode
  alarms                         TextLog at each criterion's first alarm
  info                           static TextDocument (label, termination, file, first alarms)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..corpus import Corpus
from ..io.atomic import atomic_write
from ..monitors import CRITERIA, AlarmRule, episode_alarm_text, reads_text, threshold_text
from .episodes import LANE_COLORS, EpisodeView
from .scenes import Shape, heading_ticks, shapes, view_of
from .state_groups import first_group, state_paths

TIMELINE = "t"
APPLICATION_ID = "smarla-logs"


def entity(view: EpisodeView) -> str:
    return f"episode_{view.episode_id}"


def _series(
    rec: rr.RecordingStream,
    path: str,
    t: np.ndarray,
    values: np.ndarray,
    *,
    name: str,
    color: tuple[int, int, int] | None = None,
) -> None:
    rec.log(path, rr.SeriesLines(names=name, colors=color), static=True)
    rec.send_columns(
        path,
        indexes=[rr.TimeColumn(TIMELINE, sequence=t)],
        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
    )


def _flip(points):
    """Rerun's 2D views point y down; our scenes point it up."""
    return [(x, -y) for x, y in points]


def _log_shape(rec: rr.RecordingStream, path: str, shape: Shape, static: bool = False) -> None:
    if shape.box_centers:
        rec.log(
            f"{path}/boxes",
            rr.Boxes2D(
                centers=_flip(shape.box_centers),
                half_sizes=shape.box_half_sizes,
                colors=shape.box_colors,
                labels=shape.box_labels,
            ),
            static=static,
        )
        origins, vectors = heading_ticks(shape)
        if origins:
            rec.log(
                f"{path}/headings",
                rr.Arrows2D(origins=_flip(origins), vectors=[(x, -y) for x, y in vectors]),
                static=static,
            )
    if shape.strips:
        rec.log(
            f"{path}/lines",
            rr.LineStrips2D(
                [_flip(s) for s in shape.strips],
                colors=shape.strip_colors,
                radii=0.02 if path.endswith("static") else 0.04,
            ),
            static=static,
        )


def log_episode(
    rec: rr.RecordingStream,
    view: EpisodeView,
    rule: AlarmRule,
    state_fields: list[str],
    *,
    action_names: list[str],
    statistic_meaning: str = "",
) -> None:
    root = entity(view)
    t = np.arange(view.length)
    _series(rec, f"{root}/risk/p", t, view.p, name="P(t)", color=(230, 120, 20))
    if view.has_band:  # the hybrid's Low and Up are P itself: no band to draw
        _series(rec, f"{root}/risk/low", t, view.low, name="Low(t)", color=(120, 160, 220))
        _series(rec, f"{root}/risk/up", t, view.up, name="Up(t)", color=(214, 39, 40))
    # The threshold goes beside what the rule reads: P's plot, or the rule's own statistic.
    plot = "risk" if rule.statistic in CRITERIA else "rule"
    if plot == "rule":
        _series(
            rec,
            f"{root}/rule/{rule.statistic}",
            t,
            view.score,
            name=rule.statistic,
            color=(20, 120, 60),
        )
    if np.isfinite(rule.threshold):  # a rule that never alarms has no line to draw
        line = np.full(view.length, rule.threshold)
        name = f"threshold {threshold_text(rule.threshold)}"  # as every surface rounds it
        _series(rec, f"{root}/{plot}/threshold", t, line, name=name, color=(90, 90, 90))
    for i, (name, path) in enumerate(zip(state_fields, state_paths(state_fields), strict=True)):
        _series(rec, f"{root}/state/{path}", t, view.states[:, i], name=name)
    for i, name in enumerate(action_names):
        _series(rec, f"{root}/q/{name}", t, view.q_values[:, i], name=f"Q({name})")
    rec.log(
        f"{root}/decision",
        rr.StateConfiguration(values=list(LANE_COLORS), colors=list(LANE_COLORS.values())),
        static=True,
    )
    lane = view.lane(rule)
    for step, state in enumerate(lane):
        if step == 0 or state != lane[step - 1]:
            rec.set_time(TIMELINE, sequence=step)
            rec.log(f"{root}/decision", rr.StateChange(state=state))
    # An empty state ends the lane where the episode ends (the timeline runs on to the longest
    # episode's end).
    rec.set_time(TIMELINE, sequence=view.length)
    rec.log(f"{root}/decision", rr.StateChange(state=""))
    for criterion, step in view.first_alarm.items():
        if step is not None:
            rec.set_time(TIMELINE, sequence=step)
            rec.log(
                f"{root}/alarms",
                rr.TextLog(f"first alarm ({criterion} criterion)", level=rr.TextLogLevel.WARN),
            )
    rec.log(
        f"{root}/info",
        rr.TextDocument(
            episode_card(view, rule, statistic_meaning), media_type=rr.MediaType.MARKDOWN
        ),
        static=True,
    )
    if view.static_scene is not None:
        _log_shape(rec, f"{root}/scene/static", shapes(view.static_scene), static=True)
    for step in range(min(view.length, len(view.scene_frames))):
        rec.set_time(TIMELINE, sequence=step)
        shown = (view.statistic, float(view.score[step]))
        drawn = shapes(view.frame(step), float(view.p[step]), shown)
        _log_shape(rec, f"{root}/scene/dynamic", drawn)


def _step(step: int | None) -> str:
    return "no alarm" if step is None else f"t={step}"


def _alarm(view: EpisodeView) -> str:
    """The rule's first alarm with its timing: steps before the end, share of the episode."""
    if view.alarm is None:
        return "no alarm"
    text = episode_alarm_text(view.alarm, view.length)
    return text + (", decided from the start state" if view.alarm == 0 else "")


def episode_card(view: EpisodeView, rule: AlarmRule, statistic_meaning: str = "") -> str:
    """The episode panel: label, the rule's first alarm (then, for a band, SMARLA's other
    criteria at its threshold), what the rule reads, unseen abstract states where the monitor
    has them, the log."""
    label = "UNSAFE" if view.unsafe else "safe"
    lines = [
        f"### Episode {view.episode_id} ({view.role})",
        "",
        f"- label: **{label}** ({view.termination}), {view.length} steps",
        f"- first alarm of the rule ({rule.describe()}): {_alarm(view)}",
    ]
    if statistic_meaning:
        lines.append(f"- {reads_text(f'`{rule.statistic}`', statistic_meaning)}")
    others = [(c, s) for c, s in view.first_alarm.items() if c != view.statistic]
    if others:
        at = ", ".join(f"{c}: {_step(s)}" for c, s in others)
        lines.append(f"- the other criteria at its threshold: {at}")
    if view.abstract_states:
        lines.append(f"- unseen abstract states: {int(view.unseen[-1])}")
    lines.append(f"- log: `{view.file}`")
    return "\n".join(lines)


def value_range(values: np.ndarray, threshold: float, floor: tuple[float, float] | None = None):
    """A y range that shows the curve and the threshold with a margin (never at an edge);
    `floor`: a range it covers at least (a probability's [0, 1])."""
    finite = np.asarray(values, dtype=float)[np.isfinite(values)]
    points = [*finite.tolist(), *([threshold] if np.isfinite(threshold) else [])]
    low, high = (min(points), max(points)) if points else (0.0, 1.0)
    if floor is not None:
        low, high = min(low, floor[0]), max(high, floor[1])
    margin = 0.08 * ((high - low) or 1.0)
    return float(low - margin), float(high + margin)


LEGEND = rrb.PlotLegend(corner="LeftTop")  # a risk starts low: its top-left corner is free


def alarm_window(view: EpisodeView) -> tuple[int, int] | None:
    """The steps around the rule's first alarm the time panel selects (None: no alarm)."""
    if view.alarm is None:
        return None
    margin = max(3, view.length // 10)
    return max(0, view.alarm - margin), min(view.length - 1, view.alarm + margin)


def landing_view(views: list[EpisodeView]) -> int:
    """The tab a user lands on: the first episode with an alarm (a caught unsafe one first)."""
    alarmed = [i for i, v in enumerate(views) if v.alarm is not None]
    unsafe = [i for i in alarmed if views[i].unsafe]
    return (unsafe or alarmed or [0])[0]


def blueprint(
    views: list[EpisodeView],
    state_fields: list[str] | None = None,
    rule: AlarmRule | None = None,
) -> rrb.Blueprint:
    paths = state_paths(list(state_fields or []))
    grouped = first_group(paths)
    tabs = []
    for view in views:
        root = entity(view)
        x0, x1, y0, y1 = view_of(view.static_scene)
        bounds = rrb.VisualBounds2D(x_range=(x0, x1), y_range=(-y1, -y0))  # y flipped: _flip
        # A rule on a Q statistic (the hybrid may choose one) gets its own plot.
        own = [] if view.statistic in CRITERIA else [view.statistic]
        threshold = rule.threshold if rule is not None else float("nan")
        rule_view = [
            rrb.TimeSeriesView(
                origin=f"/{root}/rule",
                name=f"{c}, the rule's statistic (y), by step t, with its threshold",
                axis_y=rrb.ScalarAxis(range=value_range(view.score, threshold)),
                plot_legend=LEGEND,
            )
            for c in own
        ]
        if grouped is None:
            state_view = rrb.TimeSeriesView(
                origin=f"/{root}/state", name="state (y), by step t", plot_legend=LEGEND
            )
        else:  # the first group alone; the others stay folded in their subtree
            state_view = rrb.TimeSeriesView(
                origin=f"/{root}/state/{grouped}",
                name=f"state: {grouped} (others: state/others) (y), by step t",
                plot_legend=LEGEND,
            )
        tabs.append(
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.Spatial2DView(origin=f"/{root}/scene", name="scene", visual_bounds=bounds),
                    rrb.StateTimelineView(origin=f"/{root}/decision", name="decision lane"),
                    rrb.TextDocumentView(origin=f"/{root}/info", name="episode"),
                    row_shares=[3, 1, 2],
                ),
                rrb.Vertical(
                    rrb.TimeSeriesView(
                        origin=f"/{root}/risk",
                        name="violation probability P(t)"
                        + (" with its band [Low, Up]" if view.has_band else "")
                        + " (y), by step t"
                        + (", with the rule's threshold" if not own else ""),
                        axis_y=rrb.ScalarAxis(
                            range=value_range(
                                view.score if not own else view.p,
                                threshold if not own else float("nan"),
                                floor=(0.0, 1.0),
                            )
                        ),
                        plot_legend=LEGEND,
                    ),
                    *rule_view,
                    state_view,
                    rrb.TimeSeriesView(
                        origin=f"/{root}/q",
                        name="Q-values by action (y), by step t",
                        plot_legend=LEGEND,
                    ),
                    row_shares=[2, *[1] * len(rule_view), 1, 1],
                ),
                column_shares=[1, 1],
                name=f"{view.role}: episode {view.episode_id}",
            )
        )
    # The time cursor cannot be placed from a file (measured, viewer.py says how): the time
    # panel selects the steps around the landing episode's first alarm, and the viewers this
    # tool starts (`viz --open`, `viz --web`) move the cursor there.
    landing = landing_view(views) if views else 0
    window = alarm_window(views[landing]) if views else None
    selection = None if window is None else rr.encodings.AbsoluteTimeRange(*window)
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=landing if tabs else None),
        rrb.TimePanel(timeline=TIMELINE, play_state="paused", time_selection=selection),
        collapse_panels=True,
    )


def recording_id(case: str) -> str:
    return f"{case}-viz"


def write_recording(
    path: Path,
    case: str,
    views: list[EpisodeView],
    rule: AlarmRule,
    *,
    corpus: Corpus,
    monitor_file: str,
    statistic_meaning: str = "",
) -> None:
    """case: the name the recording is titled with. Scenes come with the views;
    statistic_meaning: what the rule's statistic is, in one sentence (each episode's card)."""
    # Built in memory, then written atomically by this process: a full disk or a read-only
    # folder is one line naming `path` (rerun's own file writer thread died with an exit 70),
    # and a failed run leaves the previous .rrd, not a truncated one.
    data = _recording_bytes(
        case,
        views,
        rule,
        corpus=corpus,
        monitor_file=monitor_file,
        statistic_meaning=statistic_meaning,
    )
    atomic_write(Path(path), lambda stream: stream.write(data))


def _recording_bytes(case, views, rule, *, corpus, monitor_file, statistic_meaning) -> bytes:
    meta = corpus.metadata[0]
    rec = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=recording_id(case))
    memory = rec.memory_recording()
    rec.send_recording_name(f"SMARLA {case}: {', '.join(v.role for v in views)}")
    rec.send_property(
        "smarla",
        rr.AnyValues(
            monitor_file=str(monitor_file),
            log_files=sorted(set(v.file for v in views)),
            rerun_sdk_version=rr.__version__,
            case=case,
            alarm_rule=rule.describe(),
            episodes=[v.episode_id for v in views],
        ),
    )
    rec.send_blueprint(blueprint(views, list(meta.state_fields), rule))
    for view in views:
        log_episode(
            rec,
            view,
            rule,
            list(meta.state_fields),
            action_names=list(meta.action_names),
            statistic_meaning=statistic_meaning,
        )
    rec.flush()
    data = memory.drain_as_bytes()
    rec.disconnect()
    return data
