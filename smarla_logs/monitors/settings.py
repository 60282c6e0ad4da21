"""A fit's settings: `Params`, the base of every model's frozen settings record, owning the
settings every model has (COMMON_SETTINGS: the split and the rule), with the checks a record
makes when it is made and the defaults every model shares.

A model's record (its package's settings.py, or the class's `Params`) subclasses `Params`
with its own fields only, and checks their values in `check()`; the level d is one of them
where a model reads abstract states (SMARLA's, the hybrid's), never asked of one that does
not. SMARLA's forest reads the abstract-state features, its number of trees and its training
rows; the hybrid chooses its own features, trees and rows, so any of those given to it is an
error that names the setting (never silently ignored: the model's class refuses it).
FitSettings (fit_settings.py) is the same in the API's and the CLI's names, whatever the model.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields, replace
from typing import ClassVar

from ..base.errors import SettingsError
from .rule.calibration import DEFAULT_FALSE_ALARM_RATE

# The settings every model's record has (the split and the rule), owned by `Params`.
COMMON_SETTINGS = ("seed", "holdout", "false_alarm_rate", "confidence")
LEVEL = "d"  # the abstraction level: a setting of the models that read abstract states
# The settings the API and the CLI name themselves (--seed, --d...), never as a model's own.
NAMED_SETTINGS = (*COMMON_SETTINGS, LEVEL)
DEFAULT_FEATURES = "presence"  # SMARLA's abstract-state features (smarla/features.py: PRESENCE)
DEFAULT_TREES = 100
DEFAULT_TRAIN_ON = "episodes"
DEFAULT_SEED = 0
# The fit's default budget (`smarla train --max-steps`; corpus.sampling draws the sample): a
# default fit's peak memory is ~235 bytes a step (2.3 GiB at this budget,
# benchmarks/train_cost.py; docs/scale.md), a tenth of a 24 GiB machine: 57,000 episodes of
# 175 steps, 340,000 of 29.
DEFAULT_MAX_STEPS = 10_000_000
DEFAULT_HOLDOUT = 0.3  # the share of training episodes that calibrates the alarm rule
# Training rows per episode where a fit samples prefixes: the boosted model's always, SMARLA's
# comparison candidate on prefixes (every prefix of 2,200 200-step episodes is ~4 x 10^5 rows).
PREFIXES_PER_EPISODE = 32


@dataclass(frozen=True, kw_only=True)
class Params:
    """A model's settings record: subclass it (frozen, with `model`, the name the model is
    registered by, as a class attribute) with the model's own fields, and check their values
    in `check()`. The common ones are here: the seed of the split (and of the model, as it
    likes), the `holdout` share that calibrates the rule (0: fit on every episode with the
    fixed rule), the false-alarm budget (None: the paper's fixed rule at 0.5) and the
    confidence of its guarantee (None: the marginal rule). Each is checked when made: a bad
    value is a SettingsError naming the setting."""

    model: ClassVar[str]
    seed: int = DEFAULT_SEED
    holdout: float = DEFAULT_HOLDOUT
    false_alarm_rate: float | None = DEFAULT_FALSE_ALARM_RATE
    confidence: float | None = None

    def __post_init__(self) -> None:
        check_common(self)
        self.check()

    def check(self) -> None:
        """Raises a SettingsError naming the setting for a bad value of the model's own."""


def calibrating(params: Params) -> bool:
    """Whether a fit with `params` calibrates its rule on held-out episodes."""
    return params.false_alarm_rate is not None and params.holdout > 0


def with_settings(kind: type, params: Params | None, settings: dict) -> Params:
    """`params` (or the defaults of `kind`) with `settings` replacing some of them; a setting
    `kind` does not have is a SettingsError naming it."""
    known = {f.name for f in fields(kind)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise SettingsError(
            f"{unknown[0]!r} is not a setting of the {kind.model} model "
            f"(its settings: {', '.join(sorted(known))})",
            setting=unknown[0],
        )
    if params is None:
        return kind(**settings)
    if not isinstance(params, kind):
        raise SettingsError(
            f"{params!r} is not a {kind.__name__}: the {kind.model} model's settings are "
            "keywords (fit(corpus, d=0.5, ...)) or a settings record"
        )
    return replace(params, **settings)


def check_common(params: Params) -> None:
    whole("seed", params.seed, minimum=0)
    if not (_is_number(params.holdout) and 0 <= params.holdout < 1):
        raise SettingsError(
            f"holdout must be a share in [0, 1), got {params.holdout!r}", setting="holdout"
        )
    rate = params.false_alarm_rate
    if rate is not None and not (_is_number(rate) and 0 < rate < 1):
        raise SettingsError(
            f"false-alarm rate must be in (0, 1), got {rate}", setting="false_alarm_rate"
        )
    confidence = params.confidence
    if confidence is not None:
        if not (_is_number(confidence) and 0 < confidence < 1):
            raise SettingsError(
                f"confidence must be in (0, 1), got {confidence!r}", setting="confidence"
            )
        if rate is None:
            raise SettingsError(
                "a confidence needs a false-alarm rate (the budget it is about)",
                setting="confidence",
            )


def level(d) -> None:
    """The abstraction level of a record that has one: None (not chosen yet) or a number > 0."""
    if d is not None and not (_is_number(d) and d > 0):
        raise SettingsError(
            f"abstraction level d must be a finite number > 0, got {d}", setting=LEVEL
        )


def one_of(name: str, value, allowed, *, setting: str | None = None) -> None:
    if value not in allowed:
        raise SettingsError(
            f"{name} must be one of {tuple(allowed)}, got {value!r}", setting=setting or name
        )


def whole(name: str, value, *, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise SettingsError(
            f"{name} must be a whole number >= {minimum}, got {value!r}", setting=name
        )


def _is_number(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value)
