"""The single per-step statistics of the Q-values (max Q, the Q-gap, their negations): what
a rule may read besides a model's P, and the comparison's model-free baseline scores."""

from __future__ import annotations

import numpy as np


def q_summary(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(max Q, Q-gap) per row; the gap is 0 with a single action."""
    if q.shape[1] < 2:
        top = q[:, 0]
        return top, np.zeros_like(top)
    top_two = np.sort(q, axis=1)[:, -2:]
    return top_two[:, 1], top_two[:, 1] - top_two[:, 0]


def q_statistics(q_values: np.ndarray) -> dict[str, np.ndarray]:
    """The single Q statistics a rule may read, by name (a leading '-' is the negation)."""
    q_max, gap = q_summary(np.asarray(q_values, dtype=np.float64))
    return {"q_gap": gap, "-q_gap": -gap, "q_max": q_max, "-q_max": -q_max}
