"""The fit's settings: one default each, and which model reads which.

SMARLA's forest reads the abstract-state features, its number of trees and its training rows;
the hybrid chooses its own features, trees and rows, so any of those given to it is an error
that names the setting (never silently ignored).
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import MonitorError
from .features import KINDS, PRESENCE, TRAIN_ON

SMARLA, HYBRID = "smarla", "hybrid"
MODELS = (SMARLA, HYBRID)
DEFAULT_MODEL = HYBRID
DEFAULT_FEATURES = PRESENCE
DEFAULT_TREES = 100
DEFAULT_TRAIN_ON = "episodes"
DEFAULT_SEED = 0
DEFAULT_HOLDOUT = 0.3  # the share of training episodes that calibrates the alarm rule
SMARLA_ONLY = ("features", "trees", "train_on")


@dataclass(frozen=True)
class ForestSettings:
    """SMARLA's settings, resolved (the hybrid has none of these)."""

    features: str = DEFAULT_FEATURES
    trees: int = DEFAULT_TREES
    train_on: str = DEFAULT_TRAIN_ON


def forest_settings(
    model: str, features: str | None = None, trees: int | None = None, train_on: str | None = None
) -> ForestSettings:
    """The forest's settings for `model`; None is "not given". A setting given to the hybrid,
    or a model, feature kind or row kind that does not exist, is a MonitorError naming it."""
    if model not in MODELS:
        raise MonitorError(f"model must be one of {MODELS}, got {model!r}")
    given = {"features": features, "trees": trees, "train_on": train_on}
    if model == HYBRID:
        named = [f"{name}={value!r}" for name, value in given.items() if value is not None]
        if named:
            raise MonitorError(
                f"{named[0]} is a setting of the smarla model; the hybrid chooses its own "
                "features, trees and training rows (leave it out, or use model='smarla')"
            )
        return ForestSettings()
    settings = ForestSettings(
        features if features is not None else DEFAULT_FEATURES,
        trees if trees is not None else DEFAULT_TREES,
        train_on if train_on is not None else DEFAULT_TRAIN_ON,
    )
    if settings.features not in KINDS:
        raise MonitorError(f"features must be one of {KINDS}, got {settings.features!r}")
    if settings.train_on not in TRAIN_ON:
        raise MonitorError(f"train_on must be one of {TRAIN_ON}, got {settings.train_on!r}")
    trees = settings.trees
    if isinstance(trees, bool) or not isinstance(trees, int) or trees < 1:
        raise MonitorError(f"trees must be a whole number >= 1, got {settings.trees!r}")
    return settings
