"""The fit's settings: one default each; each model has its own frozen record (its package's
settings.py), with the COMMON_SETTINGS every record has.

Settings are what a fit is asked for (apart from what it learns: MonitorInfo). SMARLA's forest
reads the abstract-state features, its number of trees and its training rows; the hybrid
chooses its own features, trees and rows, so any of those given to it is an error that names
the setting (never silently ignored: the model's class refuses it). Each record checks its
values when made, with the checks here. FitSettings is
the same in the API's and the CLI's names, whatever the model: what they build once and pass
whole (params_for turns it into the model's record).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import ClassVar, Protocol

from ..base.errors import SettingsError
from ..corpus import DEFAULT_MAX_STEPS
from .rule.calibration import DEFAULT_FALSE_ALARM_RATE
from .smarla.features import PRESENCE

# Registered models' names (registry.py: the models found): the default fit's, and the paper's
# (the reproduction and the paper's level search are of it).
DEFAULT_MODEL = "hybrid"
PAPER_MODEL = "smarla"
# The settings every model's record has (the split and the rule); any other is a model's own.
COMMON_SETTINGS = ("d", "seed", "holdout", "false_alarm_rate", "confidence")
DEFAULT_FEATURES = PRESENCE
DEFAULT_TREES = 100
DEFAULT_TRAIN_ON = "episodes"
DEFAULT_SEED = 0
DEFAULT_HOLDOUT = 0.3  # the share of training episodes that calibrates the alarm rule
# Training rows per episode where a fit samples prefixes: the boosted model's always, SMARLA's
# comparison candidate on prefixes (every prefix of 2,200 200-step episodes is ~4 x 10^5 rows).
PREFIXES_PER_EPISODE = 32
# The per-step statistics every model's risk curves name (RiskCurves.value), a decision timeline
# shows and the paper's fixed rule may read: the upper bound, P and the lower bound.
CRITERIA = ("upper", "probability", "lower")


class Params(Protocol):
    """A model's settings record (its class's `Params`): a frozen dataclass with at least the
    COMMON_SETTINGS and, as a class attribute, `model`, the name its model is registered by."""

    model: ClassVar[str]
    d: float | None
    seed: int
    holdout: float
    false_alarm_rate: float | None
    confidence: float | None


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
            f"(its settings: {', '.join(sorted(known))})"
        )
    if params is None:
        return kind(**settings)
    if not isinstance(params, kind):
        raise SettingsError(
            f"{params!r} is not a {kind.__name__}: the {kind.model} model's settings are "
            "keywords (fit(corpus, d=0.5, ...)) or a settings record"
        )
    return replace(params, **settings)


def params_for(
    model: str,
    *,
    features: str | None = None,
    trees: int | None = None,
    train_on: str | None = None,
    own: Mapping[str, object] | None = None,
    **common,
) -> Params:
    """The settings record of `model` (a registered name) from the API's and the CLI's names;
    None is "not given". `own`: any other of the model's own settings, by name. A setting the
    model does not have is a SettingsError naming it (its `setting`, the model's `reason`):
    the one place that refuses them."""
    from .registry import model_names, registered

    if model not in model_names():
        raise SettingsError(f"model must be one of {model_names()}, got {model!r}")
    given = {"features": features, "trees": trees, "train_on": train_on} | dict(own or {})
    return registered(model).params_from(common, given)


@dataclass(frozen=True, kw_only=True)
class FitSettings:
    """A fit's settings in the API's and the CLI's names, whatever the model: what `smarla
    train` and `analyse` build once from their options and api.fit, analyse and select_level
    take whole. None is "not given" (the model's default). Checked when made, by the model's
    own record (params_for: the hybrid refuses SMARLA's features, trees and train_on, naming
    the setting)."""

    model: str = DEFAULT_MODEL
    d: float | None = None
    features: str | None = None
    trees: int | None = None
    train_on: str | None = None
    seed: int = DEFAULT_SEED
    false_alarm_rate: float | None = DEFAULT_FALSE_ALARM_RATE
    confidence: float | None = None
    # The model's other settings by name (a plug-in's; `smarla train --set NAME=VALUE`).
    own: Mapping[str, object] = field(default_factory=dict)
    # The memory bound: logs holding more steps are fitted on an episode-stratified sample
    # of at most this many (corpus.sampling; drawn by `seed`); None: every step, whatever
    # the size. How the logs are read, not a setting of any model.
    max_steps: int | None = DEFAULT_MAX_STEPS

    def __post_init__(self) -> None:
        if self.max_steps is not None:
            whole("max_steps", self.max_steps, minimum=1)
        self.params()

    def params(self) -> Params:
        """The model's own settings record."""
        given = asdict(self)
        del given["max_steps"]
        return params_for(**given)

    @classmethod
    def of(cls, settings: FitSettings | None = None, **keywords) -> FitSettings:
        """`settings` (default: the defaults) with `keywords` in place of some of its fields:
        how the API takes a record, keywords, or both."""
        return cls(**keywords) if settings is None else replace(settings, **keywords)


def check_common(params: Params) -> None:
    if params.d is not None and not (_is_number(params.d) and params.d > 0):
        raise SettingsError(f"abstraction level d must be a finite number > 0, got {params.d}")
    whole("seed", params.seed, minimum=0)
    if not (_is_number(params.holdout) and 0 <= params.holdout < 1):
        raise SettingsError(f"holdout must be a share in [0, 1), got {params.holdout!r}")
    rate = params.false_alarm_rate
    if rate is not None and not (_is_number(rate) and 0 < rate < 1):
        raise SettingsError(f"false-alarm rate must be in (0, 1), got {rate}")
    confidence = params.confidence
    if confidence is not None:
        if not (_is_number(confidence) and 0 < confidence < 1):
            raise SettingsError(f"confidence must be in (0, 1), got {confidence!r}")
        if rate is None:
            raise SettingsError("a confidence needs a false-alarm rate (the budget it is about)")


def one_of(name: str, value, allowed) -> None:
    if value not in allowed:
        raise SettingsError(f"{name} must be one of {tuple(allowed)}, got {value!r}")


def whole(name: str, value, *, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise SettingsError(f"{name} must be a whole number >= {minimum}, got {value!r}")


def _is_number(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value)
