"""Black-box features of each step from the Q-values of steps 0..t only (nothing from the env).

Two sets:
- "step": the current Q-vector, t and the Q-gap (max Q minus the second largest): the per-step
  classifier baseline.
- "hybrid": those, the prefix's history of the Q-values (running extremes of max Q and of the
  gap, the change of max Q over the last 1 and 5 steps) and SMARLA's abstract states summarised
  (`StateRisk`): the risk of the current abstract state, the highest and the mean risk of the
  states visited so far, how many distinct known states so far, and how many steps fell in
  states the monitor does not know.

`step_features` (a corpus at once) and `OnlineStepFeatures` (one step at a time) perform the
same float64 operations in the same order, so their rows are bit-identical: the online monitor
and replay agree exactly.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ...corpus import episodes_of_steps
from ..abstraction import UNSEEN, first_visits
from ..q_values import q_statistics, q_summary  # noqa: F401 - every model's; kept here too

STEP, HYBRID = "step", "hybrid"
FEATURE_SETS = (STEP, HYBRID)
CHANGE_LAGS = (1, 5)
HISTORY_NAMES = [
    "q_max",
    "q_max_lowest",
    "q_max_highest",
    "q_gap_lowest",
    *(f"q_max_change_{lag}" for lag in CHANGE_LAGS),
]
STATE_NAMES = ["state_risk", "state_risk_highest", "state_risk_mean", "known_states", "unknown"]


def feature_names(n_actions: int, feature_set: str) -> list[str]:
    names = [f"q_{a}" for a in range(n_actions)] + ["t", "q_gap"]
    if feature_set == HYBRID:
        names += HISTORY_NAMES + STATE_NAMES
    return names


@dataclass
class StateRisk:
    """Per abstract state: the smoothed share of unsafe episodes among those that visit it.

    `known[s]` is False for states no fitting episode visited; they get the prior rate."""

    rate: np.ndarray  # (n_states,) float64
    known: np.ndarray  # (n_states,) bool
    prior: float

    SMOOTHING = 2.0  # pseudo-episodes at the prior rate: a state seen once is not certain

    @classmethod
    def fit(
        cls,
        states: np.ndarray,
        offsets: np.ndarray,
        unsafe: np.ndarray,
        n_states: int,
        *,
        first: np.ndarray | None = None,
    ) -> StateRisk:
        """`first`: these steps' `first_visits`, where known (the same for any subset of
        whole episodes: a cross-fit's folds find them once)."""
        if first is None:
            first = first_visits(states, offsets)
        # Each (episode, state) visit once: its first step. (Counts of 0/1 weights: exact
        # in any order.)
        episode = episodes_of_steps(offsets)
        visited_state = states[first]
        visiting = np.bincount(visited_state, minlength=n_states).astype(np.float64)
        unsafe_visiting = np.bincount(
            visited_state, weights=unsafe[episode[first]].astype(np.float64), minlength=n_states
        )
        prior = float(unsafe.mean())
        rate = (unsafe_visiting + cls.SMOOTHING * prior) / (visiting + cls.SMOOTHING)
        return cls(rate, visiting > 0, prior)

    def of(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(risk, known) per step; UNSEEN and never-visited states are unknown, at the prior."""
        inside = states != UNSEEN
        index = np.where(inside, states, 0)
        known = inside & self.known[index]
        return np.where(known, self.rate[index], self.prior), known

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "state_risk_rate": self.rate,
            "state_risk_known": self.known,
            "state_risk_prior": np.array(self.prior),
        }

    @classmethod
    def from_arrays(cls, arrays: dict) -> StateRisk:
        rate, known = arrays["state_risk_rate"], arrays["state_risk_known"]
        prior = float(arrays["state_risk_prior"])
        if rate.ndim != 1 or known.shape != rate.shape:
            raise ValueError("state risks must be two arrays of one value per state")
        if not (np.all((rate >= 0) & (rate <= 1)) and 0 <= prior <= 1):
            raise ValueError("state risks must be rates in [0, 1]")
        return cls(rate.astype(np.float64), known.astype(bool), prior)


def step_features(
    q_values: np.ndarray,
    offsets: np.ndarray,
    feature_set: str,
    states: np.ndarray | None = None,
    *,
    risk: StateRisk | None = None,
    level_free: np.ndarray | None = None,
) -> np.ndarray:
    """(steps, features) float64 rows; `states` and `risk` are needed by the hybrid set.
    `level_free`: the hybrid rows' columns that read no abstract state (`level_free_rows`
    of these steps), where known: a level search computes them once for all its levels."""
    if feature_set != HYBRID:
        return level_free_rows(q_values, offsets, history=False)
    if level_free is None:
        level_free = level_free_rows(q_values, offsets)
    return np.concatenate([level_free, state_features(offsets, states, risk)], axis=1)


def level_free_rows(q_values: np.ndarray, offsets: np.ndarray, *, history: bool = True):
    """The columns of every step's row that no abstraction level changes: the Q-vector, t, the
    Q-gap and (`history`) the prefix's history of the Q-values."""
    q = np.asarray(q_values, dtype=np.float64)
    n_steps = len(q)
    episode = episodes_of_steps(offsets)
    t = (np.arange(n_steps) - offsets[:-1][episode]).astype(np.float64)
    q_max, gap = q_summary(q)
    columns = [q, t[:, None], gap[:, None]]
    if history:
        columns.append(_q_history(q_max, gap, offsets, t.astype(np.int64)))
    return np.concatenate(columns, axis=1)


def state_features(
    offsets: np.ndarray, states: np.ndarray, risk: StateRisk, *, first: np.ndarray | None = None
) -> np.ndarray:
    """The hybrid rows' abstract-state columns (STATE_NAMES) of every step; `first`: the
    steps' `first_visits`, where known."""
    state_risk, known = risk.of(states)
    n_steps = len(states)
    episode = episodes_of_steps(offsets)
    t = np.arange(n_steps) - offsets[:-1][episode]
    # A known state's first visit in its episode (known is a property of the state, so the
    # first visit of a known state is the first of its known steps there).
    first_visit = (first_visits(states, offsets) if first is None else first) & known
    columns = np.empty((n_steps, len(STATE_NAMES)))
    columns[:, 0] = state_risk
    columns[:, 1] = _running(np.maximum, state_risk, offsets)
    columns[:, 2] = _running(np.add, state_risk, offsets) / (t + 1.0)
    columns[:, 3] = _running_count(first_visit, offsets)
    columns[:, 4] = _running_count(~known, offsets)
    return columns


def _q_history(q_max, gap, offsets, t) -> np.ndarray:
    """HISTORY_NAMES of every step (`t`: each step's index within its episode)."""
    steps = np.arange(len(q_max))
    changes = [q_max - q_max[steps - np.minimum(t, lag)] for lag in CHANGE_LAGS]
    return np.column_stack(
        [
            q_max,
            _running(np.minimum, q_max, offsets),
            _running(np.maximum, q_max, offsets),
            _running(np.minimum, gap, offsets),
            *changes,
        ]
    )


def _running(ufunc, values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """`ufunc.accumulate` within each episode, from its first step: per episode, the same
    float64 operations in the same order as the online features' (a whole-corpus accumulate
    carried across episodes and corrected after would round differently)."""
    out = np.empty(len(values))
    accumulate = ufunc.accumulate
    for start, stop in zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True):
        accumulate(values[start:stop], out=out[start:stop])
    return out


def _running_count(flags: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Per step, how many of its episode's steps so far are flagged (integers: one cumulative
    sum over the corpus, less each episode's start, is exact)."""
    counts = np.cumsum(flags, dtype=np.int64)
    before = np.concatenate([[0], counts])[offsets[:-1]]
    return (counts - np.repeat(before, np.diff(offsets))).astype(np.float64)


class OnlineStepFeatures:
    """The same rows as `step_features`, one step at a time."""

    def __init__(self, feature_set: str, risk: StateRisk | None = None):
        self.feature_set = feature_set
        self.risk = risk
        self.start_episode()

    def start_episode(self) -> None:
        self._t = 0
        self._q_max_history: deque[float] = deque(maxlen=max(CHANGE_LAGS) + 1)
        self._lowest = self._highest = self._gap_lowest = None
        self._risk_highest = None
        self._risk_sum = 0.0
        self._visited: set[int] = set()
        self._unknown = 0

    def row(self, q_values: np.ndarray, state: int = UNSEEN) -> np.ndarray:
        q = np.asarray(q_values, dtype=np.float64)[None, :]
        q_max_array, gap_array = q_summary(q)
        q_max, gap = float(q_max_array[0]), float(gap_array[0])
        t = self._t
        self._t += 1
        parts = [q[0], [float(t), gap]]
        if self.feature_set == HYBRID:
            parts.append(self._history(q_max, gap, state, t))
        return np.concatenate(parts)

    def _history(self, q_max: float, gap: float, state: int, t: int) -> list[float]:
        history = self._q_max_history
        history.append(q_max)
        self._lowest = q_max if self._lowest is None else min(self._lowest, q_max)
        self._highest = q_max if self._highest is None else max(self._highest, q_max)
        self._gap_lowest = gap if self._gap_lowest is None else min(self._gap_lowest, gap)
        changes = [q_max - history[max(len(history) - 1 - lag, 0)] for lag in CHANGE_LAGS]
        risk_now, known_now = self.risk.of(np.array([state]))
        risk, known = float(risk_now[0]), bool(known_now[0])
        self._risk_highest = risk if self._risk_highest is None else max(self._risk_highest, risk)
        self._risk_sum += risk
        if known:
            self._visited.add(state)
        else:
            self._unknown += 1
        return [
            q_max,
            self._lowest,
            self._highest,
            self._gap_lowest,
            *changes,
            risk,
            self._risk_highest,
            self._risk_sum / (t + 1.0),
            float(len(self._visited)),
            float(self._unknown),
        ]
