"""Options shared by several commands: choices as enums (so `--help` lists them and the parser
checks them) and numbers checked at parse time (a bad value is a usage error, exit 2)."""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Annotated

import typer

from ..monitors import DEFAULT_FEATURES, DEFAULT_MODEL, DEFAULT_TRAIN_ON, HYBRID, SMARLA

# The forest's random_state must fit in 32 bits (sklearn); episode ids are uint64 in the log
# format but read as int64 columns, so record seeds stay below 2**63.
MAX_FOREST_SEED = 2**32 - 1
MAX_RECORD_SEED = 2**63 - 1


class Features(StrEnum):
    presence = "presence"
    frequency = "frequency"


class TrainOn(StrEnum):
    episodes = "episodes"
    prefixes = "prefixes"


class Model(StrEnum):
    smarla = SMARLA
    hybrid = HYBRID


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


FeaturesOption = Annotated[Features, typer.Option(help="abstract-state features")]
TrainOnOption = Annotated[
    TrainOn,
    typer.Option(help="training rows: whole episodes (the paper) or every prefix"),
]
ModelOption = Annotated[
    Model,
    typer.Option(
        help="hybrid (default): a boosted model on the Q-values combined with the best single "
        "Q statistic, or the design its fit episodes say warns earlier (the model alone, the "
        "model with abstract-state risk, the statistic alone); smarla: "
        "the paper's forest over abstract states (README: Results compares them)"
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
OverwriteOption = Annotated[
    bool, typer.Option(help="replace files of the output's names that exist already")
]
