"""Format 1.3's channels for Foxglove, beside our own: for people, never read by the analyser.

- the scene per step as `foxglove.SceneUpdate` (Foxglove's own schema, from the
  foxglove-schemas-protobuf package): a 3D panel draws it and its slider scrubs it. The scene
  vocabulary's boxes become cubes (and their labels texts), its line strips lines, in the
  frame FRAME_ID with the case's x and y and z = 0 (a top-down camera shows it as drawn);
- the step's values by name (`/smarla/values`): a message whose fields are the case's state
  fields and action names, so a Plot panel plots `/smarla/values.state.cart_position` or
  `/smarla/values.q_values.push_left`. Its schema is made per log from the metadata's names
  (value_fields says how a name becomes a field name).
"""

from __future__ import annotations

import functools
import math
import re

from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from .metadata import RecordingMetadata
from .scene import SceneFrame, rgb_tuple

FRAME_ID = "smarla"
STATIC_ENTITY = "static"
MOVING_ENTITY = "moving"
_NS = 1_000_000_000
_LINE_PIXELS = 2.0  # line thickness on screen, whatever the case's units


def descriptor_set(descriptor) -> bytes:
    """The FileDescriptorSet of a message type and every file it imports (the MCAP protobuf
    convention: a reader needs no .proto of its own)."""
    files, seen = [], set()

    def add(file) -> None:
        if file.name in seen:
            return
        seen.add(file.name)
        for dependency in file.dependencies:
            add(dependency)
        proto = descriptor_pb2.FileDescriptorProto()
        file.CopyToProto(proto)
        files.append(proto)

    add(descriptor.file)
    return descriptor_pb2.FileDescriptorSet(file=files).SerializeToString()


SCENE_SCHEMA = SceneUpdate.DESCRIPTOR.full_name  # "foxglove.SceneUpdate"


def scene_schema_data() -> bytes:
    return descriptor_set(SceneUpdate.DESCRIPTOR)


@functools.cache
def _color(color: int) -> Color:
    red, green, blue = rgb_tuple(int(color))
    return Color(r=red / 255, g=green / 255, b=blue / 255, a=1.0)


def scene_update(frame: SceneFrame, entity_id: str, time_ns: int) -> SceneUpdate:
    """One frame as one entity (the same id each step: the new one replaces the last)."""
    entity = SceneEntity(frame_id=FRAME_ID, id=entity_id)
    for box in frame.boxes:
        cube = entity.cubes.add()
        cube.color.CopyFrom(_color(box.color))
        if box.label:
            text = entity.texts.add(
                text=str(box.label), billboard=True, font_size=14.0, scale_invariant=True
            )
            text.color.CopyFrom(_color(box.color))
    for line in frame.lines:
        primitive = entity.lines.add(
            type=LinePrimitive.LINE_STRIP, thickness=_LINE_PIXELS, scale_invariant=True
        )
        primitive.pose.orientation.w = 1.0
        for _ in line.points:
            primitive.points.add()
        primitive.color.CopyFrom(_color(line.color))
    update = SceneUpdate(entities=[entity])
    _place(update, frame, time_ns)
    return update


def _place(update: SceneUpdate, frame: SceneFrame, time_ns: int) -> None:
    """Sets what moves (positions, headings, sizes, points, the time) in an update built for a
    frame of the same shapes (scene_update's, or SceneUpdates' template)."""
    entity = update.entities[0]
    entity.timestamp.seconds, entity.timestamp.nanos = divmod(int(time_ns), _NS)
    texts = iter(entity.texts)
    for cube, box in zip(entity.cubes, frame.boxes, strict=True):
        x, y, width, height = float(box.x), float(box.y), float(box.width), float(box.height)
        position = cube.pose.position
        position.x, position.y = x, y
        half = float(box.heading) / 2
        cube.pose.orientation.z, cube.pose.orientation.w = math.sin(half), math.cos(half)
        cube.size.x, cube.size.y, cube.size.z = width, height, min(width, height)
        if box.label:
            text = next(texts)
            text.pose.position.x, text.pose.position.y = x, y + height
    for primitive, line in zip(entity.lines, frame.lines, strict=True):
        for point, (x, y) in zip(primitive.points, line.points, strict=True):
            point.x, point.y = float(x), float(y)


class SceneUpdates:
    """Serialised updates of one entity, step after step: the message is built once per set
    of shapes (boxes with their colours and labels, lines with their point counts and
    colours) and only what moves is set again, a fifth of building it each step."""

    def __init__(self, entity_id: str):
        self.entity_id = entity_id
        self._templates: dict[tuple, SceneUpdate] = {}

    def payload(self, frame: SceneFrame, time_ns: int) -> bytes:
        key = (
            tuple((int(b.color), str(b.label)) for b in frame.boxes),
            tuple((len(line.points), int(line.color)) for line in frame.lines),
        )
        template = self._templates.get(key)
        if template is None:
            template = self._templates[key] = scene_update(frame, self.entity_id, time_ns)
        else:
            _place(template, frame, time_ns)
        return template.SerializeToString()


# -- the step's values by name ----------------------------------------------------------------
def value_fields(names) -> list[str]:
    """Protobuf field names for the metadata's names, in order: anything but a letter, digit
    or underscore becomes an underscore, a leading digit gets one before it, and a name taken
    already gets _2, _3... (the layout and docs name the fields this gives)."""
    fields: list[str] = []
    for name in names:
        field = re.sub(r"\W", "_", str(name), flags=re.ASCII) or "_"
        if field[0].isdigit():
            field = f"_{field}"
        base, n = field, 2
        while field in fields:
            field, n = f"{base}_{n}", n + 1
        fields.append(field)
    return fields


def _package(case: str) -> str:
    return "smarla.v1.values." + (value_fields([case.lower()])[0].strip("_") or "case")


class NamedValues:
    """The per-log schema of /smarla/values and its messages. Fields: episode_id, t, state
    (a message: one double per state field), q_values (one double per action), reward, action
    (the name of the action taken)."""

    def __init__(self, metadata: RecordingMetadata):
        self.state_fields = value_fields(metadata.state_fields)
        self.action_fields = value_fields(metadata.action_names)
        self.action_names = tuple(metadata.action_names)
        package = _package(metadata.case)
        proto = descriptor_pb2.FileDescriptorProto(
            name=f"{package.replace('.', '/')}/values.proto", package=package, syntax="proto3"
        )
        F = descriptor_pb2.FieldDescriptorProto
        for message_name, fields in (("State", self.state_fields), ("QValues", self.action_fields)):
            message = proto.message_type.add(name=message_name)
            for number, field in enumerate(fields, start=1):
                message.field.add(
                    name=field, number=number, type=F.TYPE_DOUBLE, label=F.LABEL_OPTIONAL
                )
        values = proto.message_type.add(name="Values")
        for number, (field, kind, type_name) in enumerate(
            (
                ("episode_id", F.TYPE_UINT64, ""),
                ("t", F.TYPE_UINT32, ""),
                ("state", F.TYPE_MESSAGE, f".{package}.State"),
                ("q_values", F.TYPE_MESSAGE, f".{package}.QValues"),
                ("reward", F.TYPE_DOUBLE, ""),
                ("action", F.TYPE_STRING, ""),
            ),
            start=1,
        ):
            field_proto = values.field.add(
                name=field, number=number, type=kind, label=F.LABEL_OPTIONAL
            )
            if type_name:
                field_proto.type_name = type_name
        pool = descriptor_pool.DescriptorPool()
        pool.Add(proto)
        descriptor = pool.FindMessageTypeByName(f"{package}.Values")
        self.schema_name = descriptor.full_name
        self.schema_data = descriptor_pb2.FileDescriptorSet(file=[proto]).SerializeToString()
        self.message_class = message_factory.GetMessageClass(descriptor)

    def payloads(self, episode_id, ts, states, actions, q_values, rewards) -> list[bytes]:
        """The serialised messages of an episode's steps (one message refilled per step)."""
        message = self.message_class(episode_id=int(episode_id))
        state, q = message.state, message.q_values
        out = []
        for t, row, action, q_row, reward in zip(
            ts, states, actions, q_values, rewards, strict=True
        ):
            message.t, message.reward = int(t), float(reward)
            message.action = self.action_names[int(action)]
            for field, value in zip(self.state_fields, row.tolist(), strict=True):
                setattr(state, field, value)
            for field, value in zip(self.action_fields, q_row.tolist(), strict=True):
                setattr(q, field, value)
            out.append(message.SerializeToString())
        return out
