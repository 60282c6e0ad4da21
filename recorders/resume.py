"""Resuming a recording: the shard files an earlier, killed run left complete are kept.

A shard is kept only when its file is exactly what recording it again would write, save for
timing: intact (footer, summary, every CRC), the same metadata record (case, env config, agent
digest, library versions), episodes with exactly the shard's seeds, and a scene iff the run
would log one. Anything else (a file cut by the kill, another agent, another gymnasium) is
recorded again. Start-state recordings cannot be checked this way (the file does not say which
start an episode used), so they are not resumable.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from mcap.reader import make_reader

from smarla_logs.errors import LogFormatError
from smarla_logs.logformat import RecordingMetadata, read_log
from smarla_logs.logformat.metadata import DIGEST_KEY
from smarla_logs.logformat.schema import TOPIC_SCENE_FRAMES

if TYPE_CHECKING:
    from .recorder import Shard


def _comparable(metadata: RecordingMetadata) -> dict[str, str]:
    return {key: value for key, value in metadata.to_record().items() if key != DIGEST_KEY}


def _has_scene_channel(path) -> bool:
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    return summary is not None and any(
        channel.topic == TOPIC_SCENE_FRAMES for channel in summary.channels.values()
    )


def complete_shard(shard: Shard, expected: RecordingMetadata, logs_scene: bool):
    """The unsafe flags of the shard's episodes (seed order) when its file can be kept, else
    None."""
    if not shard.path.is_file():
        return None
    try:
        metadata, columns, report = read_log(shard.path)
        if not report.intact or _comparable(metadata) != _comparable(expected):
            return None
        seeds = np.arange(shard.first_seed, shard.first_seed + shard.n_episodes)
        order = np.argsort(columns.seed, kind="stable")
        if not np.array_equal(columns.seed[order], seeds):
            return None
        if _has_scene_channel(shard.path) != logs_scene:
            return None
    except (LogFormatError, OSError, ValueError):  # unreadable: record it again
        return None
    return columns.unsafe[order]
