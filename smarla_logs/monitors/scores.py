"""A monitor's per-step numbers: `Scores`, what a model computes (its statistic, with bounds and
unseen abstract states only where it has them), and `RiskCurves`, what every caller reads (the
same rows with their episode and step, every column filled in).

A model builds `Scores` by keyword (`Scores(p=p)`; SMARLA's `Scores(p=p, sigma=s, low=lo,
up=hi, unseen=u)`); the interface turns them into `RiskCurves` (interface.py). A model without
a spread reads as one whose bounds are P itself (sigma 0), one without abstract states as one
that never met an unseen state: what replay, the evaluation and the viewer show for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# The per-step statistics every model's risk curves name (RiskCurves.value), a decision timeline
# shows and the paper's fixed rule may read: the upper bound, P and the lower bound.
CRITERIA = ("upper", "probability", "lower")


@dataclass(frozen=True, kw_only=True)
class Scores:
    """A model's numbers, one row per step of the corpus it scored (episodes in corpus order),
    or one step's online (floats). `p`: its estimate that the episode will end unsafe (the
    statistic named "probability"); `low`, `up` (and `sigma`, the spread they come from): its
    band, only where the model has one; `unseen`: how many of the episode's steps so far were
    in abstract states its training episodes never visited, only where it reads abstract
    states; `extra`: any other statistic a rule may read, by name."""

    p: np.ndarray | float
    low: np.ndarray | float | None = None
    up: np.ndarray | float | None = None
    sigma: np.ndarray | float | None = None
    unseen: np.ndarray | int | None = None
    extra: dict[str, np.ndarray | float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if (self.low is None) != (self.up is None):
            raise ValueError("a model's bounds come as a pair: low and up, or neither")
        if self.sigma is not None and self.low is None:
            raise ValueError("sigma is the spread of a band: give low and up with it")
        for name in CRITERIA:
            if name in self.extra:
                raise ValueError(f"{name!r} is P or one of its bounds, not an extra statistic")

    @property
    def has_bounds(self) -> bool:
        return self.low is not None

    @property
    def has_unseen(self) -> bool:
        return self.unseen is not None


@dataclass
class RiskCurves:
    """One row per episode step, episodes in corpus order: every column filled in (a model
    without bounds: low = P = up, sigma 0; without abstract states: unseen 0)."""

    episode_index: np.ndarray
    t: np.ndarray
    p: np.ndarray
    sigma: np.ndarray
    low: np.ndarray
    up: np.ndarray
    unseen: np.ndarray  # unseen abstract states so far in the episode
    # Other per-step statistics a rule may read (the hybrid's Q statistics), by name.
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def of(cls, scores: Scores, episode_index: np.ndarray, t: np.ndarray) -> RiskCurves:
        """The curves of a model's `scores` of steps at (`episode_index`, `t`)."""
        p = np.asarray(scores.p, dtype=np.float64)
        n = len(episode_index)
        if p.shape != (n,):
            raise ValueError(f"the model scored {p.shape} values for {n} steps")
        low, up, sigma = (
            (p.copy(), p.copy(), np.zeros_like(p))
            if not scores.has_bounds
            else (scores.low, scores.up, np.zeros_like(p) if scores.sigma is None else scores.sigma)
        )
        unseen = np.zeros(n, dtype=np.int64) if scores.unseen is None else scores.unseen
        columns = {"low": low, "up": up, "sigma": sigma, "unseen": unseen, **scores.extra}
        for name, column in columns.items():
            if np.shape(column) != (n,):
                raise ValueError(f"the model's {name} has shape {np.shape(column)}, not ({n},)")
        return cls(episode_index, t, p, sigma, low, up, unseen, dict(scores.extra))

    def value(self, criterion: str) -> np.ndarray:
        named = {"upper": self.up, "probability": self.p, "lower": self.low}
        return named[criterion] if criterion in named else self.extra[criterion]

    def names(self) -> tuple[str, ...]:
        """The statistics a rule on these curves may read."""
        return (*CRITERIA, *self.extra)
