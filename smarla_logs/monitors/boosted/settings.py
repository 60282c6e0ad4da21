"""The boosted model's settings record: its feature set, the design choice and its level (the
split and the rule are every model's: monitors' settings.py)."""

from __future__ import annotations

from dataclasses import dataclass

from ...base.errors import SettingsError
from ..settings import Params, level, one_of
from .step_features import FEATURE_SETS
from .step_features import HYBRID as HYBRID_FEATURES

HYBRID = "hybrid"  # its registered name (pyproject.toml)


@dataclass(frozen=True)
class HybridParams(Params):
    """The boosted monitor's fit. feature_set "hybrid" (the default) chooses its design on the
    fit episodes (choose=False keeps the model's own P, as the level search compares levels
    by); "step" is the per-step classifier baseline. d=None: a design that reads abstract
    states is judged at the provisional level. choose goes with the hybrid feature set only
    (None: choose); given with "step", an error. Split and rule as every model's."""

    d: float | None = None
    feature_set: str = HYBRID_FEATURES
    choose: bool | None = None

    model = HYBRID

    def check(self) -> None:
        level(self.d)
        one_of("feature set", self.feature_set, FEATURE_SETS, setting="feature_set")
        if self.choose is not None and not isinstance(self.choose, bool):
            raise SettingsError(
                f"choose must be True or False, got {self.choose!r}", setting="choose"
            )
        if self.choose is not None and self.feature_set != HYBRID_FEATURES:
            raise SettingsError(
                f"choose={self.choose!r} chooses among the hybrid's designs: the "
                f"{self.feature_set!r} feature set has one",
                setting="choose",
            )

    @property
    def chooses(self) -> bool:
        """Whether the fit chooses its design on the fit episodes."""
        return self.feature_set == HYBRID_FEATURES and self.choose is not False
