"""Reading a log's scene back: its static frame and each episode's step frames, format 1.0's
per-step vehicles among them (format10.py draws those in the scene vocabulary of scene.py).

Apart from scene.py so that the vocabulary imports nothing of the formats that use it.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from ..base.errors import LogFormatError
from .scene import SceneFrame, frames_from_message


@dataclass
class LoggedScenes:
    """What a log says about its scene: the static frame and each episode's step frames."""

    static: SceneFrame | None = None
    frames: dict[int, list[SceneFrame]] = field(default_factory=dict)

    @property
    def empty(self) -> bool:
        return self.static is None and not self.frames


def read_scenes(path: str | Path, episode_ids: set[int] | None = None) -> LoggedScenes:
    """The scene topics of one log (none: an empty LoggedScenes, as in logs without a scene),
    format 1.0's per-step vehicles among them (format10.py)."""
    from google.protobuf.message import DecodeError

    from . import format10
    from .schema import (
        TOPIC_SCENE,
        TOPIC_SCENE_FRAMES,
        TOPIC_SCENE_STATIC,
        TOPIC_VEHICLES,
        Scene,
        Vehicles,
    )

    scenes = LoggedScenes()
    frames: dict[int, list[SceneFrame]] = defaultdict(list)
    vehicles_seen = False
    topics = [TOPIC_SCENE_STATIC, TOPIC_SCENE, TOPIC_SCENE_FRAMES, TOPIC_VEHICLES]
    try:
        for topic, data in _messages(path, topics):
            if topic == TOPIC_VEHICLES:  # format 1.0: one message per step
                vehicles = Vehicles.FromString(data)
                vehicles_seen = True
                if episode_ids is None or vehicles.episode_id in episode_ids:
                    frames[vehicles.episode_id].append(format10.vehicles_frame(vehicles))
                continue
            scene = Scene.FromString(data)
            if topic == TOPIC_SCENE_STATIC:
                scenes.static = SceneFrame.from_message(scene, str(path))
            elif episode_ids is not None and scene.episode_id not in episode_ids:
                continue
            elif topic == TOPIC_SCENE_FRAMES:
                frames[scene.episode_id].extend(frames_from_message(scene, str(path)))
            else:  # format 1.1: a message per step
                frames[scene.episode_id].append(SceneFrame.from_message(scene, str(path)))
    except DecodeError as exc:
        raise LogFormatError(f"{path}: cannot read the scene topics ({exc})") from None
    if vehicles_seen and scenes.static is None:
        scenes.static = format10.road_frame(_env_config(path))
    scenes.frames = dict(frames)
    return scenes


def _messages(path: str | Path, topics: list[str]) -> list[tuple[str, bytes]]:
    """(topic, data) of the topics' messages in file order. A file cut short or damaged (the
    seeking reader fails on it) is read by the stream reader up to the damage, so its intact
    part keeps its scene; only the frames past the damage are missing."""
    from mcap.reader import make_reader
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    from .recovery import DAMAGE

    wanted = set(topics)
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            return [(c.topic, m.data) for _, c, m in reader.iter_messages(topics=topics)]
    except DAMAGE:
        pass
    found, channels = [], {}
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message) and channels.get(record.channel_id) in wanted:
                    found.append((channels[record.channel_id], record.data))
        except DAMAGE:  # the cut or the damage: what came before it stands
            pass
    return found


def _env_config(path: str | Path) -> str | None:
    """The recording's env config (JSON) from its metadata record; None where unreadable."""
    from mcap.reader import make_reader

    from .recovery import DAMAGE
    from .schema import METADATA_NAME

    try:
        with open(path, "rb") as stream:
            for record in make_reader(stream).iter_metadata():
                if record.name == METADATA_NAME:
                    return record.metadata.get("env_config")
    except DAMAGE:
        pass
    return None
