"""Foxglove layouts of a log and its replay overlay, and the check that a layout names only
topics and fields the files have.

A layout (Foxglove's layout JSON: panels by id, their split) shows the 3D scene, the risk
against its threshold, the alarm, the alarms as log lines, the Q-values by action and the state
by field name. Each shipped case ships its own (recorders/cases/layouts/, made by
tools/foxglove_layouts.py with `foxglove_layout`); a log of any other case gets the one
`foxglove_layout` makes from its metadata's names.
"""

from __future__ import annotations

import json

from google.protobuf import descriptor_pb2, descriptor_pool

from .foxglove_channels import FRAME_ID, value_fields
from .schema import (
    TOPIC_FOXGLOVE_SCENE,
    TOPIC_FOXGLOVE_STATIC,
    TOPIC_RISK,
    TOPIC_VALUES,
)

TOPIC_ALARM = "/smarla/alarm"  # the overlay's first alarm of each episode, as foxglove.Log
_MOST_STATE_SERIES = 8  # a Plot of 25 lines says nothing: the first fields of a large state


def _plot(title: str, paths: list[tuple[str, str]]) -> dict:
    return {
        "title": title,
        "paths": [
            {"value": path, "label": label, "enabled": True, "timestampMethod": "receiveTime"}
            for path, label in paths
        ],
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "isSynced": True,
        "xAxisVal": "timestamp",
    }


def foxglove_layout(
    state_fields,
    action_names,
    view: tuple[float, float, float, float] | None = None,
    *,
    state_shown=None,
) -> dict:
    """The layout for a log of these names (the metadata's) and its overlay; `view` (the
    static scene's x_min, x_max, y_min, y_max) frames the top-down camera; `state_shown`: the
    state fields plotted (default: the first few)."""
    fields = dict(zip(state_fields, value_fields(state_fields), strict=True))
    shown = (
        list(state_shown) if state_shown is not None else list(state_fields)[:_MOST_STATE_SERIES]
    )
    x0, x1, y0, y1 = view if view is not None else (-5.0, 5.0, -5.0, 5.0)
    camera = {
        "perspective": False,
        "distance": round(max(x1 - x0, y1 - y0) * 1.2, 3),
        "phi": 0.0,
        "thetaOffset": 0.0,
        "target": [0.0, 0.0, 0.0],
        "targetOffset": [round((x0 + x1) / 2, 3), round((y0 + y1) / 2, 3), 0.0],
        "targetOrientation": [0.0, 0.0, 0.0, 1.0],
        "fovy": 45.0,
        "near": 0.01,
        "far": 5000.0,
    }
    panels = {
        "3D!scene": {
            "cameraState": camera,
            "followMode": "follow-none",
            "followTf": FRAME_ID,
            "scene": {},
            "transforms": {},
            "topics": {
                TOPIC_FOXGLOVE_SCENE: {"visible": True},
                TOPIC_FOXGLOVE_STATIC: {"visible": True},
            },
            "layers": {"grid": {"visible": False, "layerId": "foxglove.Grid"}},
        },
        "Plot!risk": _plot(
            "risk against its threshold",
            [
                (f"{TOPIC_RISK}.score", "the rule's statistic"),
                (f"{TOPIC_RISK}.threshold", "threshold"),
                (f"{TOPIC_RISK}.p", "P"),
            ],
        ),
        "Indicator!alarm": {
            "path": f"{TOPIC_RISK}.alarm",
            "style": "background",
            "fallbackColor": "#2ca02c",
            "fallbackLabel": "no alarm",
            "rules": [{"operator": "=", "rawValue": "true", "color": "#d62728", "label": "ALARM"}],
        },
        "RosOut!alarms": {"searchTerms": [], "minLogLevel": 1, "topicToRender": TOPIC_ALARM},
        "Plot!q_values": _plot(
            "Q-values by action",
            [
                (f"{TOPIC_VALUES}.q_values.{field}", name)
                for name, field in zip(action_names, value_fields(action_names), strict=True)
            ],
        ),
        "Plot!state": _plot(
            "state", [(f"{TOPIC_VALUES}.state.{fields[name]}", name) for name in shown]
        ),
    }
    split = {
        "direction": "row",
        "first": "3D!scene",
        "second": {
            "direction": "column",
            "first": "Plot!risk",
            "second": {
                "direction": "column",
                "first": {
                    "direction": "row",
                    "first": "Indicator!alarm",
                    "second": "RosOut!alarms",
                },
                "second": {"direction": "row", "first": "Plot!q_values", "second": "Plot!state"},
                "splitPercentage": 30,
            },
            "splitPercentage": 40,
        },
        "splitPercentage": 50,
    }
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": split,
    }


# -- what a layout names ----------------------------------------------------------------------
def named_paths(layout: dict) -> list[tuple[str, tuple[str, ...]]]:
    """(topic, field path) of every message path a layout's panels name (a 3D panel's topics
    and a log panel's topic with an empty field path)."""
    named: list[tuple[str, tuple[str, ...]]] = []
    for panel_id, config in layout.get("configById", {}).items():
        kind = panel_id.split("!")[0]
        if kind == "3D":
            named += [(topic, ()) for topic in config.get("topics", {})]
        elif kind == "Plot":
            named += [_split(path["value"]) for path in config.get("paths", [])]
        elif kind == "Indicator":
            named.append(_split(config["path"]))
        elif kind == "RosOut":
            named.append((config["topicToRender"], ()))
    return named


def _split(path: str) -> tuple[str, tuple[str, ...]]:
    topic, _, fields = path.partition(".")
    return topic, tuple(fields.split(".")) if fields else ()


def missing_paths(layout: dict, channels: dict[str, tuple[str, bytes]]) -> list[str]:
    """The layout's message paths that the files do not have: `channels` is topic ->
    (schema name, FileDescriptorSet bytes), as the files' summaries give them."""
    missing = []
    for topic, fields in named_paths(layout):
        shown = f"{topic}.{'.'.join(fields)}" if fields else topic
        if topic not in channels:
            missing.append(shown)
            continue
        name, data = channels[topic]
        pool = descriptor_pool.DescriptorPool()
        for file in descriptor_pb2.FileDescriptorSet.FromString(data).file:
            pool.Add(file)
        message = pool.FindMessageTypeByName(name)
        for field in fields:
            found = message.fields_by_name.get(field)
            if found is None:
                missing.append(shown)
                break
            message = found.message_type
            if message is None and field != fields[-1]:
                missing.append(shown)
                break
    return missing


def without_paths(layout: dict, paths: set[str]) -> dict:
    """The layout less the message paths in `paths` (as missing_paths names them)."""
    layout = json.loads(json.dumps(layout))
    for panel_id, config in layout.get("configById", {}).items():
        kind = panel_id.split("!")[0]
        if kind == "3D":
            config["topics"] = {t: v for t, v in config.get("topics", {}).items() if t not in paths}
        elif kind == "Plot":
            config["paths"] = [p for p in config.get("paths", []) if p["value"] not in paths]
    return layout


def channels_of(source) -> dict[str, tuple[str, bytes]]:
    """topic -> (schema name, schema data) of an MCAP file's channels (from its summary);
    `source` a path or the file's bytes."""
    import io

    from mcap.reader import make_reader

    with io.BytesIO(source) if isinstance(source, bytes) else open(source, "rb") as stream:
        summary = make_reader(stream).get_summary()
    if summary is None:
        return {}
    return {
        channel.topic: (
            summary.schemas[channel.schema_id].name,
            summary.schemas[channel.schema_id].data,
        )
        for channel in summary.channels.values()
        if channel.schema_id in summary.schemas
    }
