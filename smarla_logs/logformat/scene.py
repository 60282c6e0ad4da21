"""Scenes in a log: boxes and line strips a recorder draws for each step, read back by viewers.

The analyser knows no case: whatever a case wants to be seen (a pendulum, a robot arm, the
traffic around a car) it writes as shapes, static ones once per file and moving ones
per step, and `smarla viz` draws them. Coordinates are the case's own, y pointing up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..base.errors import LogFormatError


def rgb(red: int, green: int, blue: int) -> int:
    return (int(red) << 16) | (int(green) << 8) | int(blue)


def rgb_tuple(color: int) -> tuple[int, int, int]:
    return ((color >> 16) & 255, (color >> 8) & 255, color & 255)


@dataclass
class Box:
    x: float
    y: float
    width: float
    height: float
    heading: float = 0.0  # radians, counter-clockwise
    color: int = rgb(150, 150, 170)
    label: str = ""
    agent: bool = False  # the monitored agent: viewers colour it by the violation risk


@dataclass
class Line:
    points: list[tuple[float, float]]
    color: int = rgb(120, 120, 120)


@dataclass
class SceneFrame:
    """One step's shapes (or, for the static frame, what never moves plus the view)."""

    boxes: list[Box] = field(default_factory=list)
    lines: list[Line] = field(default_factory=list)
    view: tuple[float, float, float, float] | None = None  # x_min, x_max, y_min, y_max
    equal_aspect: bool = False

    def to_message(self, episode_id: int = 0, t: int = 0):
        from .schema import Scene

        points = [p for line in self.lines for p in line.points]
        return Scene(
            episode_id=episode_id,
            t=t,
            box_x=[b.x for b in self.boxes],
            box_y=[b.y for b in self.boxes],
            box_width=[b.width for b in self.boxes],
            box_height=[b.height for b in self.boxes],
            box_heading=[b.heading for b in self.boxes],
            box_color=[b.color for b in self.boxes],
            box_label=[b.label for b in self.boxes],
            box_agent=[b.agent for b in self.boxes],
            line_x=[p[0] for p in points],
            line_y=[p[1] for p in points],
            line_points=[len(line.points) for line in self.lines],
            line_color=[line.color for line in self.lines],
            view=list(self.view) if self.view is not None else [],
            equal_aspect=self.equal_aspect,
        )

    @classmethod
    def from_message(cls, message, source: str) -> SceneFrame:
        _check_columns(message, source)
        if len(message.view) not in (0, 4):
            raise LogFormatError(f"{source}: a scene view needs 4 numbers")
        frame = _frames_of(message, [len(message.box_x)], [len(message.line_points)])[0]
        frame.view = tuple(message.view) if len(message.view) == 4 else None
        frame.equal_aspect = bool(message.equal_aspect)
        return frame


class EpisodeScene:
    """An episode's frames gathered straight into the columns of one Scene message (one
    protobuf build and one MCAP message per episode instead of per step). `add` runs on every
    recorded step: plain appends, no per-field getattr (that alone cost ~5 us a step)."""

    def __init__(self) -> None:
        self.steps: list[int] = []
        self.frame_boxes: list[int] = []
        self.frame_lines: list[int] = []
        self.box_x: list[float] = []
        self.box_y: list[float] = []
        self.box_width: list[float] = []
        self.box_height: list[float] = []
        self.box_heading: list[float] = []
        self.box_color: list[int] = []
        self.box_label: list[str] = []
        self.box_agent: list[bool] = []
        self.line_x: list[float] = []
        self.line_y: list[float] = []
        self.line_points: list[int] = []
        self.line_color: list[int] = []

    def __len__(self) -> int:
        return len(self.steps)

    def add(self, t: int, frame: SceneFrame) -> None:
        boxes, lines = frame.boxes, frame.lines
        self.steps.append(t)
        self.frame_boxes.append(len(boxes))
        self.frame_lines.append(len(lines))
        for box in boxes:
            self.box_x.append(box.x)
            self.box_y.append(box.y)
            self.box_width.append(box.width)
            self.box_height.append(box.height)
            self.box_heading.append(box.heading)
            self.box_color.append(box.color)
            self.box_label.append(box.label)
            self.box_agent.append(box.agent)
        for line in lines:
            points = line.points
            self.line_points.append(len(points))
            self.line_color.append(line.color)
            for x, y in points:
                self.line_x.append(x)
                self.line_y.append(y)

    def add_frames(self, steps: list[int], frames: SceneFrame) -> None:
        """Many frames with the same shapes at once: `frames` is one frame whose numbers
        (and labels, colours) may each be a scalar or an array with one value per step, as a
        case's scene_of_states returns for an episode. Whole columns at a time: no per-step
        Python."""
        n = len(steps)
        if not n:
            return

        def per_step(value, what: str) -> np.ndarray:
            try:
                return np.broadcast_to(np.asarray(value), (n,))
            except ValueError:
                shape = np.shape(value)
                raise ValueError(
                    f"scene_of_states: {what} has shape {shape}, not one value "
                    f"per step ({n},) or a scalar"
                ) from None

        def frame_major(columns: list[np.ndarray]) -> list:
            return np.stack(columns, axis=1).ravel().tolist() if columns else []

        boxes, lines = frames.boxes, frames.lines
        self.steps.extend(int(t) for t in steps)
        self.frame_boxes.extend([len(boxes)] * n)
        self.frame_lines.extend([len(lines)] * n)
        for name in ("x", "y", "width", "height", "heading", "color", "label", "agent"):
            column = [
                per_step(getattr(box, name), f"box {i}'s {name}") for i, box in enumerate(boxes)
            ]
            getattr(self, f"box_{name}").extend(frame_major(column))
        self.line_points.extend([len(line.points) for line in lines] * n)
        self.line_color.extend(
            frame_major([per_step(line.color, f"line {i}'s color") for i, line in enumerate(lines)])
        )
        for axis, target in ((0, self.line_x), (1, self.line_y)):
            target.extend(
                frame_major(
                    [
                        per_step(point[axis], f"line {i}'s point {j}")
                        for i, line in enumerate(lines)
                        for j, point in enumerate(line.points)
                    ]
                )
            )

    def message(self, episode_id: int):
        from .schema import Scene

        return Scene(
            episode_id=episode_id,
            t=self.steps[0] if self.steps else 0,
            box_x=self.box_x,
            box_y=self.box_y,
            box_width=self.box_width,
            box_height=self.box_height,
            box_heading=self.box_heading,
            box_color=self.box_color,
            box_label=self.box_label,
            box_agent=self.box_agent,
            line_x=self.line_x,
            line_y=self.line_y,
            line_points=self.line_points,
            line_color=self.line_color,
            frame_t=self.steps,
            frame_boxes=self.frame_boxes,
            frame_lines=self.frame_lines,
        )


def frames_of_states(scene_of_states, states: np.ndarray) -> list[SceneFrame]:
    """An episode's frames from its logged states by a case's `scene_of_states`, as the writer
    would log them."""
    scene = EpisodeScene()
    scene.add_frames(list(range(len(states))), scene_of_states(np.asarray(states)))
    return frames_from_message(scene.message(0), "scene_of_states")


def frames_from_message(message, source: str) -> list[SceneFrame]:
    """The frames of an episode message (/smarla/scene/frames), in step order."""
    _check_columns(message, source)
    counts = (message.frame_t, message.frame_boxes, message.frame_lines)
    if len({len(column) for column in counts}) != 1:
        raise LogFormatError(f"{source}: a scene message's frame columns differ in length")
    if sum(message.frame_boxes) != len(message.box_x) or sum(message.frame_lines) != len(
        message.line_points
    ):
        raise LogFormatError(f"{source}: a scene message's frames do not add up to its shapes")
    return _frames_of(message, message.frame_boxes, message.frame_lines)


def _box_columns(message) -> tuple:
    """The box columns in Box's field order."""
    return (
        message.box_x,
        message.box_y,
        message.box_width,
        message.box_height,
        message.box_heading,
        message.box_color,
        message.box_label,
        message.box_agent,
    )


def _check_columns(message, source: str) -> None:
    if len({len(column) for column in _box_columns(message)}) != 1:
        raise LogFormatError(f"{source}: a scene message's box columns differ in length")
    if sum(message.line_points) != len(message.line_x) or len(message.line_x) != len(
        message.line_y
    ):
        raise LogFormatError(f"{source}: a scene message's line points do not add up")
    if len(message.line_color) != len(message.line_points):
        raise LogFormatError(f"{source}: a scene message has lines without colours")


def _frames_of(message, box_counts, line_counts) -> list[SceneFrame]:
    boxes = [Box(*values) for values in zip(*_box_columns(message), strict=True)]
    lines, start = [], 0
    for count, color in zip(message.line_points, message.line_color, strict=True):
        xs = message.line_x[start : start + count]
        ys = message.line_y[start : start + count]
        lines.append(Line(list(zip(xs, ys, strict=True)), color))
        start += count
    frames, box_start, line_start = [], 0, 0
    for n_boxes, n_lines in zip(box_counts, line_counts, strict=True):
        frames.append(
            SceneFrame(
                boxes[box_start : box_start + n_boxes], lines[line_start : line_start + n_lines]
            )
        )
        box_start += n_boxes
        line_start += n_lines
    return frames
