"""Hand-made logs (no environment, no agent) for format and reader tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from smarla_logs.logformat import LogWriter, RecordingMetadata, schema


def metadata(
    n_actions: int = 2,
    state_dim: int = 3,
    case: str = "synthetic",
    agent_sha256: str = "0" * 64,
    safety_rule: str = "unsafe when told",
) -> RecordingMetadata:
    return RecordingMetadata(
        case=case,
        env_id="Synthetic-v0",
        env_config={},
        agent_name="synthetic-agent",
        agent_sha256=agent_sha256,
        action_names=tuple(f"a{i}" for i in range(n_actions)),
        state_fields=tuple(f"s{i}" for i in range(state_dim)),
        safety_rule=safety_rule,
        step_seconds=0.1,
    )


def episode_arrays(episode_id: int, length: int, n_actions: int, state_dim: int):
    rng = np.random.default_rng(episode_id)
    states = rng.normal(size=(length, state_dim))
    q_values = rng.normal(size=(length, n_actions)) * 10
    return states, q_values


def write_log(
    path: Path,
    episodes: list[tuple[int, int, bool]],
    n_actions: int = 2,
    state_dim: int = 3,
    finish: bool = True,
    open_episode: tuple[int, int] | None = None,
    **meta,
) -> Path:
    """episodes: (episode_id, length, unsafe). open_episode: (id, steps) left without an end."""
    writer = LogWriter(path, metadata(n_actions, state_dim, **meta))
    for episode_id, length, unsafe in episodes:
        states, q_values = episode_arrays(episode_id, length, n_actions, state_dim)
        writer.begin_episode(episode_id, seed=episode_id)
        for t in range(length):
            writer.write_step(t, states[t], int(np.argmax(q_values[t])), q_values[t], reward=1.0)
        writer.end_episode(
            unsafe, "violation" if unsafe else "time_limit", float(length), states[-1]
        )
    if open_episode is not None:
        episode_id, steps = open_episode
        states, q_values = episode_arrays(episode_id, max(steps, 1), n_actions, state_dim)
        writer.begin_episode(episode_id, seed=episode_id)
        for t in range(steps):
            writer.write_step(t, states[t], 0, q_values[t], reward=1.0)
        writer.flush_open_episode()  # as if a chunk boundary fell inside the episode
    if finish:
        writer.close()
    else:
        writer.abort()
    return path


def write_messages(
    path: Path, messages: list[tuple[str, object]], n_actions: int = 2, state_dim: int = 3, **meta
) -> Path:
    """A log of exactly these (topic, protobuf message) pairs, for malformed-content cases."""
    writer = LogWriter(path, metadata(n_actions, state_dim, **meta))
    for topic, message in messages:
        writer._add(topic, message)
        writer._mcap.flush()
    writer.close()
    return path


def start_message(episode_id: int, seed: int) -> tuple[str, object]:
    """An episode-start (topic, message) pair for write_messages."""
    return schema.TOPIC_EPISODE_START, schema.EpisodeStart(episode_id=episode_id, seed=seed)


def step_message(episode_id: int, t: int, *, n_q: int = 2, action: int = 0, state=(0, 1, 2)):
    """A step (topic, message) pair for write_messages: `n_q` Q-values of 1, reward 1."""
    step = schema.Step(episode_id=episode_id, t=t, state=state, action=action, reward=1.0)
    step.q_values.extend([1.0] * n_q)
    return schema.TOPIC_STEP, step


def end_message(episode_id: int, length: int, **fields) -> tuple[str, object]:
    """An episode-end (topic, message) pair for write_messages, its final state 3 zeros;
    `fields`: the others (seed, unsafe, termination)."""
    end = schema.EpisodeEnd(episode_id=episode_id, length=length, final_state=[0.0] * 3, **fields)
    return schema.TOPIC_EPISODE_END, end


def record_spans(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of every top-level MCAP record after the magic."""
    import struct

    spans, position = [], 8
    while position + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, position)
        end = position + 9 + length
        spans.append((opcode, position, end))
        if opcode == 0x02:  # footer
            break
        position = end
    return spans
