"""SMARLA's settings record: the level, the forest, its training rows (the split and the rule
are every model's: monitors' settings.py)."""

from __future__ import annotations

from dataclasses import dataclass

from ...base.errors import SettingsError
from ..scores import CRITERIA
from ..settings import (
    DEFAULT_FEATURES,
    DEFAULT_TRAIN_ON,
    DEFAULT_TREES,
    Params,
    level,
    one_of,
    whole,
)
from .features import KINDS, PRESENCE, TRAIN_ON

SMARLA = "smarla"  # its registered name (pyproject.toml)
SMARLA_CRITERIA = CRITERIA  # the forest's per-step statistics: it has all three
Z = 1.96  # Low/Up = P -/+ Z sigma / sqrt(trees): the band of the trees' votes
assert DEFAULT_FEATURES == PRESENCE  # the common default names SMARLA's own features


@dataclass(frozen=True)
class SmarlaParams(Params):
    """SMARLA's fit: the abstraction level d, the forest, the split and the rule.

    With a false-alarm rate (the default) the `holdout` share of episodes calibrates the rule on
    `statistic` (marginal, or with `confidence` C the budget holds with probability >= C over
    the draw of calibration episodes: calibration.py); with false_alarm_rate=None (the paper)
    the forest is refitted on every episode (refit=False keeps the split's, as the paper's level
    search needs; None: refit) and alarms at the fixed `statistic` >= 0.5; holdout=0 fits on
    everything with the fixed rule. refit given otherwise is an error: a calibrated forest is
    never refitted (its calibration episodes must stay unseen), and holdout=0 has no split.
    prefixes_per_episode (train_on="prefixes" only, else an error): at most this many of each
    episode's distinct prefixes, drawn uniformly (all of them when None). d=None: no level yet
    (a level search fills it in; a fit needs one)."""

    d: float | None = None
    features: str = DEFAULT_FEATURES
    trees: int = DEFAULT_TREES
    train_on: str = DEFAULT_TRAIN_ON
    statistic: str = "upper"
    prefixes_per_episode: int | None = None
    refit: bool | None = None

    model = SMARLA

    def check(self) -> None:
        level(self.d)
        one_of("features", self.features, KINDS)
        one_of("train_on", self.train_on, TRAIN_ON)
        one_of("statistic", self.statistic, SMARLA_CRITERIA)
        whole("trees", self.trees, minimum=1)
        if self.prefixes_per_episode is not None:
            whole("prefixes_per_episode", self.prefixes_per_episode, minimum=1)
            if self.train_on != "prefixes":
                raise SettingsError(
                    f"prefixes_per_episode={self.prefixes_per_episode!r} samples training "
                    f"prefixes: it goes with train_on='prefixes', not {self.train_on!r}",
                    setting="prefixes_per_episode",
                )
        if self.refit is not None and not isinstance(self.refit, bool):
            raise SettingsError(f"refit must be True or False, got {self.refit!r}", setting="refit")
        if self.refit is not None and not (self.false_alarm_rate is None and self.holdout > 0):
            raise SettingsError(
                f"refit={self.refit!r} is for the fixed rule on a split (false_alarm_rate=None, "
                "holdout > 0): a calibrated forest is never refitted (its calibration episodes "
                "must stay unseen), and with holdout=0 there is no split to refit after",
                setting="refit",
            )
