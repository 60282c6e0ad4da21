"""Reads smarla MCAP logs into columns, recovering every complete episode from damaged files.

recovery.py walks the file's records itself (a killed recording has no footer, and one damaged
record must not hide the rest) and falls back on the file's summary for chunks the walk could
not reach. An episode counts only when its end record is present and its steps are all there
(t = 0..n-1, vectors of the right length); everything else is reported, never returned, and
episodes the summary counts but no record names are listed as lost without an id.
"""

from __future__ import annotations

import mmap
import struct
from collections import defaultdict
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import numpy as np
from google.protobuf.message import DecodeError
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Message, Metadata

from ..base.errors import LogFormatError
from .metadata import RecordingMetadata
from .recovery import MAGIC, MAX_METADATA_BYTES, RECORD_HEAD, ScanResult, Walker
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

_U16 = struct.Struct("<H")


@dataclass(frozen=True)
class LostEpisode:
    episode_id: int | None  # None: the file's summary counts it, but none of its records survive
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
    unverified_chunks: int = 0  # chunks with CRC 0: read, but nothing vouches for their bytes
    # True when the file's summary gave message counts to check the lost list against; False
    # (a file cut short or killed before its summary) means episodes after unreadable bytes
    # could exist that nothing names.
    counted: bool = False
    gaps: int = 0  # places inside the file skipped as unreadable, reading going on after them

    @property
    def loss_uncounted(self) -> bool:
        """No summary counts the episodes and the reading cannot vouch it saw them all: bytes
        inside the file were skipped, or the file ends without its footer (a killed recording
        or a cut file; the writer marks a clean close only by the summary and footer, so even
        a cut exactly between two episodes may have lost the ones after it). Episodes may be
        lost that no record names, how many cannot be known."""
        return not self.counted and (self.gaps > 0 or not self.footer_found)

    @property
    def intact(self) -> bool:
        return (
            self.footer_found and not self.problems and not self.lost and not self.unverified_chunks
        )

    def to_dict(self) -> dict:
        return {
            "path": self.path,
            "intact": self.intact,
            "footer_found": self.footer_found,
            "counted": self.counted,
            "loss_uncounted": self.loss_uncounted,
            "unverified_chunks": self.unverified_chunks,
            "gaps": self.gaps,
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
    reset: np.ndarray  # (episodes,) str: how each started beyond its seed (JSON; "" for none)


class _RawFile:
    """Everything decoded from one file before episodes are assembled."""

    def __init__(self) -> None:
        self.topics: dict[int, str] = {}
        self.metadata: dict[str, str] | None = None
        self.oversized_metadata = 0  # the bytes of a metadata record too large to read
        self.starts: list[int] = []
        self.resets: dict[int, str] = {}  # EpisodeStart.reset by episode id (1.1 and later)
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
                start = EpisodeStart.FromString(data)
                self.starts.append(start.episode_id)
                if start.reset:
                    self.resets[int(start.episode_id)] = start.reset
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
            opcode, length = RECORD_HEAD.unpack_from(data, position)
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
    raw, report = _RawFile(), FileReport(str(path))
    with open(path, "rb") as stream:
        if stream.read(len(MAGIC)) != MAGIC:
            raise LogFormatError(f"{path}: not an MCAP file (bad magic bytes)")
        # Mapped, not read: only the records being decoded are copied into memory.
        with mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as data:
            scan = Walker(data, raw, report.problems).run()
    report.footer_found = scan.footer_found
    report.unverified_chunks = scan.unverified_chunks
    report.gaps = scan.gaps
    if scan.unverified_chunks:
        report.problems.append(
            f"{scan.unverified_chunks} chunk(s) carry no CRC: their episodes are unverified"
        )
    raw.route_late_messages()
    if raw.metadata is None and raw.oversized_metadata:
        raise LogFormatError(
            f"{path}: its metadata record is {raw.oversized_metadata} bytes, over the "
            f"{MAX_METADATA_BYTES >> 20} MiB limit (not a log this tool wrote, or altered)"
        )
    if raw.metadata is None:
        raise LogFormatError(
            f"{path}: no smarla recording metadata (not a smarla log, or "
            "damaged before its metadata)"
        )
    metadata = RecordingMetadata.from_record(raw.metadata, str(path))
    if raw.undecodable:
        report.problems.append(f"{raw.undecodable} message(s) failed protobuf decoding")
    _count_unnamed_losses(raw, scan, report)  # before _assemble, which drops oversized ids
    columns = _assemble(raw, metadata, report)
    report.episodes = len(columns.episode_id)
    report.steps = int(columns.offsets[-1])
    return metadata, columns, report


INT64_MAX = 2**63 - 1


def _drop_oversized_ids(raw: _RawFile, report: FileReport) -> None:
    """Episodes whose id or seed does not fit int64 (uint64 in the schema; no smarla recorder
    writes them) are listed as lost rather than overflowing every array they would enter."""
    ids = set(raw.step_ids) | set(raw.starts) | {end.episode_id for end in raw.ends}
    oversized = {i for i in ids if i > INT64_MAX}
    oversized |= {end.episode_id for end in raw.ends if end.seed > INT64_MAX}
    if not oversized:
        return
    for eid in sorted(oversized):
        steps = sum(1 for i in raw.step_ids if i == eid)
        report.lost.append(LostEpisode(eid, "episode id or seed above 2^63-1", steps))
    raw.step_ids = [-1 if i in oversized else i for i in raw.step_ids]
    raw.starts = [i for i in raw.starts if i not in oversized]
    raw.ends = [end for end in raw.ends if end.episode_id not in oversized]


def _assemble(raw: _RawFile, meta: RecordingMetadata, report: FileReport) -> EpisodeColumns:
    _drop_oversized_ids(raw, report)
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
        if eid not in ended and eid >= 0:  # -1: steps of an oversized id, listed already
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
        reset=np.array([raw.resets.get(int(e.episode_id), "") for e in kept_ends], dtype=str),
    )


def _count_unnamed_losses(raw: _RawFile, scan: ScanResult, report: FileReport) -> None:
    """Episodes the summary's message counts show but no surviving record names: listed as
    lost without an id. Without counts, damage that stopped the reading leaves a problem
    saying what was not read, and `counted` stays False."""
    if scan.summary is None:
        return
    starts = scan.summary.count_of(TOPIC_EPISODE_START)
    ends = scan.summary.count_of(TOPIC_EPISODE_END)
    if starts is None or ends is None:
        return
    report.counted = True
    if ends <= len(raw.ends) and starts <= len(raw.starts):
        return  # every counted record was read (the normal file): no id sets to build
    with_end = {int(e.episode_id) for e in raw.ends}
    with_start = set(raw.starts)
    named = with_end | with_start | set(raw.step_ids)
    # A missing end (start) record whose episode another record names is listed already.
    unnamed = max(
        ends - len(raw.ends) - len(named - with_end),
        starts - len(raw.starts) - len(named - with_start),
        0,
    )
    for _ in range(unnamed):
        report.lost.append(
            LostEpisode(None, "counted by the file's summary, but its records are unreadable", 0)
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


__all__ = ["EpisodeColumns", "FileReport", "LostEpisode", "read_log"]
