"""LogWriter: the one way episodes get into a smarla MCAP log.

Crash safety: the MCAP writer keeps the open chunk in memory, so we flush (finish the chunk)
right after each episode starts and ends. A process killed mid-run therefore leaves on disk every
finished episode plus the start record of the one in flight, which lets readers name what was lost.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from .metadata import RecordingMetadata
from .schema import (
    METADATA_NAME,
    PROFILE,
    TOPIC_EPISODE_END,
    TOPIC_EPISODE_START,
    TOPIC_STEP,
    TOPIC_VEHICLES,
    EpisodeEnd,
    EpisodeStart,
    Step,
    Vehicles,
    schema_data,
)

_NS = 1_000_000_000
# Idle simulated time between two episodes on the file's timeline.
_EPISODE_GAP_NS = _NS


class LogWriter:
    """Writes one MCAP log file. Use as a context manager; call begin/step/end per episode."""

    def __init__(self, path: str | Path, metadata: RecordingMetadata, with_vehicles: bool = False):
        self.path = Path(path)
        self.metadata = metadata
        self._stream = open(self.path, "wb")
        # Chunks are finished per episode anyway; the size bound only splits very long episodes.
        self._mcap = Writer(self._stream, chunk_size=4 << 20, compression=CompressionType.ZSTD)
        self._mcap.start(profile=PROFILE, library="smarla-logs")
        data = schema_data()
        self._channels: dict[str, int] = {}
        for topic, message in ((TOPIC_EPISODE_START, EpisodeStart), (TOPIC_STEP, Step),
                               (TOPIC_EPISODE_END, EpisodeEnd), (TOPIC_VEHICLES, Vehicles)):
            if topic == TOPIC_VEHICLES and not with_vehicles:
                continue
            schema_id = self._mcap.register_schema(
                name=message.DESCRIPTOR.full_name, encoding="protobuf", data=data
            )
            self._channels[topic] = self._mcap.register_channel(
                topic=topic, message_encoding="protobuf", schema_id=schema_id
            )
        self._mcap.add_metadata(METADATA_NAME, metadata.to_record())
        self._mcap.flush()
        self._step_ns = int(round(metadata.step_seconds * _NS))
        self._clock_ns = 0
        self._episode_id: int | None = None
        self._seed = 0
        self._steps = 0
        self._closed = False

    # -- episodes -------------------------------------------------------------------------
    def begin_episode(self, episode_id: int, seed: int) -> None:
        if self._episode_id is not None:
            raise RuntimeError("begin_episode while an episode is open")
        self._episode_id, self._seed, self._steps = int(episode_id), int(seed), 0
        self._add(TOPIC_EPISODE_START, EpisodeStart(episode_id=episode_id, seed=seed))
        self._mcap.flush()

    def write_step(self, t: int, state: np.ndarray, action: int, q_values: np.ndarray,
                   reward: float) -> None:
        if len(q_values) != self.metadata.n_actions:
            raise ValueError(f"Q-vector of length {len(q_values)}, expected "
                             f"{self.metadata.n_actions}")
        message = Step(episode_id=self._episode_id, t=t, state=state.tolist(), action=action,
                       q_values=q_values.tolist(), reward=reward)
        self._add(TOPIC_STEP, message)
        self._steps += 1

    def write_vehicles(self, t: int, vehicles: dict[str, np.ndarray]) -> None:
        message = Vehicles(episode_id=self._episode_id, t=t,
                           **{key: value.tolist() for key, value in vehicles.items()})
        self._add(TOPIC_VEHICLES, message)

    def end_episode(self, unsafe: bool, termination: str, episode_return: float,
                    final_state: np.ndarray) -> None:
        message = EpisodeEnd(
            episode_id=self._episode_id, length=self._steps, unsafe=unsafe,
            termination=termination, episode_return=episode_return, seed=self._seed,
            final_state=final_state.tolist(),
        )
        self._add(TOPIC_EPISODE_END, message)
        self._mcap.flush()
        self._episode_id = None
        self._clock_ns += _EPISODE_GAP_NS

    def _add(self, topic: str, message) -> None:
        self._mcap.add_message(self._channels[topic], self._clock_ns,
                               message.SerializeToString(), self._clock_ns)
        if topic == TOPIC_STEP:
            self._clock_ns += self._step_ns

    # -- file -----------------------------------------------------------------------------
    def close(self) -> None:
        """Finishes the file (summary and footer). An open episode is left without its end."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
        finally:
            self._stream.close()

    def abort(self) -> None:
        """Closes the stream without a footer (after an I/O error); finished episodes stay."""
        self._closed = True
        try:
            self._stream.close()
        except OSError:
            pass

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort() if issubclass(exc_type, OSError) else self.close()
