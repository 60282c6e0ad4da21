"""Walks an MCAP file's records, recovering everything the file still holds.

Two passes, so that one damaged record never hides what follows it:
1. A walk from the start, record by record (opcode, u64 length, body). A record that cannot be
   read where the walk expects one (a length past the end, an unknown layout) sends the walk
   looking for the next chunk that decompresses and checks out, from the next byte on: a bit
   flipped in a length field costs that record, not the rest of the file.
2. When the file's summary is readable (footer at the end, summary CRC right), every chunk its
   chunk indexes name that the walk did not read is read at its offset, and the summary's
   message counts say how many episodes the file holds, so episodes whose every record is gone
   are still counted as lost.

Chunks: zstd, lz4 or none, a declared size over MAX_CHUNK_BYTES refused before anything is
decompressed, and decompression stopped one byte past the declared size, so memory follows the
legitimate size whatever the compressed bytes say. Time is bounded too: the work of reading a
file follows the bytes its chunks decompress to, so a file may decompress to at most
MAX_EXPANSION times its own size (EXPANSION_FLOOR for a small one), counted before each chunk
is decompressed, whether it then checks out or not: a chunk past that budget is refused, never
decompressed (a 327 KB file whose one chunk held 64 MiB of records, CRC right, took 34 s a
read). A chunk with CRC 0 (allowed by the spec) is read but counted as unverified.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    Footer,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)

from ..base.errors import LogFormatError
from .metadata import MAX_RECORD_BYTES as MAX_METADATA_BYTES

MAGIC = b"\x89MCAP0\r\n"
MAX_CHUNK_BYTES = 256 << 20  # the writer closes a chunk per episode; 4 MiB is a long one
# Decompressed bytes a file may expand to, per byte of the file: the shipped cases' logs expand
# 1.7-3.4 times (a chunk at most 6.7 times; constant states and Q-values, 3.7 and 12), so 32 is
# ten times the largest seen, and a file under 256 KiB may expand to EXPANSION_FLOOR whatever
# its size. A read costs about 0.1 s per MiB of records: a file costs at most ~3 s per MiB.
MAX_EXPANSION = 32
EXPANSION_FLOOR = 8 << 20
RECORD_HEAD = struct.Struct("<BQ")  # every MCAP record: opcode, u64 body length
_CHUNK_FIXED = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_FOOTER = struct.Struct("<BQQQI")  # opcode, length 20, summary start, summary offset start, crc
_COMPRESSIONS = ("", "zstd", "lz4")
_MIN_CHUNK_BODY = _CHUNK_FIXED.size + 8

# What a damaged record can raise while being parsed or decompressed: all mean "bad data here".
DAMAGE = (
    LogFormatError,
    McapError,
    struct.error,
    zstandard.ZstdError,
    RuntimeError,  # lz4.frame's error type
    zlib.error,
    ValueError,
    EOFError,
    KeyError,
    UnicodeDecodeError,
    IndexError,
    OverflowError,
    MemoryError,
)


class ChunkDataError(LogFormatError):
    """A chunk record that parses but whose data does not decompress or check out."""


@dataclass
class ChunkRecord:
    start_time: int
    end_time: int
    uncompressed_size: int
    crc: int
    compression: str
    data: bytes


@dataclass
class Summary:
    """What a readable summary section says."""

    chunk_offsets: list[int] = field(default_factory=list)
    channels: dict[int, str] = field(default_factory=dict)
    message_counts: dict[int, int] | None = None  # per channel id; None without statistics
    metadata_offsets: list[int] = field(default_factory=list)

    def count_of(self, topic: str) -> int | None:
        if self.message_counts is None:
            return None
        return sum(n for cid, n in self.message_counts.items() if self.channels.get(cid) == topic)


@dataclass
class ScanResult:
    footer_found: bool = False
    summary: Summary | None = None
    unverified_chunks: int = 0
    # Places inside the file where bytes were skipped and reading went on after them (a corrupt
    # chunk, a resync): whole episodes may have been there. A file that just ends early has
    # none (what a killed recording leaves).
    gaps: int = 0


def parse_chunk(body: bytes) -> ChunkRecord:
    """A Chunk record's body, every length checked against the body (mcap's own parser accepts
    short reads)."""
    if len(body) < _MIN_CHUNK_BODY:
        raise LogFormatError("chunk record too short")
    start, end, size, crc, name_length = _CHUNK_FIXED.unpack_from(body, 0)
    at = _CHUNK_FIXED.size
    if name_length > 16 or at + name_length + 8 > len(body):
        raise LogFormatError("chunk header is damaged")
    compression = body[at : at + name_length].decode("ascii")
    at += name_length
    (data_length,) = struct.unpack_from("<Q", body, at)
    at += 8
    if at + data_length != len(body):
        raise LogFormatError("chunk data length does not match its record")
    if compression not in _COMPRESSIONS:
        raise LogFormatError(f"unsupported chunk compression {compression!r}")
    return ChunkRecord(start, end, size, crc, compression, body[at:])


def chunk_data(chunk: ChunkRecord) -> bytes:
    """The chunk's records, decompressed with memory bounded by its declared size."""
    declared = chunk.uncompressed_size
    if declared > MAX_CHUNK_BYTES:
        raise LogFormatError(
            f"chunk declares {declared} bytes, over the {MAX_CHUNK_BYTES >> 20} MiB limit"
        )
    if chunk.compression == "zstd":
        reader = zstandard.ZstdDecompressor().stream_reader(BytesIO(chunk.data))
        parts, total = [], 0
        while total <= declared:
            part = reader.read(declared + 1 - total)
            if not part:
                break
            parts.append(part)
            total += len(part)
        data = b"".join(parts)
    elif chunk.compression == "lz4":
        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=declared + 1)
    else:
        data = chunk.data
    if len(data) != declared:
        raise LogFormatError("chunk size does not match its header")
    if chunk.crc and zlib.crc32(data) != chunk.crc:
        raise LogFormatError("chunk CRC mismatch")
    return data


def _read(record_class, body: bytes):
    """A record through mcap's parser, refused unless it consumes its body exactly."""
    stream = ReadDataStream(BytesIO(body))
    # Message.read needs the body length (its data runs to the end of the record).
    if record_class is Message:
        record = Message.read(stream, len(body))
    else:
        record = record_class.read(stream)
    if stream.count != len(body):
        raise LogFormatError(f"{record_class.__name__} record has the wrong length")
    return record


class Walker:
    """Pass 1 and pass 2 over the bytes of one file, feeding `sink` (reader._RawFile):
    sink.add_record(Channel | Message | Metadata) and sink.add_chunk_data(bytes)."""

    def __init__(self, data, sink, problems: list[str]):
        self.data = data
        self.sink = sink
        self.problems = problems
        self.result = ScanResult()
        self.chunk_offsets_read: set[int] = set()
        self.chunks_seen: set[tuple] = set()
        # What every chunk decompression tried so far may cost, and what the file allows.
        self.expanded = 0
        self.expansion_budget = max(EXPANSION_FLOOR, MAX_EXPANSION * len(data))

    def _decompressed(self, chunk: ChunkRecord) -> bytes:
        """chunk_data(chunk), its declared size counted against the file's budget first: a
        chunk that would pass it is refused before any byte is decompressed."""
        declared = chunk.uncompressed_size
        if chunk.compression and declared <= MAX_CHUNK_BYTES:  # a larger one: chunk_data's
            if self.expanded + declared > self.expansion_budget:
                raise LogFormatError(
                    f"chunk declares {declared} bytes: with the {self.expanded} its file's "
                    f"other chunks took, more than {MAX_EXPANSION} times the file's "
                    f"{len(self.data)} bytes (a decompression bomb?); not decompressed"
                )
            self.expanded += declared
        return chunk_data(chunk)

    def run(self) -> ScanResult:
        # To the end of the file, not to where the footer says the summary starts: a chunk
        # inserted or a footer damaged would move that. Summary records are skipped anyway.
        reached_footer = self._walk(len(MAGIC), len(self.data))
        summary = self._summary()
        if not reached_footer:
            self.problems.append(
                f"no footer: the file ends at byte {len(self.data)} (a killed recording, or a "
                "cut file?); whatever followed is unknown"
            )
        elif not self.result.footer_found:
            self.problems.append("the footer is damaged; the file's summary is not used")
        if summary is not None:
            self.result.summary = summary
            self._read_indexed(summary)
        return self.result

    # -- pass 1 ---------------------------------------------------------------------------
    def _walk(self, position: int, end: int) -> bool:
        """True when the walk reached the footer record."""
        data = self.data
        while position < end:
            if end - position < RECORD_HEAD.size:
                self.problems.append(f"file ends inside a record at byte {position}")
                return False
            opcode, length = RECORD_HEAD.unpack_from(data, position)
            body_start = position + RECORD_HEAD.size
            body_end = body_start + length
            if body_end > end:
                position = self._resync(position, end, "a record runs past the end")
                continue
            if opcode == Opcode.FOOTER:
                return True
            if opcode == Opcode.METADATA and length > MAX_METADATA_BYTES:
                self._oversized_metadata(position, length)
                position = body_end
                continue
            try:
                self._take(opcode, position, data[body_start:body_end])
            except ChunkDataError as exc:  # the record's frame is sound, its contents are not
                self.problems.append(f"corrupt chunk at byte {position} skipped: {exc}")
                self.result.gaps += 1
            except DAMAGE as exc:  # the frame itself is suspect: its length cannot be trusted
                position = self._resync(position, end, f"unreadable record ({exc})")
                continue
            position = body_end
        return False

    def _take(self, opcode: int, position: int, body: bytes) -> None:
        if opcode == Opcode.CHUNK:
            chunk = parse_chunk(body)
            self.chunk_offsets_read.add(position)
            self._take_chunk(chunk)
        elif opcode == Opcode.CHANNEL:
            self.sink.add_record(_read(Channel, body))
        elif opcode == Opcode.MESSAGE:
            self.sink.add_record(_read(Message, body))
        elif opcode == Opcode.METADATA:
            self.sink.add_record(_read(Metadata, body))
        elif opcode == Opcode.SCHEMA and getattr(self.sink, "wants_schemas", False):
            self.sink.add_record(_read(Schema, body))
        # Everything else (header, schema, indexes, statistics, attachments, records of a
        # later MCAP version) says nothing about episodes: skipped, as the spec asks.

    def _oversized_metadata(self, position: int, length: int) -> None:
        """Noted for the sink (the reader refuses a file whose recording metadata is one)."""
        self.problems.append(
            f"a metadata record of {length} bytes at byte {position}, over the "
            f"{MAX_METADATA_BYTES >> 20} MiB limit, not read"
        )
        if hasattr(self.sink, "oversized_metadata"):
            self.sink.oversized_metadata = length

    def _take_chunk(self, chunk: ChunkRecord) -> None:
        identity = (chunk.crc, chunk.start_time, chunk.end_time, hash(chunk.data))
        if identity in self.chunks_seen:  # a byte-identical copy adds nothing
            self.problems.append("duplicate chunk skipped")
            return
        try:
            data = self._decompressed(chunk)
        except DAMAGE as exc:
            raise ChunkDataError(str(exc)) from None
        self.chunks_seen.add(identity)
        if not chunk.crc:
            self.result.unverified_chunks += 1
        self.sink.add_chunk_data(data)

    def _resync(self, position: int, end: int, why: str) -> int:
        """The offset of the next chunk after `position` that reads whole, else `end`."""
        data = self.data
        candidate = position + 1
        while True:
            candidate = data.find(b"\x06", candidate, end)
            if candidate < 0:
                self.problems.append(f"{why} at byte {position}; nothing readable after it")
                self.result.gaps += 1  # the bytes to the end skipped, whatever they held
                return end
            if end - candidate >= RECORD_HEAD.size + _MIN_CHUNK_BODY:
                _, length = RECORD_HEAD.unpack_from(data, candidate)
                body_start = candidate + RECORD_HEAD.size
                if body_start + length <= end:
                    try:
                        chunk = parse_chunk(data[body_start : body_start + length])
                        self._decompressed(chunk)
                    except DAMAGE:
                        pass
                    else:
                        self.problems.append(
                            f"{why} at byte {position}; reading resumed at byte {candidate}"
                        )
                        self.result.gaps += 1
                        return candidate
            candidate += 1

    # -- pass 2 ---------------------------------------------------------------------------
    def _footer(self) -> Footer | None:
        data = self.data
        at = len(data) - len(MAGIC) - _FOOTER.size
        if at < len(MAGIC) or data[len(data) - len(MAGIC) :] != MAGIC:
            return None
        opcode, length, summary_start, offset_start, crc = _FOOTER.unpack_from(data, at)
        if opcode != Opcode.FOOTER or length != _FOOTER.size - RECORD_HEAD.size:
            return None
        if summary_start > at or offset_start > at:
            return None
        self.result.footer_found = True
        return Footer(summary_start, offset_start, crc)

    def _summary(self) -> Summary | None:
        footer = self._footer()
        if footer is None or not footer.summary_start:
            return None
        data = self.data
        footer_at = len(data) - len(MAGIC) - _FOOTER.size
        # The CRC covers the summary through the footer's summary_offset_start field.
        covered = data[footer.summary_start : footer_at + RECORD_HEAD.size + 16]
        if footer.summary_crc and zlib.crc32(covered) != footer.summary_crc:
            self.problems.append("the file's summary is damaged (CRC mismatch); not used")
            return None
        summary = Summary()
        position = footer.summary_start
        try:
            while position < footer_at:
                opcode, length = RECORD_HEAD.unpack_from(data, position)
                body = data[position + RECORD_HEAD.size : position + RECORD_HEAD.size + length]
                if len(body) != length:
                    raise LogFormatError("summary record runs past the footer")
                if opcode == Opcode.CHUNK_INDEX:
                    summary.chunk_offsets.append(_read(ChunkIndex, body).chunk_start_offset)
                elif opcode == Opcode.CHANNEL:
                    channel = _read(Channel, body)
                    summary.channels[channel.id] = channel.topic
                elif opcode == Opcode.STATISTICS:
                    summary.message_counts = dict(_read(Statistics, body).channel_message_counts)
                elif opcode == Opcode.METADATA_INDEX:
                    summary.metadata_offsets.append(_read(MetadataIndex, body).offset)
                position += RECORD_HEAD.size + length
        except DAMAGE as exc:
            self.problems.append(f"the file's summary is unreadable ({exc}); not used")
            return None
        return summary

    def _read_indexed(self, summary: Summary) -> None:
        """Chunks (and metadata) the summary names at offsets the walk did not read."""
        for channel_id, topic in summary.channels.items():
            self.sink.add_record(
                Channel(id=channel_id, topic=topic, message_encoding="", metadata={}, schema_id=0)
            )
        recovered = []
        for offset in summary.chunk_offsets:
            if offset in self.chunk_offsets_read:
                continue
            try:
                chunk = parse_chunk(self._body_at(offset, Opcode.CHUNK))
                self.chunk_offsets_read.add(offset)
                self._take_chunk(chunk)
            except DAMAGE as exc:
                self.problems.append(f"chunk at byte {offset} (from the summary) unreadable: {exc}")
                continue
            recovered.append(offset)
        if recovered:
            self.problems.append(
                f"{len(recovered)} chunk(s) the walk could not reach read through the summary "
                f"(bytes {recovered[0]}-{recovered[-1]})"
            )
        if getattr(self.sink, "metadata", None) is None:
            for offset in summary.metadata_offsets:
                try:
                    self.sink.add_record(_read(Metadata, self._body_at(offset, Opcode.METADATA)))
                except DAMAGE:
                    continue

    def _body_at(self, offset: int, opcode: int) -> bytes:
        if offset + RECORD_HEAD.size > len(self.data):
            raise LogFormatError("offset past the end of the file")
        found, length = RECORD_HEAD.unpack_from(self.data, offset)
        if found != opcode:
            raise LogFormatError(f"no record of the expected kind at byte {offset}")
        if opcode == Opcode.METADATA and length > MAX_METADATA_BYTES:
            self._oversized_metadata(offset, length)
            raise LogFormatError("metadata record over the limit")
        body = self.data[offset + RECORD_HEAD.size : offset + RECORD_HEAD.size + length]
        if len(body) != length:
            raise LogFormatError("record runs past the end of the file")
        return body
