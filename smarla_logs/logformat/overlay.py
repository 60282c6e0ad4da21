"""The replay overlay: a replay's per-step risk as an MCAP file on the source logs' own times.

Opened together with its log (Foxglove merges files by time), the risk plays beside the scene:
per step `/smarla/risk` (smarla.v1.Risk: the rule's statistic and its threshold, P, the alarm,
at the time and episode id of the source step), and per episode its first alarm as a
`foxglove.Log` line on `/smarla/alarm`. A metadata record `smarla.overlay` says what made it;
it holds no smarla.recording record, so no reader takes it for a log.
"""

from __future__ import annotations

import io
from typing import BinaryIO

import numpy as np
import pandas as pd
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.writer import CompressionType, Writer

from .batch import add_messages
from .foxglove_channels import descriptor_set
from .layout import TOPIC_ALARM
from .schema import PROFILE, TOPIC_RISK, Risk, schema_data

OVERLAY_METADATA = "smarla.overlay"
_NS = 1_000_000_000


def overlay_bytes(risk: pd.DataFrame, log_times: np.ndarray, **keywords) -> bytes:
    """The overlay file's bytes (write_overlay's arguments but the stream)."""
    stream = io.BytesIO()
    write_overlay(stream, risk, log_times, **keywords)
    return stream.getvalue()


def write_overlay(
    stream: BinaryIO,
    risk: pd.DataFrame,
    log_times: np.ndarray,
    *,
    statistic: str,
    threshold: float,
    about: dict[str, str],
) -> None:
    """`risk`: the replay's per-step frame (episode_id, t, p, score, alarm, unsafe), one row
    per step; `log_times[i]`: the source log's time of row i's step (timeline.times_of);
    `about`: what made the overlay (the monitor, its rule, the source files), as strings."""
    if len(log_times) != len(risk):
        raise ValueError("write_overlay: one log time per step of the risk frame")
    order = np.argsort(np.asarray(log_times, dtype=np.uint64), kind="stable")
    times = np.asarray(log_times, dtype=np.uint64)[order].tolist()
    columns = {
        name: risk[name].to_numpy()[order].tolist()
        for name in ("episode_id", "t", "p", "score", "alarm", "unsafe")
    }
    mcap = Writer(stream, chunk_size=4 << 20, compression=CompressionType.ZSTD)
    mcap.start(profile=PROFILE, library="smarla-logs")
    risk_channel = mcap.register_channel(
        topic=TOPIC_RISK,
        message_encoding="protobuf",
        schema_id=mcap.register_schema(
            name=Risk.DESCRIPTOR.full_name, encoding="protobuf", data=schema_data()
        ),
    )
    alarm_channel = mcap.register_channel(
        topic=TOPIC_ALARM,
        message_encoding="protobuf",
        schema_id=mcap.register_schema(
            name=Log.DESCRIPTOR.full_name,
            encoding="protobuf",
            data=descriptor_set(Log.DESCRIPTOR),
        ),
    )
    mcap.add_metadata(OVERLAY_METADATA, dict(about))
    message, payloads = Risk(statistic=statistic, threshold=float(threshold)), []
    alarmed: set[int] = set()
    alarm_times, alarm_payloads = [], []
    for i, time_ns in enumerate(times):
        episode_id = int(columns["episode_id"][i])
        message.episode_id, message.t = episode_id, int(columns["t"][i])
        message.score, message.p = float(columns["score"][i]), float(columns["p"][i])
        message.alarm, message.unsafe = bool(columns["alarm"][i]), bool(columns["unsafe"][i])
        payloads.append(message.SerializeToString())
        if message.alarm and episode_id not in alarmed:
            alarmed.add(episode_id)
            line = Log(
                level=Log.WARNING,
                name="smarla",
                message=(
                    f"episode {episode_id}: alarm at step {message.t} ({statistic} "
                    f"{message.score:.4g}, threshold {threshold:.4g})"
                ),
            )
            line.timestamp.seconds, line.timestamp.nanos = divmod(int(time_ns), _NS)
            alarm_times.append(int(time_ns))
            alarm_payloads.append(line.SerializeToString())
    add_messages(mcap, risk_channel, [int(t) for t in times], payloads)
    add_messages(mcap, alarm_channel, alarm_times, alarm_payloads)
    mcap.finish()
