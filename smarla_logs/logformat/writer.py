"""LogWriter: the one way episodes get into a smarla MCAP log.

Crash safety: steps are held in memory until their episode ends, then written and the chunk is
finished (flushed) at once; the start record of each episode is flushed as it begins. A process
killed mid-run therefore leaves on disk every finished episode plus the start record of the one
in flight, which lets readers name what was lost.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from . import foxglove_channels
from .batch import add_messages
from .metadata import RecordingMetadata
from .scene import EpisodeScene, SceneFrame, frames_from_message
from .schema import (
    METADATA_NAME,
    PROFILE,
    TOPIC_EPISODE_END,
    TOPIC_EPISODE_START,
    TOPIC_FOXGLOVE_SCENE,
    TOPIC_FOXGLOVE_STATIC,
    TOPIC_SCENE_FRAMES,
    TOPIC_SCENE_STATIC,
    TOPIC_STEP,
    TOPIC_VALUES,
    EpisodeEnd,
    EpisodeStart,
    Scene,
    Step,
    schema_data,
)

_NS = 1_000_000_000
# Idle simulated time between two episodes on the file's timeline.
_EPISODE_GAP_NS = _NS


@dataclass
class WholeEpisode:
    """An episode known whole before it is written (an import's, an annotation's): its start,
    its steps as arrays, its end, and the scene frames of its steps if any."""

    episode_id: int
    seed: int
    reset: str
    states: np.ndarray
    actions: np.ndarray
    q_values: np.ndarray
    rewards: np.ndarray
    unsafe: bool
    termination: str
    episode_return: float
    final_state: np.ndarray
    frames: Sequence[SceneFrame] = ()


class LogWriter:
    """Writes one MCAP log file. Use as a context manager; call begin/step/end per episode."""

    def __init__(
        self,
        path: str | Path,
        metadata: RecordingMetadata,
        static_scene: SceneFrame | None = None,
        with_scene: bool = False,
        *,
        scene_of_states: Callable[[np.ndarray], SceneFrame] | None = None,
        foxglove: bool = False,
    ):
        """static_scene: written once, after the metadata; with_scene: steps may carry frames
        (`write_scene`); scene_of_states: draws each episode's frames from its logged states
        when the episode is written (a case's `scene_of_states`; implies with_scene).
        foxglove: also the channels for Foxglove (foxglove_channels.py): the scene, if any,
        as foxglove.SceneUpdate, and each step's values by name. Messages are timed from
        metadata.start_time_ns, the recording's wall-clock start."""
        self.path = Path(path)
        self.metadata = metadata
        self._scene_of_states = scene_of_states
        with_scene = with_scene or scene_of_states is not None
        self._stream = open(self.path, "wb")
        # Chunks are finished per episode anyway; the size bound only splits very long episodes.
        self._mcap = Writer(self._stream, chunk_size=4 << 20, compression=CompressionType.ZSTD)
        self._mcap.start(profile=PROFILE, library="smarla-logs")
        data = schema_data()
        self._channels: dict[str, int] = {}
        for topic, message in (
            (TOPIC_EPISODE_START, EpisodeStart),
            (TOPIC_STEP, Step),
            (TOPIC_EPISODE_END, EpisodeEnd),
            (TOPIC_SCENE_STATIC, Scene),
            (TOPIC_SCENE_FRAMES, Scene),
        ):
            if topic == TOPIC_SCENE_STATIC and static_scene is None:
                continue
            if topic == TOPIC_SCENE_FRAMES and not with_scene:
                continue
            schema_id = self._mcap.register_schema(
                name=message.DESCRIPTOR.full_name, encoding="protobuf", data=data
            )
            self._channels[topic] = self._mcap.register_channel(
                topic=topic, message_encoding="protobuf", schema_id=schema_id
            )
        self._values = None
        if foxglove:
            self._register_foxglove(static_scene is not None, with_scene)
        self._mcap.add_metadata(METADATA_NAME, metadata.to_record())
        start = metadata.start_time_ns
        if static_scene is not None:
            self._mcap.add_message(
                self._channels[TOPIC_SCENE_STATIC],
                start,
                static_scene.to_message().SerializeToString(),
                start,
            )
            if TOPIC_FOXGLOVE_STATIC in self._channels:
                update = foxglove_channels.scene_update(
                    static_scene, foxglove_channels.STATIC_ENTITY, start
                )
                self._mcap.add_message(
                    self._channels[TOPIC_FOXGLOVE_STATIC], start, update.SerializeToString(), start
                )
        self._mcap.flush()
        self._step_ns = int(round(metadata.step_seconds * _NS))
        self._clock_ns = start
        self._episode_id: int | None = None
        self._seed = 0
        self._n_actions = metadata.n_actions
        # The open episode's steps, a list per field (scene_of_states takes the states as
        # one array), and its scene frames gathered as columns (EpisodeScene).
        self._pending = _StepColumns()
        self._scene = EpisodeScene()
        self._episode_steps = 0
        self._closed = False

    def _register_foxglove(self, static: bool, moving: bool) -> None:
        scene_schema = None
        for topic, wanted in ((TOPIC_FOXGLOVE_STATIC, static), (TOPIC_FOXGLOVE_SCENE, moving)):
            if not wanted:
                continue
            if scene_schema is None:
                scene_schema = self._mcap.register_schema(
                    name=foxglove_channels.SCENE_SCHEMA,
                    encoding="protobuf",
                    data=foxglove_channels.scene_schema_data(),
                )
            self._channels[topic] = self._mcap.register_channel(
                topic=topic, message_encoding="protobuf", schema_id=scene_schema
            )
        self._scene_updates = foxglove_channels.SceneUpdates(foxglove_channels.MOVING_ENTITY)
        self._values = foxglove_channels.NamedValues(self.metadata)
        schema_id = self._mcap.register_schema(
            name=self._values.schema_name, encoding="protobuf", data=self._values.schema_data
        )
        self._channels[TOPIC_VALUES] = self._mcap.register_channel(
            topic=TOPIC_VALUES, message_encoding="protobuf", schema_id=schema_id
        )

    # -- episodes -------------------------------------------------------------------------
    def begin_episode(self, episode_id: int, seed: int, reset: str = "") -> None:
        """reset: JSON of how the episode started beyond its seed (reset options, a state)."""
        if self._episode_id is not None:
            raise RuntimeError("begin_episode while an episode is open")
        self._episode_id, self._seed = int(episode_id), int(seed)
        self._episode_steps = 0
        self._add(TOPIC_EPISODE_START, EpisodeStart(episode_id=episode_id, seed=seed, reset=reset))
        self._mcap.flush()

    def write_step(
        self, t: int, state: np.ndarray, action: int, q_values: np.ndarray, *, reward: float
    ) -> None:
        """Buffers the step; the episode's steps are serialised together at its end, which
        keeps the agent/env loop's caches warm (nothing reaches disk before then anyway)."""
        if len(q_values) != self._n_actions:
            raise ValueError(f"Q-vector of length {len(q_values)}, expected {self._n_actions}")
        pending = self._pending
        pending.t.append(t)
        pending.state.append(state)
        pending.action.append(action)
        pending.q_values.append(q_values)
        pending.reward.append(reward)
        self._episode_steps += 1

    def write_episode(self, episode: WholeEpisode) -> None:
        """A whole episode at once: begin, its scene frames (no more than its steps), its
        steps, end. The one loop for writers that hold the episode already."""
        self.begin_episode(episode.episode_id, episode.seed, episode.reset)
        for t, frame in enumerate(episode.frames[: len(episode.states)]):
            self.write_scene(t, frame)
        for t in range(len(episode.states)):
            self.write_step(
                t,
                episode.states[t],
                int(episode.actions[t]),
                episode.q_values[t],
                reward=float(episode.rewards[t]),
            )
        self.end_episode(
            bool(episode.unsafe), episode.termination, episode.episode_return, episode.final_state
        )

    def write_scene(self, t: int, frame: SceneFrame) -> None:
        """The moving shapes at step t (before the step's action), written with its episode."""
        if TOPIC_SCENE_FRAMES not in self._channels:
            raise RuntimeError("write_scene on a writer opened without with_scene")
        self._scene.add(t, frame)

    def _write_pending(self) -> None:
        episode_id = self._episode_id
        clock, step_ns = self._clock_ns, self._step_ns
        pending = self._pending
        if self._scene_of_states is not None and pending.t:
            self._scene.add_frames(pending.t, self._scene_of_states(np.array(pending.state)))
        log_times = [clock + i * step_ns for i in range(len(pending.t))]
        if self._scene:  # the whole episode's scene, at the log time of its first step
            message = self._scene.message(episode_id)
            self._mcap.add_message(
                self._channels[TOPIC_SCENE_FRAMES], clock, message.SerializeToString(), clock
            )
            if TOPIC_FOXGLOVE_SCENE in self._channels:
                self._write_foxglove_scene(message, dict(zip(pending.t, log_times, strict=True)))
            self._scene = EpisodeScene()
        if self._values is not None and pending.t:
            payloads = self._values.payloads(
                episode_id, pending.t, pending.state, pending.action, pending.q_values,
                pending.reward,
            )  # fmt: skip
            add_messages(self._mcap, self._channels[TOPIC_VALUES], log_times, payloads)
        # One message refilled per step: a third cheaper than building one each time, and
        # the same bytes (every field is set each time; proto3 leaves zeros out either way).
        step, payloads = Step(episode_id=episode_id), []
        for t, state, action, q_values, reward in zip(
            pending.t,
            pending.state,
            pending.action,
            pending.q_values,
            pending.reward,
            strict=True,
        ):
            step.t, step.action, step.reward = t, action, reward
            step.state[:] = state.tolist()
            step.q_values[:] = q_values.tolist()
            payloads.append(step.SerializeToString())
        add_messages(self._mcap, self._channels[TOPIC_STEP], log_times, payloads)
        self._clock_ns = clock + step_ns * len(payloads)
        self._pending = _StepColumns()

    def _write_foxglove_scene(self, message, time_of_step: dict[int, int]) -> None:
        """Each frame as a foxglove.SceneUpdate at its step's log time (a frame of a step not
        written yet, which write_scene allows, is left out of the Foxglove channel)."""
        frames = frames_from_message(message, str(self.path))
        times, payloads = [], []
        for t, frame in zip(message.frame_t, frames, strict=True):
            if t in time_of_step:
                times.append(time_of_step[t])
                payloads.append(self._scene_updates.payload(frame, time_of_step[t]))
        add_messages(self._mcap, self._channels[TOPIC_FOXGLOVE_SCENE], times, payloads)

    def end_episode(
        self, unsafe: bool, termination: str, episode_return: float, final_state: np.ndarray
    ) -> None:
        steps = self._episode_steps  # pending ones and any flush_open_episode wrote
        self._write_pending()
        message = EpisodeEnd(
            episode_id=self._episode_id,
            length=steps,
            unsafe=unsafe,
            termination=termination,
            episode_return=episode_return,
            seed=self._seed,
            final_state=final_state.tolist(),
        )
        self._add(TOPIC_EPISODE_END, message)
        self._mcap.flush()
        self._episode_id = None
        self._clock_ns += _EPISODE_GAP_NS

    def _add(self, topic: str, message) -> None:
        self._mcap.add_message(
            self._channels[topic], self._clock_ns, message.SerializeToString(), self._clock_ns
        )

    # -- file -----------------------------------------------------------------------------
    def flush_open_episode(self) -> None:
        """Writes the open episode's steps so far (no end record): what a crash mid-episode
        would leave if a chunk boundary fell inside the episode. For tests and tools."""
        self._write_pending()
        self._mcap.flush()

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


class _StepColumns:
    """An open episode's buffered steps, one list per field."""

    __slots__ = ("t", "state", "action", "q_values", "reward")

    def __init__(self) -> None:
        self.t: list[int] = []
        self.state: list[np.ndarray] = []
        self.action: list[int] = []
        self.q_values: list[np.ndarray] = []
        self.reward: list[float] = []
