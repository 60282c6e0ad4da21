"""Many messages of one channel into an mcap Writer's open chunk at once.

`Writer.add_message` is pure Python and costs ~3-6 us a message (a dataclass, six struct packs,
a seek, statistics), about as much as a classic-control env's whole step. `add_messages` adds
an episode's messages with one struct pack and one buffer write each, updating the chunk's
message index (written at the chunk's end with one pack) and the file's statistics as
`add_message` would: the file is byte for byte what calling `add_message` per message writes
(tests/test_logformat.py checks it). It reaches into the Writer's private state (mcap 1.5 and
1.6, the range pyproject.toml allows); where that state is missing, it calls `add_message`
per message.
"""

from __future__ import annotations

import struct

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

_HEADER = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish time
_FIELDS = _HEADER.size - 9  # the message's own fields before its data


def add_messages(writer: Writer, channel_id: int, log_times: list[int], payloads: list[bytes]):
    """Adds payloads[i] at log_times[i] (also its publish time, sequence 0), in order."""
    chunk = getattr(writer, "_Writer__chunk_builder", None)
    statistics = getattr(writer, "_Writer__statistics", None)
    chunk_size = getattr(writer, "_Writer__chunk_size", None)
    finalize = getattr(writer, "_Writer__finalize_chunk", None)
    if chunk is None or statistics is None or chunk_size is None or finalize is None:
        for log_time, data in zip(log_times, payloads, strict=True):
            writer.add_message(channel_id, log_time, data, log_time)
        return
    if len(log_times) != len(payloads):
        raise ValueError("add_messages: as many log times as payloads")
    start = 0
    while start < len(payloads):
        start = _add_to_chunk(
            chunk, chunk_size, channel_id, log_times, payloads=payloads, start=start
        )
        if chunk.count > chunk_size:  # add_message finishes a chunk once it passes the size
            finalize()
    _count(statistics, channel_id, log_times)


def _add_to_chunk(chunk, chunk_size, channel_id, log_times, *, payloads, start) -> int:
    """Adds payloads from `start` until the chunk passes its size; returns the next index."""
    pack, parts = _HEADER.pack, []
    index = chunk.message_indices.get(channel_id)
    if index is None:
        index = chunk.message_indices[channel_id] = _PackedIndex(channel_id=channel_id, records=[])
    records = index.records
    offset = chunk.count
    stop = start
    while stop < len(payloads):
        log_time, data = log_times[stop], payloads[stop]
        records.append((log_time, offset))
        parts.append(pack(Opcode.MESSAGE, _FIELDS + len(data), channel_id, 0, log_time, log_time))
        parts.append(data)
        offset += _HEADER.size + len(data)
        stop += 1
        if offset > chunk_size:
            break
    added = log_times[start:stop]
    if chunk.num_messages == 0:
        chunk.message_start_time = min(added)
    else:
        chunk.message_start_time = min(chunk.message_start_time, min(added))
    chunk.message_end_time = max(chunk.message_end_time, max(added))
    chunk.num_messages += stop - start
    chunk.record_writer.write(b"".join(parts))
    return stop


class _PackedIndex(MessageIndex):
    """A chunk's message index written with one struct pack for all its entries (mcap packs
    two numbers at a time: ~0.8 us per message at each chunk's end); the same bytes."""

    def write(self, stream) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        flat = [number for record in self.records for number in record]
        stream.write(struct.pack(f"<{len(flat)}Q", *flat))
        stream.finish_record()


def _count(statistics, channel_id: int, log_times: list[int]) -> None:
    if not log_times:
        return
    if statistics.message_count == 0:
        statistics.message_start_time = min(log_times)
    else:
        statistics.message_start_time = min(statistics.message_start_time, min(log_times))
    statistics.message_end_time = max(statistics.message_end_time, max(log_times))
    statistics.channel_message_counts[channel_id] += len(log_times)
    statistics.message_count += len(log_times)
