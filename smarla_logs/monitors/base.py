"""What every monitor is: the `Monitor` base, its file record, its risk curves, the checks
and calibration every fit shares, and the registry that opens a monitor file of any kind.

A model is a subclass that names its `Params` (its settings record) and implements `_fit`,
`fit_uncalibrated`, `_params_of_file`, `risk_curves`, `online`, `_contents` and `from_file`;
its class attributes and properties answer what callers ask of a model (its label, criteria,
bounds, the statistic of its fixed rule, its settings, its comparison candidates), so that no
caller names a model. It is found by the name it registers under the `smarla.monitors` entry
point (registry.py).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import MISSING, asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from .. import __version__
from ..base.errors import MonitorError, SettingsError
from ..corpus import Corpus, CorpusSample, local_copy
from .abstraction import QIrrelevanceAbstraction, count_states
from .digests import file_records
from .holdout import HoldoutReport
from .monitor_file import (
    MONITOR_FORMAT,
    LayoutError,
    read_monitor_file,
    version_note,
    write_monitor,
)
from .registry import model_class
from .rule.calibration import AlarmRule, calibrate, episodes_needed, percent
from .seen_episodes import corpus_record, decode
from .settings import (
    COMMON_SETTINGS,
    DEFAULT_FEATURES,
    DEFAULT_TRAIN_ON,
    Params,
    calibrating,
    with_settings,
)

Z = 1.96
# The model of files written before info.model existed: the first model had no name to write.
FILES_WITHOUT_MODEL = "smarla"
# Progress of a fit: (phase, units of it done, units in all, what it is doing now); the
# phases are "design" and "level".
Progress = Callable[[str, int, int, str], None]


@dataclass(frozen=True)
class MonitorInfo:
    """A monitor file's record: where the monitor came from and what it learned (the level and
    trees it has, its alarm rule). Written whole into the file's header."""

    case: str
    n_actions: int
    action_names: list[str]
    d: float
    features: str
    trees: int
    seed: int
    agent_sha256: str
    corpus_fingerprint: str
    train_episodes: int
    train_unsafe: int
    # How the fit split its episodes and scored the held-out ones (holdout.py); None: a fit on
    # every episode ({} in the file).
    holdout_report: HoldoutReport | None = None
    train_on: str = DEFAULT_TRAIN_ON  # or "prefixes": the forest's training rows
    # The rule that decides an alarm (calibration.py); monitor files written before the rule
    # existed load with the paper's fixed one.
    alarm_rule: dict = field(default_factory=lambda: AlarmRule.fixed().to_dict())
    library_version: str = __version__
    model: str = FILES_WITHOUT_MODEL  # the registered name of its model (or a file_models name)
    feature_importance: dict = field(default_factory=dict)  # hybrid/step: share of split gain
    # Each action's Q-value range on the training logs ({"low": [...], "high": [...]}), for
    # `smarla check` to tell how much of new logs lies outside it; {} in files written before.
    q_range: dict = field(default_factory=dict)
    state_dim: int | None = None  # observation size of the training logs (None: not recorded)
    # `smarla calibrate`'s records, oldest first: the logs that set each new rule, the rule it
    # replaced (recalibration.py)
    recalibrations: list = field(default_factory=list)
    # The training logs' files and sha256 ([] in files written before), so that `smarla
    # calibrate` can refuse the logs the model was fitted on.
    train_files: list = field(default_factory=list)
    # A digest per episode it was fitted or calibrated on, by content (seen_episodes.py), so
    # that the verbs judging it on logs count them whatever the files are called; None in
    # files written before.
    episode_digests: str | None = None
    # Where the logs held more steps than the fit's budget (--max-steps): the
    # episode-stratified sample it was fitted and calibrated on, of what
    # (corpus.CorpusSample's record); None: every episode of the logs.
    sample: dict | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.holdout_report, HoldoutReport | None):  # a file's record
            object.__setattr__(
                self, "holdout_report", HoldoutReport.from_record(self.holdout_report)
            )

    def to_record(self) -> dict:
        """As a monitor file's header holds it."""
        record = asdict(self)
        report = self.holdout_report
        record["holdout_report"] = {} if report is None else report.to_record()
        if record["sample"] is None:  # a fit on every episode: the file as it was before
            del record["sample"]
        return record

    @classmethod
    def of(cls, corpus: Corpus, **learned) -> MonitorInfo:
        """The record of a monitor fitted on `corpus`: the corpus's provenance, and `learned`."""
        meta = corpus.metadata[0]
        return cls(
            case=corpus.case,
            n_actions=corpus.n_actions,
            action_names=list(meta.action_names),
            agent_sha256=meta.agent_sha256,
            corpus_fingerprint=corpus.fingerprint(),
            train_episodes=corpus.n_episodes,
            train_unsafe=int(corpus.unsafe.sum()),
            q_range=q_range_of(corpus),
            state_dim=meta.state_dim,
            train_files=file_records(
                sorted({corpus.files[i] for i in corpus.file_index}), names_only=True
            ),
            episode_digests=corpus_record(corpus),
            sample=None if corpus.sample is None else corpus.sample.to_record(),
            **learned,
        )

    @property
    def last_agent_sha256(self) -> str:
        """The agent of the logs that set the rule now in force (training or recalibration)."""
        if self.recalibrations:
            return self.recalibrations[-1]["agent_sha256"]
        return self.agent_sha256


def check_provenance(info: MonitorInfo) -> None:
    """The record's provenance fields have the shapes their readers expect (a ValueError
    otherwise: a malformed file, not a crash in `smarla check`)."""
    if info.q_range:
        low, high = info.q_range.get("low"), info.q_range.get("high")
        for values in (low, high):
            if not isinstance(values, list) or len(values) != info.n_actions:
                raise ValueError(f"q_range needs {info.n_actions} values per bound")
            if not all(_is_real(v) for v in values):
                raise ValueError("q_range values must be numbers")
    if info.state_dim is not None and (
        isinstance(info.state_dim, bool) or not isinstance(info.state_dim, int)
    ):
        raise ValueError(f"state_dim must be a whole number, got {info.state_dim!r}")
    for name, required in (("recalibrations", "agent_sha256"), ("train_files", "sha256")):
        records = getattr(info, name)
        if not isinstance(records, list) or not all(
            isinstance(record, dict) and required in record for record in records
        ):
            raise ValueError(f"{name} must be a list of records with {required!r}")
    if info.episode_digests is not None:
        decode(info.episode_digests)
    if info.sample is not None:
        CorpusSample.from_record(info.sample)
    for record in info.recalibrations:
        if "episode_digests" in record:
            decode(record["episode_digests"])
        if not isinstance(record["agent_sha256"], str):
            raise ValueError("a recalibration's agent_sha256 must be a string")
        AlarmRule.from_dict(record.get("replaced_rule") or AlarmRule.fixed().to_dict())


def _is_real(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def q_range_of(corpus: Corpus) -> dict:
    """Each action's Q-value range over the corpus's steps."""
    if corpus.n_steps == 0:
        return {}
    return {
        "low": [float(v) for v in corpus.q_values.min(axis=0)],
        "high": [float(v) for v in corpus.q_values.max(axis=0)],
    }


@dataclass
class RiskCurves:
    """One row per episode step, episodes in corpus order."""

    episode_index: np.ndarray
    t: np.ndarray
    p: np.ndarray
    sigma: np.ndarray
    low: np.ndarray
    up: np.ndarray
    unseen: np.ndarray  # unseen abstract states so far in the episode
    # Other per-step statistics a rule may read (the hybrid's Q statistics), by name.
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def value(self, criterion: str) -> np.ndarray:
        named = {"upper": self.up, "probability": self.p, "lower": self.low}
        return named[criterion] if criterion in named else self.extra[criterion]


class Monitor(ABC):
    """A fitted safety monitor: per-step risk of any corpus of its case, an alarm rule, an
    online form for a running agent, and a file.

    `params` are the settings it was fitted with (of a loaded file: as far as its record tells;
    SMARLA's refit to the same file); `info` is its file record; `calibration_curves` are the
    risk curves of its calibration episodes when this process fitted it (not saved)."""

    Params: ClassVar[type]  # its settings record (frozen dataclass; `model` its registered name)
    label: ClassVar[str]  # the kind in words, for errors
    description: ClassVar[str] = ""  # one line for --help: what it is
    file_models: ClassVar[tuple[str, ...]] = ()  # info.model names its files carry besides its own
    chooses_design: ClassVar[bool] = False  # picks its design on the fit episodes first
    reads_levels: ClassVar[bool] = False  # may read abstract states: a fit without d searches d
    paper_criteria: ClassVar[tuple[str, ...]] = ()  # the paper's fixed-T criteria it has
    has_bounds: ClassVar[bool] = False  # sigma, low and up mean something (a spread)
    fixed_statistic: ClassVar[str] = "probability"  # what the paper's fixed rule at T reads
    paper_level_search: ClassVar[bool] = False  # the paper's RQ4 level search applies
    candidates: ClassVar[tuple[str, ...]] = ()  # its candidates in the comparison
    abstraction: QIrrelevanceAbstraction | None  # None where its design reads no abstract states

    def __init__(self, info: MonitorInfo, params: Params | None = None):
        self.info = info
        self._params = params
        self.calibration_curves: RiskCurves | None = None

    # -- fitting ----------------------------------------------------------------------------
    @classmethod
    def fit(
        cls,
        corpus: Corpus,
        params: Params | None = None,
        /,
        *,
        on_progress: Progress | None = None,
        **settings,
    ):
        """Fits on `corpus` with `params` (or the model's defaults), any `settings` replacing
        some of them: `SafetyMonitor.fit(corpus, d=0.5, trees=20)`. A setting the model does
        not have is an error naming it. on_progress(phase, done, total, doing) follows it."""
        return cls._fit(corpus, with_settings(cls.Params, params, settings), on_progress)

    @classmethod
    @abstractmethod
    def _fit(cls, corpus: Corpus, params: Params, on_progress: Progress | None) -> Monitor: ...

    @classmethod
    @abstractmethod
    def fit_uncalibrated(
        cls, corpus: Corpus, params: Params, *, on_progress: Progress | None = None
    ) -> tuple[Monitor, str]:
        """The model fitted on every episode of `corpus`, no rule calibrated (the caller
        calibrates its own, as the comparison does), and the statistic its rule would read."""

    def _fitted_with(self, params: Params) -> Monitor:
        """Records the settings it was fitted with (a fit's last step); returns it."""
        self._params = params
        return self

    @property
    def params(self) -> Params:
        return self._params if self._params is not None else self._params_of_file()

    @abstractmethod
    def _params_of_file(self) -> Params: ...

    # -- settings ---------------------------------------------------------------------------
    @classmethod
    def params_from(cls, common: dict, given: dict) -> Params:
        """Its settings record from the settings every model has (`common`: d, seed, the rule's)
        and `given` (any other, by the API's names; None: not given). A setting its record
        does not have is a SettingsError naming it (`refusal`)."""
        own = {f.name for f in fields(cls.Params)} - set(COMMON_SETTINGS)
        chosen = {}
        for name, value in given.items():
            if value is None:
                continue
            if name in COMMON_SETTINGS:
                raise SettingsError(
                    f"{name} is a setting of every model: give it as such, not as the "
                    f"{cls.Params.model} model's own",
                    setting=name,
                )
            if name not in own:  # its record's names are the API's and the CLI's
                raise cls.refusal(name, value)
            chosen[name] = value
        return cls.Params(**common, **chosen)

    @classmethod
    def refusal(cls, name: str, value) -> SettingsError:
        """The error of a setting `name` its record does not have."""
        names = ", ".join(name for name, _, _ in cls.settings_help()) or "none"
        return SettingsError(
            f"{name}={value!r} is not a setting of the {cls.Params.model} model "
            f"(its own settings: {names})",
            setting=name,
            reason=f"not a setting of the {cls.Params.model} model (its own: {names})",
        )

    @classmethod
    def settings_help(cls) -> list[tuple[str, object, str]]:
        """(name, default, help) of each of its own settings (all but the common ones), by the
        API's and the CLI's names: the record's fields, their defaults and `help` metadata."""
        out = []
        for f in fields(cls.Params):
            if f.name in COMMON_SETTINGS:
                continue
            default = None if f.default is MISSING else f.default
            out.append((f.name, default, f.metadata.get("help", "")))
        return out

    # -- what callers ask of it -------------------------------------------------------------
    @property
    def model_label(self) -> str:
        """Its model in words, as reports name it (per file: a model may have variants)."""
        return self.info.model

    @property
    def described_design(self) -> str:
        """Its design, with its level where it reads abstract states."""
        if self.n_states:
            return f"{self.design}, d={self.info.d:.4g} ({self.n_states} abstract states)"
        return self.design

    @property
    def model_text(self) -> str:
        """What `smarla train` says it fitted, besides the level."""
        return self.design

    @property
    def comparison_features(self) -> str:
        """The abstract-state features the comparison's candidates use beside it."""
        return DEFAULT_FEATURES

    @classmethod
    def comparison_candidates(
        cls, *, d: float, features: str, seed: int, rate: float
    ) -> dict[str, Params]:
        """Its candidates in the comparison (names as `candidates`), each a settings record
        fitted through `fit_uncalibrated`."""
        return {}

    @classmethod
    def candidate_detail(
        cls, name: str, monitor: Monitor, statistic: str, *, d: float, features: str
    ) -> str:
        """The comparison's detail column of candidate `name` fitted as `monitor`."""
        return f"{monitor.design}, rule on {statistic}"

    # -- scoring ----------------------------------------------------------------------------
    @abstractmethod
    def risk_curves(self, corpus: Corpus, lag: bool = False) -> RiskCurves: ...

    @abstractmethod
    def online(self, threshold: float | None = None, alarm_on_unseen: bool = False):
        """The step-by-step monitor (online.py); threshold=None uses its own rule."""

    @property
    def rule(self) -> AlarmRule:
        return AlarmRule.from_dict(self.info.alarm_rule)

    @property
    @abstractmethod
    def n_states(self) -> int:
        """Abstract states of its vocabulary (0 when it reads none)."""

    @property
    @abstractmethod
    def design(self) -> str:
        """What it is, in words."""

    def statistic_description(self, statistic: str) -> str:
        """One sentence: what the per-step `statistic` (one its rule may read) is, for every
        place a rule on it is shown (a model says it of its own; this is the fallback)."""
        return f"{statistic}, a per-step statistic of this {self.label} monitor"

    # -- files ------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        n_features, extra, arrays = self._contents()
        header = {"format": MONITOR_FORMAT, "info": self.info.to_record(), "n_features": n_features}
        # The settings whole (holdout, refit, choose... that info does not hold): a loaded
        # monitor's params are the ones it was fitted with, not rebuilt from info.
        header["params"] = asdict(self.params)
        write_monitor(path, header | extra, arrays)

    @abstractmethod
    def _contents(self) -> tuple[int, dict, dict[str, np.ndarray]]:
        """(features its model reads, header entries besides format/info/n_features, arrays)."""

    @classmethod
    @abstractmethod
    def from_file(cls, header: dict, arrays: dict) -> Monitor: ...

    @classmethod
    def check_shapes(cls, header: dict, shapes: dict[str, tuple]) -> None:
        """Raises ValueError if arrays of these shapes (by name) cannot be this model's, before
        they are read (a model whose sizes its settings bound says so here)."""
        return  # the forest's sizes are checked with its arrays (forest.py)

    def check_fits(self, corpus: Corpus) -> None:
        """Refuses logs this monitor cannot read: no episodes, another case or action count,
        non-finite Q-values (one MonitorError line)."""
        check_corpus_fits(corpus, self.info.case, self.info.n_actions)

    @classmethod
    def load(cls, path: str | Path) -> Monitor:
        """A monitor file of this class (`Monitor.load`: of any kind); `path` may be a URL."""
        monitor = load_monitor(path)
        if not isinstance(monitor, cls):
            raise MonitorError(f"{path}: a {monitor.info.model} monitor, not a {cls.label} one")
        return monitor

    # -- shared by the fits -----------------------------------------------------------------
    def _calibrated(
        self, held_out: Corpus, statistic: str, rate: float, confidence: float | None = None
    ) -> None:
        """Calibrates its rule on `held_out` (episodes its model never saw)."""
        rule, self.calibration_curves = self.rule_calibrated_on(
            held_out, statistic, rate=rate, confidence=confidence
        )
        self.info = replace(
            self.info,
            alarm_rule=rule.to_dict(),
            episode_digests=corpus_record(held_out, self.info.episode_digests),
        )

    def rule_calibrated_on(
        self, corpus: Corpus, statistic: str, *, rate: float, confidence: float | None
    ) -> tuple[AlarmRule, RiskCurves]:
        """(the split-conformal rule on `statistic` at false-alarm rate `rate` that the safe
        episodes of `corpus` set, the risk curves it read): the one way a fit and `smarla
        calibrate` calibrate a rule, on episodes the model never saw."""
        curves = self.risk_curves(corpus)
        rule = calibrate(
            curves.value(statistic),
            corpus.offsets,
            corpus.unsafe,
            rate,
            statistic=statistic,
            confidence=confidence,
        )
        return rule, curves


def fit_at_level(corpus: Corpus, params: Params, *, on_progress: Progress | None = None) -> Monitor:
    """The monitor of the model `params` are for, at their level, fitted and calibrated on
    the same split."""
    return model_class(params.model).fit(corpus, params, on_progress=on_progress)


def load_monitor(path: str | Path) -> Monitor:
    """A monitor file of any kind; `path` may be a URL."""
    path = Path(local_copy(path))
    header, arrays = read_monitor_file(path, before_loading=_check_shapes)
    try:
        kind = _kind_of(header)
        if kind is None:
            raise ValueError(f"unknown monitor model {header['info'].get('model')!r}")
        loaded = kind.from_file(header, arrays)
        loaded.rule  # noqa: B018 - validates the alarm rule now, not at its first use
        if "params" in header:  # files written before the record held them rebuild them
            loaded._fitted_with(_saved_params(kind, header["params"]))
        check_provenance(loaded.info)
        return loaded
    except MonitorError:
        raise
    except SettingsError as exc:
        raise MonitorError(f"{path}: malformed monitor file (its settings: {exc})") from None
    except LayoutError as exc:
        raise MonitorError(f"{path}: {exc} ({version_note(header)})") from None
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise MonitorError(f"{path}: malformed monitor file ({exc})") from None


def _saved_params(kind: type[Monitor], record) -> Params:
    if not isinstance(record, dict):
        raise TypeError("the settings record is not an object")
    return kind.Params(**record)  # an unknown or missing name is a TypeError


def _kind_of(header: dict) -> type[Monitor] | None:
    info = header.get("info")
    if not isinstance(info, dict):
        raise ValueError("the header's info is not a record")
    model = info.get("model", FILES_WITHOUT_MODEL)
    return model_class(model) if isinstance(model, str) else None


def _check_shapes(header: dict, shapes: dict[str, tuple]) -> None:
    """The model's own refusal of a file from its arrays' shapes, before they are read."""
    kind = _kind_of(header)
    if kind is not None:
        kind.check_shapes(header, shapes)


def check_corpus_fits(
    corpus: Corpus, case: str | None = None, n_actions: int | None = None
) -> None:
    """The corpus has episodes, of this case and action count, with finite Q-values."""
    if corpus.n_episodes == 0:
        raise MonitorError("the corpus holds no complete episodes")
    if case is not None and corpus.case != case:
        raise MonitorError(
            f"{corpus.files[0]}: logs of case {corpus.case!r}, monitor was trained on {case!r}"
        )
    if n_actions is not None and corpus.n_actions != n_actions:
        raise MonitorError(
            f"{corpus.files[0]}: logs have {corpus.n_actions} actions, monitor expects {n_actions}"
        )
    bad = ~np.isfinite(corpus.q_values).all(axis=1)
    if bad.any():
        step = int(np.flatnonzero(bad)[0])
        episode = int(np.searchsorted(corpus.offsets, step, side="right") - 1)
        file = corpus.files[corpus.file_index[episode]]
        raise MonitorError(
            f"{file}: episode {corpus.episode_id[episode]} has non-finite "
            f"Q-values at step {step - corpus.offsets[episode]}"
        )


def check_trainable(corpus: Corpus, calibrating: bool) -> bool:
    """A training corpus needs safe and unsafe episodes, and to calibrate, two of each.
    Returns whether it can be split (two of each)."""
    check_corpus_fits(corpus)
    labels = corpus.unsafe
    if labels.all() or not labels.any():
        raise MonitorError(
            f"{corpus.files[0]}: training corpus needs both safe and unsafe "
            f"episodes ({int(labels.sum())} of {len(labels)} unsafe)"
        )
    can_split = min(labels.sum(), (~labels).sum()) >= 2
    if calibrating and not can_split:
        raise MonitorError(
            f"{corpus.files[0]}: too few episodes to calibrate the alarm rule "
            f"({int(labels.sum())} unsafe, {int((~labels).sum())} safe; each needs >= 2)"
        )
    return bool(can_split)


def check_calibration_size(corpus: Corpus, params: Params) -> None:
    """With a confidence, the split's safe calibration episodes must be enough for a finite
    threshold; refused before any fit, naming how many are needed. (The marginal rule with
    too few is warned of, rule/checks.py, as it always was.)"""
    if params.confidence is None or params.false_alarm_rate is None or params.holdout <= 0:
        return
    rate, confidence = params.false_alarm_rate, params.confidence
    _, calibration = corpus.split(params.holdout, params.seed)
    n_safe = int((~corpus.unsafe[calibration]).sum())
    needed = episodes_needed(rate, confidence)
    if n_safe < needed:
        total_safe = int((~corpus.unsafe).sum())
        in_all = math.ceil(needed / params.holdout)
        raise MonitorError(
            f"{corpus.files[0]}: a {rate:.1%} false-alarm budget at {percent(confidence)} "
            f"confidence needs {needed} safe calibration episodes; the "
            f"{params.holdout:.0%} calibration share of these logs holds {n_safe} (of "
            f"{total_safe} safe): record about {in_all} safe episodes, or lower --confidence "
            "or raise --false-alarm-rate"
        )


def check_fittable(corpus: Corpus, params: Params, *, d: float | None = None) -> bool:
    """Refuses, before any fitting, a fit with `params` these logs cannot make: both labels
    (two of each to calibrate), enough calibration episodes for a confidence, and at level `d`
    (where one is given) two abstract states at least. Returns whether they can be split."""
    can_split = check_trainable(corpus, calibrating(params))
    check_calibration_size(corpus, params)
    if d is not None:
        check_level(corpus, d)
    return can_split


def check_level(corpus: Corpus, d: float) -> None:
    """A level must tell at least two abstract states apart on the training logs."""
    n_states = count_states(corpus.q_values, d)
    if n_states < 2:
        raise MonitorError(
            f"{corpus.files[0]}: abstraction level d={d:g} gives {n_states} abstract "
            "state on these logs, so the monitor could tell nothing apart; choose a smaller d"
        )
