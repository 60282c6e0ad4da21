"""Format 1.0's per-step vehicles, read as scene frames, so `smarla viz` draws a 1.0 driving log
as it was drawn when it was written.

Format 1.0 had no scene topics; its driving logs carried /smarla/scene/vehicles, one `Vehicles`
message per step in road coordinates, the ego vehicle first. Its viewer knew the road (the env
config's `lanes_count` lanes of 4 m, the simulator's default width) and followed the ego vehicle
from 40 m behind to 80 m ahead, the ego vehicle coloured by risk, crashed vehicles red. These
functions give that picture in the scene vocabulary of format 1.1 and later.
"""

from __future__ import annotations

from ..base import bounded_json
from .scene import Box, Line, SceneFrame, rgb

VIEW_X = (-40.0, 80.0)  # metres behind / ahead of the ego vehicle, as the 1.0 viewer showed
VIEW_Y = (-4.0, 12.0)
LANE_WIDTH = 4.0  # the simulator's default lane width, which every 1.0 recording used
CRASHED, OTHER = rgb(214, 39, 40), rgb(150, 150, 170)


def vehicles_frame(message) -> SceneFrame:
    """One step's vehicles: boxes relative to the ego vehicle's x, the ego vehicle the agent."""
    if not len(message.x):
        return SceneFrame()
    ego_x = float(message.x[0])
    boxes = []
    for i in range(len(message.x)):
        relative = float(message.x[i]) - ego_x
        if i and not VIEW_X[0] <= relative <= VIEW_X[1]:
            continue
        crashed = bool(message.crashed[i]) if i < len(message.crashed) else False
        boxes.append(
            Box(
                relative,
                float(message.y[i]),
                float(message.length[i]) if i < len(message.length) else 5.0,
                float(message.width[i]) if i < len(message.width) else 2.0,
                float(message.heading[i]) if i < len(message.heading) else 0.0,
                CRASHED if crashed and i else OTHER,
                "ego" if i == 0 else "",
                agent=i == 0,
            )
        )
    return SceneFrame(boxes=boxes)


def road_frame(env_config_json: str | None) -> SceneFrame:
    """The static frame the 1.0 viewer drew: the lane boundaries of the logged env config."""
    lanes = 3  # the simulator's default, and every 1.0 recording's
    try:
        lanes = int(bounded_json.loads(env_config_json or "{}").get("lanes_count", lanes))
    except (ValueError, TypeError, AttributeError):
        pass
    lines = [
        Line([(VIEW_X[0], (b - 0.5) * LANE_WIDTH), (VIEW_X[1], (b - 0.5) * LANE_WIDTH)])
        for b in range(max(0, min(lanes, 64)) + 1)
    ]
    return SceneFrame(lines=lines, view=(*VIEW_X, *VIEW_Y))
