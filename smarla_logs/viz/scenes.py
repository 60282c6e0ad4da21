"""A logged scene as drawable shapes (shared by Rerun logging and PNG renders).

The analyser draws whatever the recorder logged (logformat/scene.py) and adds only what it
knows: the monitored agent's boxes take the colour of the violation risk and its value.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..logformat.scene import SceneFrame, rgb_tuple

DEFAULT_VIEW = (-1.0, 1.0, -1.0, 1.0)


@dataclass
class Shape:
    """Boxes (centres, half sizes, headings) and line strips, with RGB colours and labels."""

    box_centers: list = field(default_factory=list)
    box_half_sizes: list = field(default_factory=list)
    box_headings: list = field(default_factory=list)
    box_colors: list = field(default_factory=list)
    box_labels: list = field(default_factory=list)
    strips: list = field(default_factory=list)
    strip_colors: list = field(default_factory=list)


def risk_color(p: float) -> tuple[int, int, int]:
    """Green at 0, amber at 0.5, red at 1."""
    p = float(np.clip(p, 0.0, 1.0))
    if p < 0.5:
        return (int(46 + (230 - 46) * 2 * p), 160, int(67 - 47 * 2 * p))
    return (int(230 - 16 * (2 * p - 1)), int(160 - 121 * (2 * p - 1)), int(20 + 20 * (2 * p - 1)))


def shapes(
    frame: SceneFrame | None, p: float | None = None, shown: tuple[str, float] | None = None
) -> Shape:
    """The frame's shapes; with p, agent boxes are coloured by the risk and labelled with it,
    or with `shown` (the rule's statistic and its value, what decides the alarm)."""
    shape = Shape()
    if frame is None:
        return shape
    for box in frame.boxes:
        shape.box_centers.append((box.x, box.y))
        shape.box_half_sizes.append((box.width / 2, box.height / 2))
        shape.box_headings.append(box.heading)
        if box.agent and p is not None:
            shape.box_colors.append(risk_color(p))
            name, value = shown if shown is not None else ("P", p)
            shape.box_labels.append(f"{box.label} {name}={value:.2f}".strip())
        else:
            shape.box_colors.append(rgb_tuple(box.color))
            shape.box_labels.append(box.label)
    for line in frame.lines:
        shape.strips.append(list(line.points))
        shape.strip_colors.append(rgb_tuple(line.color))
    return shape


def heading_ticks(shape: Shape) -> tuple[list, list]:
    """A short line from each turned box's centre along its heading (Rerun's 2D boxes are
    axis-aligned): origins and vectors."""
    origins, vectors = [], []
    for center, half, heading in zip(
        shape.box_centers, shape.box_half_sizes, shape.box_headings, strict=True
    ):
        if abs(heading) > 1e-3:
            origins.append(center)
            vectors.append((half[0] * np.cos(heading), half[0] * np.sin(heading)))
    return origins, vectors


def view_of(static: SceneFrame | None) -> tuple[float, float, float, float]:
    return static.view if static is not None and static.view is not None else DEFAULT_VIEW
