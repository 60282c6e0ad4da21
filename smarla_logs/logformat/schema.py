"""Protobuf schemas of the log format v1, built in code so no protoc step is needed.

The same descriptors are embedded in every MCAP file (as a FileDescriptorSet), which is what
lets Foxglove, `rerun mcap convert` and mcap-protobuf-support decode the logs without our code.
docs/log-format.md shows them as .proto text; a test keeps the two in step.
"""

from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

# Every released version reads whole (docs/log-format.md has the table): 1.0 (written "1")
# logged a driving case's vehicles per step; 1.1 added the generic scene topics and
# EpisodeStart.reset; 1.2 writes an episode's scene frames as one message; 1.3 counts its times
# from the recording's wall-clock start (metadata start_time_ns) and adds the Foxglove channels
# (foxglove_channels.py), for people: the analyser reads none of them.
FORMAT_VERSION = "1.3"
RELEASED_VERSIONS = ("1", "1.1", "1.2", "1.3")  # what format_version says in each release's logs
PACKAGE = "smarla.v1"
PROFILE = "smarla"
METADATA_NAME = "smarla.recording"

TOPIC_EPISODE_START = "/smarla/episode_start"
TOPIC_STEP = "/smarla/step"
TOPIC_EPISODE_END = "/smarla/episode_end"
TOPIC_SCENE_STATIC = "/smarla/scene/static"  # once per file: what never moves, and the view
TOPIC_SCENE = "/smarla/scene/frame"  # per step: what moves (1.1; read, no longer written)
TOPIC_SCENE_FRAMES = "/smarla/scene/frames"  # per episode: what moves at each of its steps
# Format 1.3's channels for Foxglove (foxglove.SceneUpdate; the step's values by name), and the
# replay overlay's risk (overlay.py): viewing only, never read by the analyser.
TOPIC_FOXGLOVE_SCENE = "/smarla/foxglove/scene"  # per step: what moves
TOPIC_FOXGLOVE_STATIC = "/smarla/foxglove/scene_static"  # once: what never moves
TOPIC_VALUES = "/smarla/values"  # per step: state by field name, Q-values by action name
TOPIC_RISK = "/smarla/risk"  # per step of the overlay: the rule's statistic, threshold, alarm

_F = descriptor_pb2.FieldDescriptorProto
_SCALARS = {
    "uint64": _F.TYPE_UINT64,
    "uint32": _F.TYPE_UINT32,
    "double": _F.TYPE_DOUBLE,
    "float": _F.TYPE_FLOAT,
    "bool": _F.TYPE_BOOL,
    "string": _F.TYPE_STRING,
}

# message name -> its fields as .proto declares them ("[repeated] TYPE NAME"), numbered in order
# from 1.
MESSAGES: dict[str, list[str]] = {
    "EpisodeStart": [
        "uint64 episode_id",
        "uint64 seed",
        "string reset",  # JSON of the reset's options or start state; "" for none
    ],
    "Step": [
        "uint64 episode_id",
        "uint32 t",
        "repeated double state",
        "uint32 action",
        "repeated double q_values",
        "double reward",
    ],
    "EpisodeEnd": [
        "uint64 episode_id",
        "uint32 length",
        "bool unsafe",
        "string termination",
        "double episode_return",
        "uint64 seed",
        "repeated double final_state",
    ],
    # A scene for viewing only (32-bit floats: it can be most of a log). Boxes: centre, size,
    # heading (radians), colour 0xRRGGBB, label; `box_agent` marks the monitored agent's boxes,
    # which viewers colour by risk. Lines: strips of `line_points` points each, one colour each.
    # The static message also frames the view: view = [x_min, x_max, y_min, y_max], y up.
    "Scene": [
        "uint64 episode_id",
        "uint32 t",
        "repeated float box_x",
        "repeated float box_y",
        "repeated float box_width",
        "repeated float box_height",
        "repeated float box_heading",
        "repeated uint32 box_color",
        "repeated string box_label",
        "repeated bool box_agent",
        "repeated float line_x",
        "repeated float line_y",
        "repeated uint32 line_points",
        "repeated uint32 line_color",
        "repeated float view",
        "bool equal_aspect",
        # Several frames in one message (/smarla/scene/frames): frame i is at step frame_t[i]
        # and owns the next frame_boxes[i] boxes and frame_lines[i] lines of the columns above.
        "repeated uint32 frame_t",
        "repeated uint32 frame_boxes",
        "repeated uint32 frame_lines",
    ],
    # The replay overlay (risk.mcap), per step of the source log at that step's time: the
    # rule's statistic (`score`, named by `statistic`) and threshold, P, the rule's alarm.
    "Risk": [
        "uint64 episode_id",
        "uint32 t",
        "string statistic",
        "double score",
        "double threshold",
        "double p",
        "bool alarm",
        "bool unsafe",  # the episode's label, as the source log's end record says
    ],
}


def _field(declaration: str) -> tuple[str, str, bool]:
    """A field's declaration, "[repeated] TYPE NAME", as (name, type, repeated)."""
    *label, kind, name = declaration.split()
    if label not in ([], ["repeated"]) or kind not in _SCALARS:
        raise ValueError(f"not a field of the log format: {declaration!r}")
    return name, kind, bool(label)


def _file_descriptor(name: str, messages: dict) -> descriptor_pb2.FileDescriptorProto:
    """A .proto file of `messages` (name -> its fields' declarations, numbered from 1)."""
    proto = descriptor_pb2.FileDescriptorProto(name=name, package=PACKAGE, syntax="proto3")
    for message_name, fields in messages.items():
        message = proto.message_type.add(name=message_name)
        for number, declaration in enumerate(fields, start=1):
            field_name, kind, repeated = _field(declaration)
            message.field.add(
                name=field_name,
                number=number,
                type=_SCALARS[kind],
                label=_F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL,
            )
    return proto


FILE_DESCRIPTOR_PROTO = _file_descriptor("smarla/v1/smarla.proto", MESSAGES)
_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(FILE_DESCRIPTOR_PROTO)


def _batch_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """Reader-only wrapper `repeated Step steps = 1`: lets one protobuf parse decode a whole
    chunk's steps (its wire form is just the step messages, each length-prefixed)."""
    proto = descriptor_pb2.FileDescriptorProto(
        name="smarla/v1/reader_batch.proto",
        package=PACKAGE,
        syntax="proto3",
        dependency=[FILE_DESCRIPTOR_PROTO.name],
    )
    message = proto.message_type.add(name="StepBatch")
    message.field.add(
        name="steps",
        number=1,
        type=_F.TYPE_MESSAGE,
        label=_F.LABEL_REPEATED,
        type_name=f".{PACKAGE}.Step",
    )
    return proto


_POOL.Add(_batch_descriptor())

# Format 1.0's vehicles of a driving case, per step (read, no longer written; format10.py).
TOPIC_VEHICLES = "/smarla/scene/vehicles"
VEHICLES_FIELDS = [
    "uint64 episode_id",
    "uint32 t",
    "repeated float x",
    "repeated float y",
    "repeated float heading",
    "repeated float speed",
    "repeated float length",
    "repeated float width",
    "repeated bool crashed",
]


# Reader-only: the Vehicles message as format 1.0 files embed it (same name, same fields).
_POOL.Add(_file_descriptor("smarla/v1/format_1_0_vehicles.proto", {"Vehicles": VEHICLES_FIELDS}))


def message_class(name: str):
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{PACKAGE}.{name}"))


EpisodeStart = message_class("EpisodeStart")
Step = message_class("Step")
EpisodeEnd = message_class("EpisodeEnd")
Scene = message_class("Scene")
Risk = message_class("Risk")
StepBatch = message_class("StepBatch")
Vehicles = message_class("Vehicles")


def schema_data() -> bytes:
    """The FileDescriptorSet stored as each schema's data (the MCAP protobuf convention)."""
    descriptor_set = descriptor_pb2.FileDescriptorSet()
    descriptor_set.file.append(FILE_DESCRIPTOR_PROTO)
    return descriptor_set.SerializeToString()


def proto_text() -> str:
    """The schemas as .proto source, for docs and for readers in other languages."""
    lines = ['syntax = "proto3";', f"package {PACKAGE};", ""]
    for message_name, fields in MESSAGES.items():
        lines.append(f"message {message_name} {{")
        for number, declaration in enumerate(fields, start=1):
            lines.append(f"  {declaration} = {number};")
        lines.append("}")
    return "\n".join(lines) + "\n"
