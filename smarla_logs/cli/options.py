"""Options shared by several commands: choices as enums (so `--help` lists them and the parser
checks them), numbers checked at parse time (a bad value is a usage error, exit 2), and the
groups of options that several commands take whole (FIT_OPTIONS, BACKEND_OPTIONS)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from ..base.errors import SettingsError
from ..monitors import (
    DEFAULT_FALSE_ALARM_RATE,
    DEFAULT_FEATURES,
    DEFAULT_MAX_STEPS,
    DEFAULT_MODEL,
    DEFAULT_SEED,
    DEFAULT_TRAIN_ON,
    KINDS,
    TRAIN_ON,
    model_names,
)
from .common import check_address, deferred_help, output_mode, usage_error
from .option_groups import OptionGroup
from .words import said

# The forest's random_state must fit in 32 bits (sklearn); episode ids are uint64 in the log
# format but read as int64 columns, so record seeds stay below 2**63.
MAX_FOREST_SEED = 2**32 - 1
MAX_RECORD_SEED = 2**63 - 1


# The settings' own choices, so that the parser offers what a fit takes.
Features = StrEnum("Features", KINDS)
TrainOn = StrEnum("TrainOn", TRAIN_ON)
# The registered models (the shipped ones and any installed plug-in's: registry.py), by their
# entry points' names: parsing loads no model's class (scikit-learn's import is most of a
# second); --help loads them to describe them (deferred_help), a fit the one it fits.
Model = StrEnum("Model", model_names())

DEFAULT_MODEL_OPTION = Model(DEFAULT_MODEL)
DEFAULT_FEATURES_OPTION = Features(DEFAULT_FEATURES)
DEFAULT_TRAIN_ON_OPTION = TrainOn(DEFAULT_TRAIN_ON)


class LevelMethod(StrEnum):
    calibrated = "calibrated"
    paper = "paper"


class Scale(StrEnum):
    paper = "paper"
    small = "small"
    tiny = "tiny"


def _unit_interval(value: float | None) -> float | None:
    if value is not None and not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise typer.BadParameter(f"must be a number in [0, 1], got {value}")
    return value


def _open_unit_interval(value: float) -> float:
    if not (math.isfinite(value) and 0.0 < value < 1.0):
        raise typer.BadParameter(f"must be a number strictly between 0 and 1, got {value}")
    return value


def _positive_finite(value: float | None) -> float | None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise typer.BadParameter(f"must be a finite number > 0, got {value}")
    return value


MonitorFileArgument = Annotated[Path, typer.Argument(metavar="MONITOR", help="monitor file")]
MonitorArgument = Annotated[
    str, typer.Argument(metavar="MONITOR", help="monitor file (or its URL)")
]
FeaturesOption = Annotated[Features, typer.Option(help="abstract-state features")]
TrainOnOption = Annotated[
    TrainOn,
    typer.Option(help="training rows: whole episodes (the paper) or every prefix"),
]


def _model_help() -> str:
    """Each registered model and what it is, the default first (README: Results compares the
    shipped ones)."""
    from ..monitors import models as registered_models

    models = registered_models()
    names = [DEFAULT_MODEL, *(name for name in models if name != DEFAULT_MODEL)]
    parts = [
        f"{name}{' (default)' * (name == DEFAULT_MODEL)}: {models[name].description}"
        for name in names
    ]
    return "; ".join(parts) + " (README: Results compares them)"


def _settings_help() -> str:
    """Each model's own settings that --set takes, with their defaults and the `help` of
    their record's field where it has one."""
    from ..monitors import models

    parts = []
    for name, kind in models().items():
        own = [
            f"{setting}={default!r}" + (f" ({words})" if words else "")
            for setting, default, words in kind.settings_help()
        ]
        if own:
            parts.append(f"{name}: {', '.join(own)}")
    return "one of the model's own settings (its settings record's names; repeat for more): " + (
        "; ".join(parts)
    )


ModelOption = Annotated[
    Model, typer.Option(help=deferred_help("the model to fit (each described here)", _model_help))
]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="NAME=VALUE",
        help=deferred_help("one of the model's own settings (described here)", _settings_help),
    ),
]
# SMARLA's settings, None when not given: the hybrid chooses its own, and refuses them.
ForestFeaturesOption = Annotated[
    Features | None, typer.Option(help="smarla model: abstract-state features [default: presence]")
]
ForestTrainOnOption = Annotated[
    TrainOn | None,
    typer.Option(
        help="smarla model: training rows, whole episodes (the paper) or every prefix "
        "[default: episodes]"
    ),
]
ForestTreesOption = Annotated[
    int | None, typer.Option(min=1, help="smarla model: trees in the random forest [default: 100]")
]
QuietOption = Annotated[
    bool, typer.Option("--quiet", "-q", help="print only the result lines (no progress, no tables)")
]
TreesOption = Annotated[int, typer.Option(min=1, help="trees in the random forest")]
ForestSeedOption = Annotated[
    int, typer.Option(min=0, max=MAX_FOREST_SEED, help="random seed of split and forest")
]
ThresholdOption = Annotated[
    float, typer.Option(callback=_unit_interval, help="decision threshold T, in [0, 1]")
]
LevelOption = Annotated[
    float | None,
    typer.Option(
        "--d",
        callback=_positive_finite,
        help="abstraction level d > 0 (default: chosen automatically)",
    ),
]
LagOption = Annotated[bool, typer.Option(help="score steps 0..t-1 at t (the authors' code)")]
FixedThresholdOption = Annotated[
    float | None,
    typer.Option(
        "--threshold",
        callback=_unit_interval,
        help="alarm at the paper's fixed threshold T on the upper bound instead of the "
        "monitor's own (calibrated) rule",
    ),
]
FalseAlarmRateOption = Annotated[
    float,
    typer.Option(
        callback=_open_unit_interval,
        help="false-alarm budget A: at most this share of safe episodes may ever alarm",
    ),
]


def _confidence(value: float | None) -> float | None:
    if value is not None and not (math.isfinite(value) and 0.0 < value < 1.0):
        raise typer.BadParameter(f"must be a number strictly between 0 and 1, got {value}")
    return value


ConfidenceOption = Annotated[
    float | None,
    typer.Option(
        callback=_confidence,
        help="the budget with this confidence C over the draw of calibration episodes "
        "(training-conditional; needs more episodes: docs/monitors.md); default: the marginal "
        "rule, the budget on average over draws",
    ),
]


MaxStepsOption = Annotated[
    int,
    typer.Option(
        min=0,
        help="the memory bound: logs holding more steps are fitted on an episode-stratified "
        "sample of at most this many (whole episodes, both labels in proportion, drawn by "
        "--seed, the rest left unread; split and calibrated as any logs); 0: every step "
        "(docs/scale.md)",
    ),
]


class Backend(StrEnum):
    processes = "processes"
    ray = "ray"


BackendOption = Annotated[
    Backend | None,
    typer.Option(
        help="run the per-file work (reading, replaying, recording shards) and the tree fits "
        'as tasks: local processes, or Ray (pip install -e ".[ray]"; see docs/scale.md)'
    ),
]
JobsOption = Annotated[
    int,
    typer.Option(min=1, help="parallel tasks: local processes, or a local Ray instance's CPUs"),
]
AddressOption = Annotated[
    str | None,
    typer.Option(
        help="--backend ray: the address of a running cluster (auto: the one `ray start` "
        "began on this machine); default: a local instance started for this run"
    ),
]
JsonOption = Annotated[
    bool,
    typer.Option(
        "--json", help="print one JSON document of the results on stdout and nothing else"
    ),
]
TrustAgentOption = Annotated[
    bool,
    typer.Option(
        help="let stable-baselines3 unpickle an --agent zip that cannot be read as data "
        "(this runs code from the file: only for a zip you trust)"
    ),
]
StrictOption = Annotated[
    bool,
    typer.Option(
        "--strict",
        help="stop on a damaged log (nothing written), with the exit code `inspect --check` "
        "gives it: 2 damaged with nothing lost, 3 episodes lost or possibly lost; without it "
        "the episodes it holds are used and each damaged file is warned of",
    ),
]
AllowTrainingOption = Annotated[
    bool,
    typer.Option(
        "--allow-training-episodes",
        help="report on episodes the monitor was fitted or calibrated on (found by content, "
        "whatever the file is called), marked as such; without it they are refused",
    ),
]
OverwriteOption = Annotated[
    bool, typer.Option(help="replace files of the output's names that exist already")
]
ReplaceOutputOption = Annotated[
    bool,
    typer.Option(
        "--overwrite",
        help="replace the output where it exists (a folder of smarla's output whole: none "
        "of its files stays; one holding files smarla did not write is refused even so)",
    ),
]


def fit_settings(
    d: LevelOption = None,
    features: ForestFeaturesOption = None,
    trees: ForestTreesOption = None,
    seed: ForestSeedOption = DEFAULT_SEED,
    train_on: ForestTrainOnOption = None,
    false_alarm_rate: FalseAlarmRateOption = DEFAULT_FALSE_ALARM_RATE,
    confidence: ConfidenceOption = None,
    model: ModelOption = DEFAULT_MODEL_OPTION,
    own: SetOption = None,
    max_steps: MaxStepsOption = DEFAULT_MAX_STEPS,
):
    """The fit's settings (api.FitSettings) from the options of train and analyse, made before
    any log is read: a setting the model refuses (SMARLA's, given with the hybrid) is a usage
    error against its option, with the settings record's reason; --set's against --set."""
    from .. import api

    settings = _own_settings(own or [])
    try:
        return api.FitSettings(
            model=model.value,
            d=d,
            features=_value(features),
            trees=trees,
            seed=seed,
            train_on=_value(train_on),
            false_alarm_rate=false_alarm_rate,
            confidence=confidence,
            own=settings,
            max_steps=max_steps or None,
        )
    except SettingsError as exc:
        if exc.setting in settings:
            raise typer.BadParameter(
                said(exc.args[0], via_set=settings), param_hint="'--set'"
            ) from None
        if exc.setting is None:
            raise
        raise usage_error(exc) from None


def _own_settings(pairs: list[str]) -> dict[str, object]:
    """--set NAME=VALUE pairs as settings: a number, true/false/none, or else the text (the
    model's record checks the value)."""
    settings = {}
    for pair in pairs:
        name, equals, text = pair.partition("=")
        if not equals or not name.isidentifier():
            raise typer.BadParameter(f"expected NAME=VALUE, got {pair!r}", param_hint="'--set'")
        if name in settings:
            raise typer.BadParameter(f"{name} given twice", param_hint="'--set'")
        settings[name] = _setting_value(text)
    return settings


def _setting_value(text: str):
    named = {"true": True, "false": False, "none": None}
    if text.lower() in named:
        return named[text.lower()]
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _value(option):
    """An enum option's value, None when not given."""
    return None if option is None else option.value


# train's fit options; analyse chooses the level per case, so it has no --d.
FIT_OPTIONS = OptionGroup(fit_settings)
FIT_OPTIONS_WITHOUT_LEVEL = OptionGroup(fit_settings, leave_out=("d",))


@dataclass(frozen=True)
class BackendChoice:
    """--backend, --jobs and --address as a command was given them (backend None: none)."""

    backend: Backend | None
    jobs: int
    address: str | None

    @property
    def tasks(self) -> bool:
        """Whether the work runs as tasks (a backend, or more than one job)."""
        return self.backend is not None or self.jobs > 1


def backend_choice(
    backend: BackendOption = None, jobs: JobsOption = 1, address: AddressOption = None
) -> BackendChoice:
    check_address(backend, address)
    return BackendChoice(backend, jobs, address)


BACKEND_OPTIONS = OptionGroup(backend_choice)


@dataclass(frozen=True)
class Printing:
    """--quiet and --json as a command was given them; building it sets the run's output mode
    (common.output_mode)."""

    quiet: bool
    as_json: bool


def printing(quiet: QuietOption = False, as_json: JsonOption = False) -> Printing:
    output_mode(quiet=quiet, as_json=as_json)
    return Printing(quiet, as_json)


def _printing_json_first(as_json: JsonOption = False, quiet: QuietOption = False) -> Printing:
    return printing(quiet, as_json)


# Built after the command's other groups (it comes last): their usage errors come first.
PRINT_OPTIONS = OptionGroup(printing)
PRINT_OPTIONS_JSON_FIRST = OptionGroup(_printing_json_first)


@dataclass(frozen=True)
class OutputChoice:
    """--overwrite (the output's) and --strict (the logs' reading) as a command was given them."""

    overwrite: bool
    strict: bool


def output_choice(
    overwrite: ReplaceOutputOption = False, strict: StrictOption = False
) -> OutputChoice:
    return OutputChoice(overwrite, strict)


# The commands that read logs and write one output of their own.
OUTPUT_OPTIONS = OptionGroup(output_choice)
