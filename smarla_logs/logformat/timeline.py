"""When each step of a log happened: the log time of its /smarla/step message.

The replay overlay (overlay.py) puts its messages at the source log's own times, whatever
format wrote it (1970-based before 1.3, the recording's wall-clock start from 1.3 on) and
whatever damage the file has: the same recovering walk as the reader (recovery.py), keeping
only each step's (episode id, t, log time).
"""

from __future__ import annotations

import mmap
import struct
from io import BytesIO
from pathlib import Path

import numpy as np
from google.protobuf.message import DecodeError
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Message, Metadata, Schema

from ..base.errors import LogFormatError
from .recovery import MAGIC, RECORD_HEAD, Walker
from .schema import TOPIC_STEP, Step

_MESSAGE_HEAD = struct.Struct("<HIQ")  # channel, sequence, log time


class _StepTimes:
    """A Walker sink that keeps the step messages' log times and (episode id, t)."""

    def __init__(self) -> None:
        self.topics: dict[int, str] = {}
        self.metadata: dict | None = None
        self.pending: list[tuple[int, int, bytes]] = []  # (channel, log time, payload)
        self.rows: list[tuple[int, int, int]] = []  # (episode id, t, log time)

    def add_record(self, record) -> None:
        if isinstance(record, Channel):
            self.topics[record.id] = record.topic
        elif isinstance(record, Message):
            self.pending.append((record.channel_id, record.log_time, record.data))
        elif isinstance(record, Metadata):
            self.metadata = dict(record.metadata)

    def add_chunk_data(self, data: bytes) -> None:
        for opcode, body, position in _chunk_records(data):
            if opcode == Opcode.MESSAGE:
                channel, _, log_time = _MESSAGE_HEAD.unpack_from(data, body)
                self.pending.append((channel, log_time, data[body + 22 : position]))
            elif opcode == Opcode.CHANNEL:
                self.add_record(Channel.read(ReadDataStream(BytesIO(data[body:position]))))

    def finish(self) -> None:
        """Decodes the step messages once every channel is known (one may come late)."""
        for channel, log_time, payload in self.pending:
            if self.topics.get(channel) != TOPIC_STEP:
                continue
            try:
                step = Step.FromString(payload)
            except DecodeError:  # the reader drops it too
                continue
            self.rows.append((int(step.episode_id), int(step.t), int(log_time)))
        self.pending.clear()


class _Channels:
    """A Walker sink that keeps the schemas and channels of every readable record."""

    wants_schemas = True

    def __init__(self) -> None:
        self.schemas: dict[int, tuple[str, bytes]] = {}
        self.channels: dict[int, tuple[str, int]] = {}  # id -> (topic, schema id)

    def add_record(self, record) -> None:
        if isinstance(record, Schema):
            self.schemas.setdefault(record.id, (record.name, record.data))
        elif isinstance(record, Channel) and record.schema_id:
            self.channels.setdefault(record.id, (record.topic, record.schema_id))

    def add_chunk_data(self, data: bytes) -> None:
        for opcode, body, position in _chunk_records(data):
            if opcode == Opcode.SCHEMA:
                self.add_record(Schema.read(ReadDataStream(BytesIO(data[body:position]))))
            elif opcode == Opcode.CHANNEL:
                self.add_record(Channel.read(ReadDataStream(BytesIO(data[body:position]))))


def _walk(path: Path, sink) -> None:
    """The reader's recovering walk (recovery.py) over `path`, feeding `sink`: a damaged file
    is read as far as the reader reads it, never through another reader's errors."""
    with open(path, "rb") as stream:
        if stream.read(len(MAGIC)) != MAGIC:
            raise LogFormatError(f"{path}: not an MCAP file (bad magic bytes)")
        with mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as data:
            Walker(data, sink, []).run()


def channels_in(path: str | Path) -> dict[str, tuple[str, bytes]]:
    """topic -> (schema name, schema data) of the channels a log's readable records hold, by
    the reader's walk (a file cut or damaged keeps the channels its intact part names; the
    seeking reader raised on it: RecordLengthLimitExceeded, exit 70)."""
    sink = _Channels()
    _walk(Path(path), sink)
    return {
        topic: sink.schemas[schema_id]
        for topic, schema_id in sink.channels.values()
        if schema_id in sink.schemas
    }


def step_times(path: str | Path) -> dict[tuple[int, int], int]:
    """(episode id, t) -> the log time (ns) of that step's message, for every step the file's
    readable records hold (a step recorded twice, as damage may leave: its first time)."""
    sink = _StepTimes()
    _walk(Path(path), sink)
    sink.finish()
    times: dict[tuple[int, int], int] = {}
    for episode_id, t, log_time in sink.rows:
        times.setdefault((episode_id, t), log_time)
    return times


def times_of(path: str | Path, episode_id: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The log time of each (episode_id[i], t[i]) step of `path` (uint64 ns); a step the file
    does not hold is an error naming it (the caller's steps come from the same file)."""
    known = step_times(path)
    out = np.empty(len(t), dtype=np.uint64)
    for i, key in enumerate(zip(episode_id.tolist(), t.tolist(), strict=True)):
        if key not in known:
            raise LogFormatError(f"{path}: episode {key[0]} has no step {key[1]}")
        out[i] = known[key]
    return out


def _chunk_records(data: bytes):
    """(opcode, start of body, end) of each record in a chunk's decompressed data."""
    position, end = 0, len(data)
    while position < end:
        opcode, length = RECORD_HEAD.unpack_from(data, position)
        body = position + RECORD_HEAD.size
        position = body + length
        if position > end:
            raise LogFormatError("record runs past the end of its chunk")
        yield opcode, body, position
