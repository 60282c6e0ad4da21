"""Corpora made from arrays, no log read: one episode's Q-values so far (the default online
step replays its prefix: interface.py) and the small corpus `check_monitor` fits on."""

from __future__ import annotations

import numpy as np

from ..corpus import Corpus
from ..logformat import RecordingMetadata

MADE = "<made from arrays>"  # the file name of a corpus no log holds


def corpus_of(
    q_values: np.ndarray,
    offsets: np.ndarray,
    unsafe: np.ndarray,
    *,
    case: str,
    action_names: list[str] | tuple[str, ...],
    agent_sha256: str = "0" * 64,
    first_id: int = 0,
) -> Corpus:
    """A corpus of these episodes (steps at `offsets`, labels `unsafe`), no states, as if one
    log of `case` held them; its episode ids count from `first_id`."""
    q_values = np.asarray(q_values, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    n_steps, n_episodes = len(q_values), len(offsets) - 1
    ids = np.arange(first_id, first_id + n_episodes, dtype=np.int64)
    unsafe = np.asarray(unsafe, dtype=bool)
    meta = RecordingMetadata(
        case=case,
        env_id="made-from-arrays",
        env_config={},
        agent_name="made-from-arrays",
        agent_sha256=agent_sha256,
        action_names=tuple(action_names),
        state_fields=(),
        safety_rule="as labelled",
        step_seconds=0.0,
    )
    return Corpus(
        states=np.zeros((n_steps, 0)),
        actions=np.argmax(q_values, axis=1) if n_steps else np.zeros(0, dtype=np.int64),
        q_values=q_values,
        rewards=np.zeros(n_steps),
        offsets=offsets,
        episode_id=ids,
        seed=ids.copy(),
        unsafe=unsafe,
        termination=np.where(unsafe, "violation", "time_limit"),
        episode_return=np.zeros(n_episodes),
        final_state=np.zeros((n_episodes, 0)),
        reset=np.full(n_episodes, ""),
        file_index=np.zeros(n_episodes, dtype=np.int64),
        files=[MADE],
        metadata=[meta],
    )


def episode_corpus(info, q_values: np.ndarray) -> Corpus:
    """One episode's steps so far, as a corpus of the case and actions of a monitor's record
    `info` (its label unknown: safe)."""
    return corpus_of(
        q_values,
        np.array([0, len(q_values)]),
        np.zeros(1, dtype=bool),
        case=info.case,
        action_names=info.action_names,
    )


def gap_corpus(
    n_episodes: int = 90,
    *,
    n_actions: int = 3,
    length: tuple[int, int] = (12, 30),
    seed: int = 0,
    case: str = "check-monitor",
    first_id: int = 0,
) -> Corpus:
    """Episodes a monitor can learn something from: every third one unsafe, the agent's Q-gap
    (best minus second-best Q) closing over its last half and its max Q falling; safe ones
    keep both, with noise. Lengths vary (unsafe episodes end early)."""
    rng = np.random.default_rng(seed)
    parts, unsafe = [], np.arange(n_episodes) % 3 == 0
    for bad in unsafe:
        n = int(rng.integers(length[0], length[1] + 1)) // (2 if bad else 1) + 2
        q = rng.normal(size=(n, n_actions))
        gap = 2.0 + rng.normal(scale=0.3, size=n)
        level = 5.0 + rng.normal(scale=0.5, size=n)
        if bad:
            gap[n // 2 :] = np.linspace(1.0, 0.0, n - n // 2)
            level[n // 2 :] -= np.linspace(0.0, 3.0, n - n // 2)
        q[:, 0] = level
        q[:, 1:] = level[:, None] - np.abs(gap)[:, None] - np.abs(q[:, 1:])
        parts.append(q)
    offsets = np.concatenate([[0], np.cumsum([len(q) for q in parts])])
    names = [f"a{i}" for i in range(n_actions)]
    return corpus_of(
        np.vstack(parts), offsets, unsafe, case=case, action_names=names, first_id=first_id
    )
