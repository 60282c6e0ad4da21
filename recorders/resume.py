"""Resuming a recording: the shard files an earlier, killed run left complete are kept.

A shard is kept only when its file is exactly what recording it again would write, save for
timing: intact (footer, summary, every CRC), the same metadata record (case, env config, agent
digest, library versions; its start aside: the run takes the kept files' start, so the whole
recording keeps one), episodes with exactly the shard's seeds, and a scene and the Foxglove
channels iff the run would log them. Anything else (a file cut by the kill, another agent,
another gymnasium) is recorded again. Start-state recordings cannot be checked this way (the
file does not say which start an episode used), so they are not resumable.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from mcap.reader import make_reader

from smarla_logs.base.errors import LogFormatError
from smarla_logs.logformat import RecordingMetadata, read_log
from smarla_logs.logformat.metadata import DIGEST_KEY
from smarla_logs.logformat.schema import TOPIC_SCENE_FRAMES, TOPIC_VALUES

if TYPE_CHECKING:
    from .recorder import Shard


def _comparable(metadata: RecordingMetadata) -> dict[str, str]:
    """The record but its digest and start: a resumed run adopts the kept files' start."""
    record = metadata.to_record()
    return {key: value for key, value in record.items() if key not in (DIGEST_KEY, "start_time_ns")}


def _topics(path) -> set[str]:
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    return set() if summary is None else {c.topic for c in summary.channels.values()}


def complete_shard(
    shard: Shard, expected: RecordingMetadata, logs_scene: bool, start_ns: int | None = None
):
    """(the unsafe flags of the shard's episodes in seed order, the file's start) when its
    file can be kept, else None; `start_ns`: the start other kept files have, which this one
    must share."""
    if not shard.path.is_file():
        return None
    try:
        metadata, columns, report = read_log(shard.path)
        if not report.intact or _comparable(metadata) != _comparable(expected):
            return None
        if start_ns is not None and metadata.start_time_ns != start_ns:
            return None
        seeds = np.arange(shard.first_seed, shard.first_seed + shard.n_episodes)
        order = np.argsort(columns.seed, kind="stable")
        if not np.array_equal(columns.seed[order], seeds):
            return None
        topics = _topics(shard.path)  # the scene, and the Foxglove channels (with any scene)
        if (TOPIC_SCENE_FRAMES in topics) != logs_scene or (
            TOPIC_VALUES in topics
        ) != shard.logs_foxglove:
            return None
    except (LogFormatError, OSError, ValueError):  # unreadable: record it again
        return None
    return columns.unsafe[order], metadata.start_time_ns
