"""Scene geometry per case study, as plain arrays (shared by Rerun logging and PNG renders).

Coordinates: Cart-Pole and Mountain-Car in their physical units; Highway in metres relative to
the ego vehicle's x, so the camera follows the ego car.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CARTPOLE_X_LIMIT = 2.4
CARTPOLE_POLE_LENGTH = 1.0  # gymnasium's CartPole: half-length 0.5
MOUNTAINCAR_LEFT, MOUNTAINCAR_RIGHT, MOUNTAINCAR_GOAL = -1.2, 0.6, 0.5
HIGHWAY_LANE_WIDTH = 4.0
HIGHWAY_LANES = 3
HIGHWAY_VIEW = (-40.0, 80.0)  # metres behind / ahead of the ego vehicle
# (x range, y range) that frames each scene, y pointing up.
SCENE_BOUNDS = {
    "cartpole": ((-3.0, 3.0), (-0.4, 1.4)),
    "mountaincar": ((-1.25, 0.65), (-0.05, 1.25)),
    "highway": (HIGHWAY_VIEW, (-4.0, 12.0)),
}


@dataclass
class Shape:
    """Boxes (centres, half sizes) and line strips, each with RGB colours and optional labels."""

    box_centers: list = field(default_factory=list)
    box_half_sizes: list = field(default_factory=list)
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


def mountain_height(x: np.ndarray | float) -> np.ndarray:
    return np.sin(3 * np.asarray(x)) * 0.45 + 0.55


def static_shapes(case: str) -> Shape:
    shape = Shape()
    grey, red, green = (120, 120, 120), (214, 39, 40), (46, 160, 67)
    if case == "cartpole":
        shape.strips = [
            [(-3.0, 0.0), (3.0, 0.0)],
            [(-CARTPOLE_X_LIMIT, -0.3), (-CARTPOLE_X_LIMIT, 1.3)],
            [(CARTPOLE_X_LIMIT, -0.3), (CARTPOLE_X_LIMIT, 1.3)],
        ]
        shape.strip_colors = [grey, red, red]
    elif case == "mountaincar":
        xs = np.linspace(MOUNTAINCAR_LEFT, MOUNTAINCAR_RIGHT, 120)
        shape.strips = [
            list(zip(xs.tolist(), mountain_height(xs).tolist(), strict=True)),
            [(MOUNTAINCAR_LEFT, -0.1), (MOUNTAINCAR_LEFT, 1.2)],
            [
                (MOUNTAINCAR_GOAL, float(mountain_height(MOUNTAINCAR_GOAL))),
                (MOUNTAINCAR_GOAL, float(mountain_height(MOUNTAINCAR_GOAL)) + 0.15),
            ],
        ]
        shape.strip_colors = [grey, red, green]
    elif case == "highway":
        low, high = HIGHWAY_VIEW
        for boundary in range(HIGHWAY_LANES + 1):
            y = (boundary - 0.5) * HIGHWAY_LANE_WIDTH
            shape.strips.append([(low, y), (high, y)])
            shape.strip_colors.append(grey)
    return shape


def step_shapes(case: str, state: np.ndarray, p: float, vehicles: dict | None = None) -> Shape:
    shape = Shape()
    color = risk_color(p)
    if case == "cartpole":
        x, theta = float(state[0]), float(state[2])
        shape.box_centers, shape.box_half_sizes = [(x, 0.1)], [(0.25, 0.1)]
        shape.box_colors, shape.box_labels = [color], [f"P={p:.2f}"]
        top = (x + CARTPOLE_POLE_LENGTH * np.sin(theta), 0.2 + CARTPOLE_POLE_LENGTH * np.cos(theta))
        shape.strips, shape.strip_colors = [[(x, 0.2), top]], [(40, 40, 40)]
    elif case == "mountaincar":
        x = float(state[0])
        shape.box_centers = [(x, float(mountain_height(x)) + 0.04)]
        shape.box_half_sizes, shape.box_colors = [(0.05, 0.04)], [color]
        shape.box_labels = [f"P={p:.2f}"]
    elif case == "highway" and vehicles is not None:
        ego_x = float(vehicles["x"][0])
        for i in range(len(vehicles["x"])):
            relative = float(vehicles["x"][i]) - ego_x
            if not HIGHWAY_VIEW[0] <= relative <= HIGHWAY_VIEW[1]:
                continue
            shape.box_centers.append((relative, float(vehicles["y"][i])))
            shape.box_half_sizes.append(
                (float(vehicles["length"][i]) / 2, float(vehicles["width"][i]) / 2)
            )
            crashed = bool(vehicles["crashed"][i]) if len(vehicles["crashed"]) else False
            if i == 0:
                shape.box_colors.append(color)
                shape.box_labels.append(f"ego P={p:.2f}")
            else:
                shape.box_colors.append((214, 39, 40) if crashed else (150, 150, 170))
                shape.box_labels.append("")
    return shape
