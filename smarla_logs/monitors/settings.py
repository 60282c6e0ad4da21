"""The fit's settings: one default each, one frozen parameter record per model.

Settings are what a fit is asked for (apart from what it learns: MonitorInfo). SMARLA's forest
reads the abstract-state features, its number of trees and its training rows; the hybrid
chooses its own features, trees and rows, so any of those given to it is an error that names
the setting (never silently ignored). Each record checks its values when made. FitSettings is
the same in the API's and the CLI's names, whatever the model: what they build once and pass
whole (params_for turns it into the model's record).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace

from ..errors import SettingsError
from .calibration import DEFAULT_FALSE_ALARM_RATE
from .features import KINDS, PRESENCE, TRAIN_ON
from .step_features import FEATURE_SETS
from .step_features import HYBRID as HYBRID_FEATURES

SMARLA, HYBRID = "smarla", "hybrid"
DEFAULT_MODEL = HYBRID  # a registered model's name (registry.py: the models found)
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
SMARLA_CRITERIA = ("upper", "probability", "lower")  # the forest's per-step statistics


@dataclass(frozen=True)
class SmarlaParams:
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
    n_trees: int = DEFAULT_TREES
    train_on: str = DEFAULT_TRAIN_ON
    seed: int = DEFAULT_SEED
    holdout: float = DEFAULT_HOLDOUT
    false_alarm_rate: float | None = DEFAULT_FALSE_ALARM_RATE
    confidence: float | None = None  # None: the marginal rule; C: the budget with confidence C
    statistic: str = "upper"
    prefixes_per_episode: int | None = None
    refit: bool | None = None

    model = SMARLA

    def __post_init__(self) -> None:
        _check_common(self)
        _one_of("features", self.features, KINDS)
        _one_of("train_on", self.train_on, TRAIN_ON)
        _one_of("statistic", self.statistic, SMARLA_CRITERIA)
        _whole("trees", self.n_trees, minimum=1)
        if self.prefixes_per_episode is not None:
            _whole("prefixes_per_episode", self.prefixes_per_episode, minimum=1)
            if self.train_on != "prefixes":
                raise SettingsError(
                    f"prefixes_per_episode={self.prefixes_per_episode!r} samples training "
                    f"prefixes: it goes with train_on='prefixes', not {self.train_on!r}",
                    setting="prefixes_per_episode",
                )
        if self.refit is not None and not (self.false_alarm_rate is None and self.holdout > 0):
            raise SettingsError(
                f"refit={self.refit!r} is for the fixed rule on a split (false_alarm_rate=None, "
                "holdout > 0): a calibrated forest is never refitted (its calibration episodes "
                "must stay unseen), and with holdout=0 there is no split to refit after",
                setting="refit",
            )


@dataclass(frozen=True)
class HybridParams:
    """The boosted monitor's fit. feature_set "hybrid" (the default) chooses its design on the
    fit episodes (choose=False keeps the model's own P, as the level search compares levels
    by); "step" is the per-step classifier baseline. d=None: a design that reads abstract
    states is judged at the provisional level. choose goes with the hybrid feature set only
    (None: choose); given with "step", an error. Split and rule as SmarlaParams."""

    d: float | None = None
    feature_set: str = HYBRID_FEATURES
    seed: int = DEFAULT_SEED
    holdout: float = DEFAULT_HOLDOUT
    false_alarm_rate: float | None = DEFAULT_FALSE_ALARM_RATE
    confidence: float | None = None  # None: the marginal rule; C: the budget with confidence C
    choose: bool | None = None

    model = HYBRID

    def __post_init__(self) -> None:
        _check_common(self)
        _one_of("feature set", self.feature_set, FEATURE_SETS)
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


Params = SmarlaParams | HybridParams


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

    def __post_init__(self) -> None:
        self.params()

    def params(self) -> Params:
        """The model's own settings record."""
        return params_for(**asdict(self))

    @classmethod
    def of(cls, settings: FitSettings | None = None, **keywords) -> FitSettings:
        """`settings` (default: the defaults) with `keywords` in place of some of its fields:
        how the API takes a record, keywords, or both."""
        return cls(**keywords) if settings is None else replace(settings, **keywords)


def _check_common(params: Params) -> None:
    if params.d is not None and not (_is_number(params.d) and params.d > 0):
        raise SettingsError(f"abstraction level d must be a finite number > 0, got {params.d}")
    _whole("seed", params.seed, minimum=0)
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


def _one_of(name: str, value, allowed) -> None:
    if value not in allowed:
        raise SettingsError(f"{name} must be one of {tuple(allowed)}, got {value!r}")


def _whole(name: str, value, *, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise SettingsError(f"{name} must be a whole number >= {minimum}, got {value!r}")


def _is_number(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value)
