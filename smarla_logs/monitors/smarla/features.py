"""Episode features over the abstract-state vocabulary: presence (0/1) or frequency (visit counts).

Training rows are whole episodes (the paper) or, optionally, every distinct prefix labelled with
its episode's label: frequency features learnt on whole episodes see counts that prefixes never
reach, which inflates early risk.

Whole-episode matrices train the forest. For replay, a prefix's presence vector changes only at
steps that visit an abstract state for the first time in the episode ("novel" steps), so we
build one row per novel step and carry it forward; frequency rows change at every seen step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ...corpus import episodes_of_steps
from ..abstraction import UNSEEN, first_visits

if TYPE_CHECKING:  # imported where a matrix is built: the settings' names import this module
    from scipy import sparse

PRESENCE = "presence"
FREQUENCY = "frequency"
KINDS = (PRESENCE, FREQUENCY)
TRAIN_ON = ("episodes", "prefixes")


def episode_matrix(
    states: np.ndarray, offsets: np.ndarray, n_states: int, kind: str
) -> sparse.csr_matrix:
    """(episodes, n_states): one row per whole episode; unseen steps contribute nothing."""
    from scipy import sparse

    episode_of_step = episodes_of_steps(offsets)
    seen = states != UNSEEN
    matrix = sparse.csr_matrix(
        (np.ones(int(seen.sum()), dtype=np.float32), (episode_of_step[seen], states[seen])),
        shape=(len(offsets) - 1, n_states),
    )
    matrix.sum_duplicates()
    if kind == PRESENCE:
        matrix.data[:] = 1.0
    return matrix


@dataclass
class PrefixRows:
    """Distinct prefix feature rows and, for every step, which row describes its prefix.

    `row_of_step[i]` is -1 when no seen state has been visited yet (the all-zero row)."""

    matrix: sparse.csr_matrix
    row_of_step: np.ndarray
    row_step: np.ndarray  # the step each row's prefix ends at


def prefix_rows(states: np.ndarray, offsets: np.ndarray, n_states: int, kind: str) -> PrefixRows:
    change_steps, row_of_step, novel = prefix_changes(states, offsets, kind)
    matrix = _prefix_matrix(states, offsets, change_steps, novel, n_states=n_states, kind=kind)
    return PrefixRows(matrix, row_of_step, change_steps)


def prefix_changes(
    states: np.ndarray, offsets: np.ndarray, kind: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The steps at which a prefix's row changes (sorted), each step's row (-1: the empty
    prefix) and the novel steps (first visits of a seen state), without building the rows."""
    n_steps = len(states)
    episode_of_step = episodes_of_steps(offsets)
    seen = states != UNSEEN
    novel = first_visits(states, offsets)  # first visits of each (episode, seen state)
    changes = novel if kind == PRESENCE else seen
    # Row r belongs to change step c_r and holds the features of the prefix ending at c_r.
    change_steps = np.flatnonzero(changes)
    row_of_step = np.cumsum(changes) - 1
    # Rows never leak across episodes: before an episode's first change, use the zero row.
    first_step_of_episode = offsets[:-1][episode_of_step]
    if len(change_steps):
        first_row_step = np.where(row_of_step >= 0, change_steps[np.maximum(row_of_step, 0)], -1)
    else:  # no step visits a known abstract state: every prefix is the empty one
        first_row_step = np.full(n_steps, -1)
    row_of_step = np.where(first_row_step >= first_step_of_episode, row_of_step, -1)
    return change_steps, row_of_step.astype(np.int64), novel


def _prefix_matrix(states, offsets, change_steps, novel, *, n_states, kind):
    """CSR rows: for change step c in episode e, the features of steps offsets[e]..c."""
    indptr = [0]
    indices: list[np.ndarray] = []
    data: list[np.ndarray] = []
    # change_steps is sorted: each episode's changes are one slice of it.
    bounds = np.searchsorted(change_steps, offsets)
    for episode in range(len(offsets) - 1):
        start, stop = offsets[episode], offsets[episode + 1]
        steps_here = change_steps[bounds[episode] : bounds[episode + 1]]
        if len(steps_here) == 0:
            continue
        novel_here = np.flatnonzero(novel[start:stop]) + start
        order_states = states[novel_here]  # the episode's states in first-visit order
        # How many distinct states each change step's prefix holds.
        distinct = np.searchsorted(novel_here, steps_here, side="right")
        row_cols = [order_states[:k] for k in distinct]
        if kind == PRESENCE:
            row_data = [np.ones(k, dtype=np.float32) for k in distinct]
        else:
            rank = {s: r for r, s in enumerate(order_states.tolist())}
            local = states[start:stop]
            step_rank = np.array([rank.get(s, -1) for s in local.tolist()])
            one_hot = np.zeros((stop - start, len(order_states)), dtype=np.float32)
            valid = step_rank >= 0
            one_hot[np.flatnonzero(valid), step_rank[valid]] = 1.0
            cumulative = np.cumsum(one_hot, axis=0)
            counts = cumulative[steps_here - start]
            row_data = [counts[i, :k] for i, k in enumerate(distinct)]
        for cols, values in zip(row_cols, row_data, strict=True):
            indices.append(cols)
            data.append(values)
            indptr.append(indptr[-1] + len(cols))
    n_rows = len(indptr) - 1
    from scipy import sparse

    return sparse.csr_matrix(
        (
            np.concatenate(data) if data else np.empty(0, np.float32),
            np.concatenate(indices) if indices else np.empty(0, np.int64),
            np.asarray(indptr, dtype=np.int64),
        ),
        shape=(n_rows, n_states),
    )
