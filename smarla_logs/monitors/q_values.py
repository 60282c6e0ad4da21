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


# Each Q statistic in words: a short phrase (designs, titles) and one sentence (where a rule
# on it is shown). A leading '-' negates, so that high always means "more alarming".
Q_STATISTIC_PHRASES = {
    "q_gap": "the Q-gap",
    "-q_gap": "a small Q-gap",
    "q_max": "a high max Q",
    "-q_max": "a low max Q",
}
Q_STATISTIC_SENTENCES = {
    "q_gap": "the Q-gap: the agent's best action's Q-value minus its second best's at the "
    "step (how strongly it prefers its choice)",
    "-q_gap": "minus the Q-gap (the best action's Q-value less the second best's at the step): "
    "high when the agent barely prefers its choice",
    "q_max": "the largest Q-value at the step: the return the agent expects from there",
    "-q_max": "minus the largest Q-value at the step: high when the agent expects a low return",
}


def q_statistics(q_values: np.ndarray) -> dict[str, np.ndarray]:
    """The single Q statistics a rule may read, by name (a leading '-' is the negation)."""
    q_max, gap = q_summary(np.asarray(q_values, dtype=np.float64))
    return {"q_gap": gap, "-q_gap": -gap, "q_max": q_max, "-q_max": -q_max}
