"""Reads smarla MCAP logs into columns, recovering every complete episode from damaged files.

We read with mcap's non-seeking StreamReader (the seeking reader needs the footer, which a killed
recording never wrote) and take chunks apart ourselves, so one corrupt chunk costs only the
episodes inside it. An episode counts only when its end record is present and its steps are all
there (t = 0..n-1, vectors of the right length); everything else is reported, never returned.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import numpy as np
import zstandard
from google.protobuf.message import DecodeError
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from ..errors import LogFormatError
from .metadata import RecordingMetadata
from .schema import (
    METADATA_NAME,
    TOPIC_EPISODE_END,
    TOPIC_EPISODE_START,
    TOPIC_STEP,
    EpisodeEnd,
    EpisodeStart,
    Step,
    StepBatch,
)

_RECORD_HEAD = struct.Struct("<BQ")
_U16 = struct.Struct("<H")

# What a damaged record or chunk can raise from mcap, zstd or struct; all mean "data is bad here".
_DAMAGE = (
    McapError,
    struct.error,
    zstandard.ZstdError,
    zlib.error,
    ValueError,
    EOFError,
    KeyError,
    UnicodeDecodeError,
    IndexError,
    OverflowError,
    MemoryError,
)


@dataclass(frozen=True)
class LostEpisode:
    episode_id: int
    reason: str
    steps_found: int


@dataclass
class FileReport:
    path: str
    footer_found: bool = False
    problems: list[str] = field(default_factory=list)
    lost: list[LostEpisode] = field(default_factory=list)
    episodes: int = 0
    steps: int = 0

    @property
    def intact(self) -> bool:
        return self.footer_found and not self.problems and not self.lost

    def to_dict(self) -> dict:
        return {
            "path": self.path,
            "intact": self.intact,
            "footer_found": self.footer_found,
            "episodes": self.episodes,
            "steps": self.steps,
            "problems": list(self.problems),
            "lost": [vars(lost) for lost in self.lost],
        }


@dataclass
class EpisodeColumns:
    """The complete episodes of one file, columnar (steps concatenated, `offsets` per episode)."""

    states: np.ndarray  # (steps, state_dim) float64
    actions: np.ndarray  # (steps,) int32
    q_values: np.ndarray  # (steps, n_actions) float64
    rewards: np.ndarray  # (steps,) float64
    offsets: np.ndarray  # (episodes + 1,) int64
    episode_id: np.ndarray  # (episodes,) int64
    seed: np.ndarray  # (episodes,) int64
    unsafe: np.ndarray  # (episodes,) bool
    termination: np.ndarray  # (episodes,) str
    episode_return: np.ndarray  # (episodes,) float64
    final_state: np.ndarray  # (episodes, state_dim) float64


class _RawFile:
    """Everything decoded from one file before episodes are assembled."""

    def __init__(self) -> None:
        self.topics: dict[int, str] = {}
        self.metadata: dict[str, str] | None = None
        self.starts: list[int] = []
        self.ends: list = []
        self.step_ids: list[int] = []
        self.step_t: list[int] = []
        self.actions: list[int] = []
        self.rewards: list[float] = []
        self.states: list[float] = []
        self.state_len: list[int] = []
        self.q: list[float] = []
        self.q_len: list[int] = []
        self.undecodable = 0
        self.unrouted: list[tuple[int, bytes]] = []

    def add_steps(self, payloads: list[bytes]) -> None:
        """Decodes many Step payloads with one protobuf parse (the hot path of reading)."""
        if not payloads:
            return
        try:
            steps = StepBatch.FromString(
                b"".join(b"\x0a" + _varint(len(data)) + data for data in payloads)
            ).steps
        except DecodeError:  # find the bad ones one by one
            for data in payloads:
                self.add_message(TOPIC_STEP, data)
            return
        self._append_steps(steps)

    def add_message(self, topic: str | None, data: bytes) -> None:
        try:
            if topic == TOPIC_STEP:
                self._append_steps([Step.FromString(data)])
            elif topic == TOPIC_EPISODE_END:
                self.ends.append(EpisodeEnd.FromString(data))
            elif topic == TOPIC_EPISODE_START:
                self.starts.append(EpisodeStart.FromString(data).episode_id)
        except DecodeError:
            self.undecodable += 1

    def _append_steps(self, steps) -> None:
        self.step_ids.extend([s.episode_id for s in steps])
        self.step_t.extend([s.t for s in steps])
        self.actions.extend([s.action for s in steps])
        self.rewards.extend([s.reward for s in steps])
        states = [s.state for s in steps]
        q_values = [s.q_values for s in steps]
        self.state_len.extend(map(len, states))
        self.q_len.extend(map(len, q_values))
        for values in states:
            self.states.extend(values)
        for values in q_values:
            self.q.extend(values)

    def add_chunk_data(self, data: bytes) -> None:
        """Walks a decompressed chunk: messages by offset arithmetic (MCAP's Message record is
        opcode, u64 length, u16 channel, u32 sequence, u64 log time, u64 publish time, data);
        any other record through mcap's own parsers."""
        steps: list[bytes] = []
        position, end = 0, len(data)
        while position < end:
            opcode, length = _RECORD_HEAD.unpack_from(data, position)
            body = position + 9
            position = body + length
            if position > end:
                raise LogFormatError("record runs past the end of its chunk")
            if opcode == Opcode.MESSAGE:
                channel_id = _U16.unpack_from(data, body)[0]
                payload = data[body + 22 : position]
                topic = self.topics.get(channel_id)
                if topic == TOPIC_STEP:
                    steps.append(payload)
                elif topic is None:  # its channel record may come later (reordered chunks)
                    self.unrouted.append((channel_id, payload))
                else:
                    self.add_message(topic, payload)
            elif opcode == Opcode.CHANNEL:
                self.add_record(Channel.read(ReadDataStream(BytesIO(data[body:position]))))
        self.add_steps(steps)

    def route_late_messages(self) -> None:
        """Messages that arrived before their channel record, now that all channels are known;
        those whose channel never appears are counted as undecodable."""
        late_steps = []
        for channel_id, payload in self.unrouted:
            topic = self.topics.get(channel_id)
            if topic == TOPIC_STEP:
                late_steps.append(payload)
            elif topic is None:
                self.undecodable += 1
            else:
                self.add_message(topic, payload)
        self.add_steps(late_steps)
        self.unrouted.clear()

    def add_record(self, record) -> None:
        if isinstance(record, Message):
            if record.channel_id not in self.topics:
                self.unrouted.append((record.channel_id, record.data))
                return
            self.add_message(self.topics.get(record.channel_id), record.data)
        elif isinstance(record, Channel):
            self.topics[record.id] = record.topic
        elif isinstance(record, Metadata) and record.name == METADATA_NAME:
            self.metadata = dict(record.metadata)


def _scan(path: Path, raw: _RawFile, report: FileReport) -> None:
    size = path.stat().st_size
    seen_chunks: set[tuple] = set()
    with open(path, "rb") as stream:
        reader = StreamReader(stream, emit_chunks=True, record_size_limit=max(size, 1))
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except _DAMAGE as exc:
                where = stream.tell()
                report.problems.append(f"unreadable from byte ~{where}: {_describe(exc)}")
                return
            if isinstance(record, Chunk):
                identity = (
                    record.uncompressed_crc,
                    record.uncompressed_size,
                    record.message_start_time,
                    record.message_end_time,
                    record.data,
                )
                if identity in seen_chunks:  # a byte-identical copy adds nothing
                    report.problems.append("duplicate chunk skipped")
                    continue
                seen_chunks.add(identity)
                try:
                    raw.add_chunk_data(_chunk_data(record))
                except (*_DAMAGE, LogFormatError) as exc:
                    report.problems.append(f"corrupt chunk skipped: {_describe(exc)}")
                    continue
            elif isinstance(record, Footer):
                report.footer_found = True
            elif isinstance(record, (Schema, DataEnd)):
                continue
            else:
                raw.add_record(record)


def _chunk_data(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        # Streamed, so memory follows the real output, not a (possibly corrupt) declared size.
        data = zstandard.ZstdDecompressor().decompressobj().decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise LogFormatError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise LogFormatError("chunk size does not match its header")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise LogFormatError("chunk CRC mismatch")
    return data


def _varint(value: int) -> bytes:
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _describe(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, struct.error):
        text = f"file ends inside a record ({text})"
    return text


def read_log(path: str | Path) -> tuple[RecordingMetadata, EpisodeColumns, FileReport]:
    """The complete episodes of one log and a report of what could not be taken."""
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"{path}: no such file")
    with open(path, "rb") as stream:
        magic = stream.read(8)
    if magic != b"\x89MCAP0\r\n":
        raise LogFormatError(f"{path}: not an MCAP file (bad magic bytes)")
    raw, report = _RawFile(), FileReport(str(path))
    _scan(path, raw, report)
    raw.route_late_messages()
    if raw.metadata is None:
        raise LogFormatError(
            f"{path}: no smarla recording metadata (not a smarla log, or "
            "damaged before its metadata)"
        )
    metadata = RecordingMetadata.from_record(raw.metadata, str(path))
    if raw.undecodable:
        report.problems.append(f"{raw.undecodable} message(s) failed protobuf decoding")
    columns = _assemble(raw, metadata, report)
    report.episodes = len(columns.episode_id)
    report.steps = int(columns.offsets[-1])
    return metadata, columns, report


def _assemble(raw: _RawFile, meta: RecordingMetadata, report: FileReport) -> EpisodeColumns:
    step_ids = np.asarray(raw.step_ids, dtype=np.int64)
    step_t = np.asarray(raw.step_t, dtype=np.int64)
    state_len = np.asarray(raw.state_len, dtype=np.int64)
    q_len = np.asarray(raw.q_len, dtype=np.int64)
    # Step indices per episode id, in file order.
    order = np.argsort(step_ids, kind="stable")
    ids_sorted = step_ids[order]
    unique_ids, first, counts = np.unique(ids_sorted, return_index=True, return_counts=True)
    steps_of = {int(i): order[f : f + c] for i, f, c in zip(unique_ids, first, counts, strict=True)}

    end_count: dict[int, int] = defaultdict(int)
    for end in raw.ends:
        end_count[end.episode_id] += 1
    kept_ends, kept_steps = [], []
    for end in raw.ends:
        eid = int(end.episode_id)
        steps = steps_of.get(eid, np.empty(0, dtype=np.int64))
        reason = None
        if end_count[eid] > 1:
            reason = f"episode id appears in {end_count[eid]} end records"
        elif len(steps) != end.length:
            reason = f"end record says {end.length} steps, file holds {len(steps)}"
        elif end.length == 0:
            reason = "episode has no steps"
        elif not np.array_equal(np.sort(step_t[steps]), np.arange(end.length)):
            reason = "step indices are not 0..n-1 exactly once"
        elif np.any(state_len[steps] != meta.state_dim):
            reason = f"a state vector does not have {meta.state_dim} fields"
        elif np.any(q_len[steps] != meta.n_actions):
            reason = f"a Q-value vector does not have {meta.n_actions} entries"
        elif len(end.final_state) != meta.state_dim:
            reason = "final state has the wrong length"
        if reason:
            if end_count[eid] > 1 and any(lost.episode_id == eid for lost in report.lost):
                continue
            report.lost.append(LostEpisode(eid, reason, len(steps)))
            continue
        kept_ends.append(end)
        kept_steps.append(steps[np.argsort(step_t[steps], kind="stable")])
    ended = set(end_count)
    for eid, steps in steps_of.items():
        if eid not in ended:
            report.lost.append(
                LostEpisode(eid, "no end record (recording interrupted?)", len(steps))
            )
    for eid in dict.fromkeys(raw.starts):
        if eid not in ended and eid not in steps_of:
            report.lost.append(LostEpisode(int(eid), "started but no step or end record", 0))

    index = np.concatenate(kept_steps) if kept_steps else np.empty(0, dtype=np.int64)
    states = _gather(raw.states, state_len, index, meta.state_dim)
    q_values = _gather(raw.q, q_len, index, meta.n_actions)
    lengths = np.array([len(s) for s in kept_steps], dtype=np.int64)
    return EpisodeColumns(
        states=states,
        actions=np.asarray(raw.actions, dtype=np.int32)[index]
        if len(index)
        else np.empty(0, np.int32),
        q_values=q_values,
        rewards=np.asarray(raw.rewards, dtype=np.float64)[index] if len(index) else np.empty(0),
        offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        episode_id=np.array([e.episode_id for e in kept_ends], dtype=np.int64),
        seed=np.array([e.seed for e in kept_ends], dtype=np.int64),
        unsafe=np.array([e.unsafe for e in kept_ends], dtype=bool),
        termination=np.array([e.termination for e in kept_ends], dtype=str),
        episode_return=np.array([e.episode_return for e in kept_ends], dtype=np.float64),
        final_state=np.array([list(e.final_state) for e in kept_ends], dtype=np.float64).reshape(
            len(kept_ends), meta.state_dim
        ),
    )


def _gather(flat: list[float], lengths: np.ndarray, index: np.ndarray, width: int) -> np.ndarray:
    """Rows `index` of a ragged flat list whose rows are known to have `width` values."""
    values = np.asarray(flat, dtype=np.float64)
    if len(index) == 0:
        return np.empty((0, width))
    if np.all(lengths == width):  # the normal case: no ragged rows at all
        return values.reshape(-1, width)[index]
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    return values[starts[index][:, None] + np.arange(width)]


__all__ = ["EpisodeColumns", "FileReport", "LostEpisode", "read_log", "read_vehicles"]


def read_vehicles(
    path: str | Path, episode_ids: set[int] | None = None
) -> dict[int, list[dict[str, np.ndarray]]]:
    """The Highway scene topic: per episode, per step, every vehicle (ego first)."""
    from mcap.reader import make_reader

    from .schema import TOPIC_VEHICLES, Vehicles

    scenes: dict[int, list[dict[str, np.ndarray]]] = defaultdict(list)
    try:
        with open(path, "rb") as stream:
            for _, _, message in make_reader(stream).iter_messages(topics=[TOPIC_VEHICLES]):
                vehicles = Vehicles.FromString(message.data)
                if episode_ids is not None and vehicles.episode_id not in episode_ids:
                    continue
                scenes[vehicles.episode_id].append(
                    {
                        name: np.asarray(getattr(vehicles, name))
                        for name in ("x", "y", "heading", "speed", "length", "width", "crashed")
                    }
                )
    except (*_DAMAGE, DecodeError) as exc:
        raise LogFormatError(f"{path}: cannot read the vehicles topic ({_describe(exc)})") from None
    return dict(scenes)
