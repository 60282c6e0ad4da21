"""Episode-stratified samples of a corpus to a budget of steps: the fit's memory bound.

A sample is of whole episodes, both labels in the corpus's proportion (as many of each as the
budget allows at one rate), at least two of each (a split needs them), drawn by a seed. What it
was drawn from is kept with it (`CorpusSample`) and goes into the monitor file.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..base.errors import CorpusError
from ..base.words import Named, Worded

MIN_PER_LABEL = 2  # a calibrated fit's split needs two of each label


@dataclass(frozen=True)
class CorpusSample:
    """A corpus drawn from logs that hold more steps than a budget: what was kept of what."""

    max_steps: int  # the budget
    seed: int
    episodes: int  # kept
    steps: int
    unsafe: int
    of_episodes: int  # in the logs
    of_steps: int
    of_unsafe: int

    def to_record(self) -> dict:
        return asdict(self)

    @classmethod
    def from_record(cls, record) -> CorpusSample:
        """A monitor file's record of one (a ValueError where it is not one)."""
        if not isinstance(record, dict) or set(record) != set(cls.__dataclass_fields__):
            raise ValueError("the sample record must name the budget and what was kept of what")
        for name, value in record.items():
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"the sample record's {name} must be a whole number >= 0")
        return cls(**record)

    def describe(self) -> Worded:
        """One line: what the fit reads of the logs, and why (the budget named as the api's
        max_steps or the command's --max-steps: base/words.py)."""
        return Worded(
            f"the logs hold {self.of_steps:,} steps, more than ",
            Named("max_steps", self.max_steps),
            f": fitting on an episode-stratified sample of {self.episodes:,} of their "
            f"{self.of_episodes:,} episodes ({self.steps:,} steps; {self.unsafe:,} unsafe, "
            f"{_share(self.unsafe, self.episodes)}, as {_share(self.of_unsafe, self.of_episodes)}"
            " in the logs), split and calibrated on whole episodes; the rest left unread",
        )


def _share(part: int, whole: int) -> str:
    return f"{part / whole:.1%}" if whole else "-"


def stratified_episodes(
    unsafe: np.ndarray, lengths: np.ndarray, max_steps: int, seed: int
) -> np.ndarray:
    """Sorted indices of whole episodes whose steps sum to at most `max_steps`: each label's
    episodes in a random order (by `seed`), the same share of each label taken, the largest
    share that fits (at least MIN_PER_LABEL of each). Every episode when all of them fit."""
    unsafe = np.asarray(unsafe, dtype=bool)
    lengths = np.asarray(lengths, dtype=np.int64)
    if int(lengths.sum()) <= max_steps:
        return np.arange(len(lengths))
    rng = np.random.default_rng(seed)
    orders = [rng.permutation(np.flatnonzero(unsafe == label)) for label in (True, False)]
    steps = [np.concatenate([[0], np.cumsum(lengths[order])]) for order in orders]

    def taken(share: float) -> list[int]:
        return [min(len(order), max(MIN_PER_LABEL, int(share * len(order)))) for order in orders]

    def total(counts: list[int]) -> int:
        return int(sum(cumulative[k] for cumulative, k in zip(steps, counts, strict=True)))

    if total(taken(0.0)) > max_steps:
        raise CorpusError(Worded(
            f"a budget of {max_steps:,} steps cannot hold {MIN_PER_LABEL} episodes of each "
            f"label of these logs ({total(taken(0.0)):,} steps): raise ", Named("max_steps"),
        ))  # fmt: skip
    low, high = 0.0, 1.0  # the share: total(taken(low)) fits, taken(high) does not
    for _ in range(60):
        middle = (low + high) / 2
        if total(taken(middle)) <= max_steps:
            low = middle
        else:
            high = middle
    counts = taken(low)
    return np.sort(np.concatenate([order[:k] for order, k in zip(orders, counts, strict=True)]))
