"""A fit's settings in the API's and the CLI's names, whatever the model: FitSettings, what
they build once and pass whole, and params_for, which turns those names into the model's own
settings record (the registered model's `Params`, settings.py)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace

from ..base.errors import SettingsError
from .registry import DEFAULT_MODEL, model_names, registered
from .rule.calibration import DEFAULT_FALSE_ALARM_RATE
from .settings import DEFAULT_MAX_STEPS, DEFAULT_SEED, NAMED_SETTINGS, Params, whole


def params_for(
    model: str,
    *,
    d: float | None = None,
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
    if model not in model_names():
        raise SettingsError(f"model must be one of {model_names()}, got {model!r}")
    own = dict(own or {})
    named = sorted(set(own) & set(NAMED_SETTINGS))
    if named:
        raise SettingsError(
            f"{named[0]} is a setting of its own name: give it as such, not as the "
            f"{model} model's own",
            setting=named[0],
        )
    given = {"d": d, "features": features, "trees": trees, "train_on": train_on} | own
    return registered(model).params_from(common, given)


@dataclass(frozen=True, kw_only=True)
class FitSettings:
    """A fit's settings in the API's and the CLI's names, whatever the model: what `smarla
    train` and `analyse` build once from their options and api.fit, analyse and select_level
    take whole. None is "not given" (the model's default). Checked when made, by the model's
    own record (params_for: the hybrid refuses SMARLA's features, trees and train_on, a model
    without abstract states a level d, naming the setting)."""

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
