"""PNG renders of the same scene data the .rrd holds (for docs, where no viewer can run)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..base.headless import pyplot
from ..io.atomic import save_with
from ..monitors import CRITERIA, AlarmRule
from .episodes import LANE_COLORS, EpisodeView
from .recording import value_range
from .scenes import Shape, shapes, view_of


def _draw(axis, shape: Shape) -> None:
    from matplotlib.patches import Rectangle

    for strip, color in zip(shape.strips, shape.strip_colors, strict=True):
        xs, ys = zip(*strip, strict=True)
        axis.plot(xs, ys, color=[c / 255 for c in color], linewidth=2)
    for center, half, heading, color, label in zip(
        shape.box_centers,
        shape.box_half_sizes,
        shape.box_headings,
        shape.box_colors,
        shape.box_labels,
        strict=True,
    ):
        axis.add_patch(
            Rectangle(
                (center[0] - half[0], center[1] - half[1]),
                2 * half[0],
                2 * half[1],
                angle=float(np.degrees(heading)),
                rotation_point="center",
                color=[c / 255 for c in color],
            )
        )
        if label:
            axis.annotate(
                label, (center[0], center[1] + half[1]), ha="center", va="bottom", fontsize=8
            )


def render_episode(
    path: Path,
    case: str,
    view: EpisodeView,
    step: int,
    *,
    rule: AlarmRule,
) -> None:
    """case: the title's name; the scene is the one the view carries (none: an empty panel)."""
    figure = episode_figure(case, view, step, rule=rule)
    figure.tight_layout()
    save_with(path, lambda temporary: figure.savefig(temporary, dpi=110))
    pyplot().close(figure)


def episode_figure(case: str, view: EpisodeView, step: int, *, rule: AlarmRule):
    """The picture's figure: the scene at `step` (equal axes) and the rule's statistic over
    the episode with its threshold, first alarm and decision lane."""
    plt = pyplot()
    figure, (scene, risk) = plt.subplots(
        1, 2, figsize=(11, 3.6), gridspec_kw={"width_ratios": [1.3, 1]}
    )
    _draw(scene, shapes(view.static_scene))
    shown = (view.statistic, float(view.score[step]))
    _draw(scene, shapes(view.frame(step), float(view.p[step]), shown))
    x0, x1, y0, y1 = view_of(view.static_scene)
    title = f"{case} scene at t={step}" if view.scene_frames else f"{case}: no scene in the log"
    scene.set(xlim=(x0, x1), ylim=(y0, y1), title=title, xlabel="x", ylabel="y")
    scene.set_aspect("equal", adjustable="box")  # a scene's units are the same on both axes
    t = np.arange(view.length)
    statistic = rule.statistic
    if view.has_band:  # the hybrid's Low and Up are P itself
        risk.fill_between(t, view.low, view.up, color="tab:orange", alpha=0.3, label="[Low, Up]")
    if statistic != "probability":
        risk.plot(t, view.p, color="tab:gray", linewidth=1, label="P(t)")
    risk.plot(t, view.score, color="tab:orange", linewidth=2, label=f"{statistic} (the rule's)")
    if np.isfinite(rule.threshold):
        risk.axhline(rule.threshold, color="black", linestyle="--", linewidth=1, label="threshold")
    if view.alarm is not None:
        risk.plot(
            [view.alarm],
            [view.score[view.alarm]],
            marker="X",
            markersize=10,
            color="tab:red",
            linestyle="none",
            label=f"first alarm (t={view.alarm})",
        )
    risk.axvline(step, color="tab:gray", linewidth=1)
    low, high = value_range(
        np.concatenate([view.score, view.p if statistic != "probability" else view.score]),
        rule.threshold,
        floor=(0.0, 1.0) if statistic in CRITERIA else None,
    )
    lane = view.lane(rule)
    for i, state in enumerate(lane):
        risk.axvspan(
            i - 0.5,
            i + 0.5,
            ymin=0,
            ymax=0.04,
            color=[c / 255 for c in LANE_COLORS[state]],
            linewidth=0,
        )
    label = "unsafe" if view.unsafe else "safe"
    risk.set(
        ylim=(low, high),
        xlabel="step t",
        ylabel=statistic if statistic not in CRITERIA else f"{statistic} (violation probability)",
        title=f"episode {view.episode_id} ({view.role}; {label}, {view.termination})",
    )
    risk.grid(alpha=0.3)
    risk.legend(loc="upper left", fontsize=7, framealpha=0.8)
    return figure
