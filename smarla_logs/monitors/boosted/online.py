"""The boosted model step by step: its features change every step, so the step's row is built
and every tree walked with the routine replay uses (bit-identical P); the rule's bookkeeping
is every model's (monitors' online.py over this scorer)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..abstraction import UNSEEN
from ..scores import CRITERIA, Scores

if TYPE_CHECKING:
    from .model import BoostedMonitor


class OnlineBoostedScores:
    """One episode of the hybrid (or step) monitor step by step: the features row of this
    step, one call to the same tree evaluation replay uses (bit-identical P), and the rule's
    own `statistic` where it reads one besides P."""

    def __init__(self, monitor: BoostedMonitor, statistic: str):
        self.monitor, self.statistic = monitor, statistic
        self._features = monitor.online_features()
        self._features.start_episode()
        self._unseen = 0

    def __call__(self, q_values: np.ndarray) -> Scores:
        abstraction = self.monitor.abstraction
        state = UNSEEN if abstraction is None else abstraction.state_of(q_values)
        if abstraction is not None and state == UNSEEN:
            self._unseen += 1
        row = self._features.row(q_values, state)
        p = float(self.monitor.trees.probability(row[None, :])[0])
        extra = {}  # the rule's own statistic, only when it reads one (a sort per step)
        if self.statistic not in CRITERIA:
            statistics = self.monitor.rule_statistics(np.array([p]), np.asarray(q_values)[None, :])
            extra = {self.statistic: float(statistics[self.statistic][0])}
        unseen = None if abstraction is None else self._unseen
        return Scores(p=p, unseen=unseen, extra=extra)
