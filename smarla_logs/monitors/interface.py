"""The monitor interface: what a model supplies, and what every model gets from `Monitor`.

A model supplies (docs/your-own-monitor.md starts from the smallest that `check_monitor`
passes):

- `Params`: its settings record, a frozen dataclass subclassing `Params` (settings.py) with its
  own fields only and `model`, its registered name, as a class attribute; it checks its own
  values in `check()` (a SettingsError naming the setting). The common ones (seed, holdout,
  false_alarm_rate, confidence) are the base record's;
- `fit_statistic(corpus, params, *, on_progress=None) -> (monitor, statistic)`: the model
  fitted on every episode of `corpus`, no rule, and the per-step statistic its rule will read
  ("probability" for its P, or one of its `extra`);
- `scores(corpus) -> Scores`: its statistic at every step (scores.py: P, with bounds and unseen
  abstract states only if it has them, other statistics by name), each episode scored alone;
- `arrays() -> {name: array}` and `from_arrays(arrays, *, info, header) -> monitor`: its
  fitted state as plain arrays for the file, and back (refusing arrays no fit could write
  with a ValueError: `read_arrays` checks shapes and finiteness);
- `label`, its kind in words (for errors), and `description` (one line for `--help`).

What it reads of a `Corpus` (smarla_logs.monitors.Corpus): `q_values` (steps, actions), in
episodes at `offsets` (episodes + 1), `unsafe` (episodes,), `step_episode` (each step's
episode), `step_t(corpus)` (each step's t), `subset(episodes)`.

It may supply, where the defaults (in brackets) do not fit it:
- `online_scorer(statistic)`: a fresh per-episode callable, a step's Q-values -> that step's
  `Scores` (floats), equal to replay's [the episode's prefix replayed at every step: exact, a
  step costs O(t)];
- `learned()`: what its file record says it learned (MonitorInfo's `d`, `features`, `trees`,
  `train_on`, `feature_importance`...) [nothing: those fields stay None, out of the file];
- `fit_design_first(corpus, params)`, with `chooses_design`: the design first, a level
  searched after [`fit`];
- `episode_probability(corpus)`: a whole-episode P, for the hold-out report's classification
  [none made]; `prepared(corpus, params)`: its own checks before a fit, and the settings the
  fit uses (SMARLA: a level telling two states apart) [params]; `keeps_split_fit(params)`;
- `file_entries()` (header entries besides format, info, params; `n_features`: what its model
  reads [0]) and `check_shapes(header, shapes)` (a refusal before any array is read);
- `has_bounds`, `lag_supported` (`scores(corpus, lag=True)`: step t scored from steps 0..t-1,
  the paper's replay) [no], `has_unseen`, `unseen_states(q_values)`, `n_states` [0], `design`
  [its description], `statistic_description`, `fixed_statistic`, `check_rule`, `candidates`,
  `comparison_candidates`, `params_from_info` (files written before they held their settings).

The base owns the rest: `fit` (the checks, the split, the fit on its fit part, the rule's
calibration on the other part, the hold-out report), `fit_uncalibrated`, `risk_curves` (a
model's scores as every caller reads them), `online` (the rule's sticky alarms over
`online_scorer`), `save`/`load` (the file format, its record and settings) and what callers ask
of a model (its criteria, bounds, settings, comparison candidates), so that no caller names a
model. It is found by the name it registers under the `smarla.monitors` entry point
(registry.py).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import MISSING, asdict, fields, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..base.errors import MonitorError, SettingsError
from ..base.words import Named, Worded
from ..corpus import Corpus, local_copy
from .corpus_checks import check_corpus_fits, check_fittable, check_trainable
from .episodes import episode_corpus
from .holdout import HoldoutReport
from .info import FILES_WITHOUT_MODEL, MonitorInfo, check_provenance
from .monitor_file import (
    MONITOR_FORMAT,
    LayoutError,
    read_monitor_file,
    version_note,
    write_monitor,
)
from .online import OnlineMonitor
from .registry import missing_model, model_class, model_package
from .rule.calibration import PAPER_THRESHOLD, AlarmRule, calibrate
from .scores import CRITERIA, RiskCurves, Scores
from .seen_episodes import corpus_record
from .settings import (
    COMMON_SETTINGS,
    DEFAULT_FEATURES,
    LEVEL,
    NAMED_SETTINGS,
    Params,
    calibrating,
    with_settings,
)

# Progress of a fit: (phase, units of it done, units in all, what it is doing now); the
# phases are "design" and "level".
Progress = Callable[[str, int, int, str], None]


class Monitor(ABC):
    """A fitted safety monitor: per-step risk of any corpus of its case, an alarm rule, an
    online form for a running agent, and a file.

    `params` are the settings it was fitted with (of a loaded file: as far as its record tells;
    SMARLA's refit to the same file); `info` is its file record; `calibration_curves` are the
    risk curves of its calibration episodes when this process fitted it (not saved). The base
    sets all three: a model's constructor is its own."""

    Params: ClassVar[type[Params]]  # its settings record (`model`: its registered name)
    label: ClassVar[str]  # the kind in words, for errors
    description: ClassVar[str] = ""  # one line for --help: what it is
    file_models: ClassVar[tuple[str, ...]] = ()  # info.model names its files carry besides its own
    chooses_design: ClassVar[bool] = False  # picks its design on the fit episodes first
    reads_levels: ClassVar[bool] = False  # may read abstract states: a fit without d searches d
    paper_criteria: ClassVar[tuple[str, ...]] = ()  # the paper's fixed-T criteria it has
    has_bounds: ClassVar[bool] = False  # its scores have a band (low, up): a spread
    lag_supported: ClassVar[bool] = False  # scores(corpus, lag=True): the paper's replay
    fixed_statistic: ClassVar[str] = "probability"  # what the paper's fixed rule at T reads
    paper_level_search: ClassVar[bool] = False  # the paper's RQ4 level search applies
    candidates: ClassVar[tuple[str, ...]] = ()  # its candidates in the comparison

    info: MonitorInfo  # set by the base (a fit's, a file's)
    _params: Params | None = None
    calibration_curves: RiskCurves | None = None

    # -- what a model supplies --------------------------------------------------------------
    @classmethod
    @abstractmethod
    def fit_statistic(
        cls, corpus: Corpus, params: Params, *, on_progress: Progress | None = None
    ) -> tuple[Monitor, str]:
        """The model fitted on every episode of `corpus` (no rule: the base calibrates it),
        and the per-step statistic its rule reads."""

    @abstractmethod
    def scores(self, corpus: Corpus) -> Scores:
        """Its statistic at every step of `corpus` (episodes scored alone, in corpus order);
        a model with `lag_supported` takes `lag=True` too."""

    @abstractmethod
    def arrays(self) -> dict[str, np.ndarray]:
        """Its fitted state as plain arrays (numbers, no objects), by name, for its file."""

    @classmethod
    @abstractmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], *, info: MonitorInfo, header: dict):
        """The monitor of a file's `arrays` (its record `info`, its whole `header`); a
        ValueError (or KeyError, TypeError) for arrays no fit could have written."""

    # -- what a model may supply ------------------------------------------------------------
    def learned(self) -> dict:
        """MonitorInfo's fields its fit fills in (d, features, trees, train_on, model,
        feature_importance...); those it has not stay None, out of its file."""
        return {}

    @classmethod
    def prepared(cls, corpus: Corpus, params: Params) -> Params:
        """The settings a fit on `corpus` uses, after the model's own checks of them against
        the logs (a MonitorError or SettingsError): the given ones by default."""
        return params

    @classmethod
    def level_probe(cls, corpus: Corpus, params: Params):
        """What judges its levels in the calibrated level search for less than a whole fit at
        each (an object with `trial(d, stage) -> WarningTrial`, passed to backend tasks), or
        None: each level is judged by its monitor fitted there, as SMARLA's are."""
        return None

    @classmethod
    def keeps_split_fit(cls, params: Params) -> bool:
        """Whether a fit with the fixed rule keeps the model of its split's fit part (no refit
        on every episode after its hold-out report); only for a model that predicts episodes."""
        return False

    def episode_probability(self, corpus: Corpus) -> np.ndarray | None:
        """P(unsafe) of each whole episode, where the model predicts one (the hold-out
        report's classification); None: it predicts steps only."""
        return None

    def online_scorer(self, statistic: str) -> Callable[[np.ndarray], Scores]:
        """A fresh scorer for one episode: a step's Q-values -> its Scores (floats), equal to
        replay's, with `statistic` (the rule's) among them. By default the prefix so far is
        replayed at every step: exact, O(t) a step."""
        steps: list[np.ndarray] = []

        def score(q_values: np.ndarray) -> Scores:
            steps.append(np.asarray(q_values, dtype=np.float64))
            last = self.scores(episode_corpus(self.info, np.vstack(steps)))
            row = {k: _last(getattr(last, k)) for k in ("p", "low", "up", "sigma", "unseen")}
            return Scores(**row, extra={k: _last(v) for k, v in last.extra.items()})

        return score

    def file_entries(self) -> dict:
        """JSON entries of its file's header besides format, info and params (`n_features`:
        what its model reads)."""
        return {}

    @classmethod
    def check_shapes(cls, header: dict, shapes: dict[str, tuple]) -> None:
        """Raises ValueError if arrays of these shapes (by name) cannot be this model's, before
        they are read (a model whose sizes its settings bound says so here)."""
        return

    def check_rule(self, rule: AlarmRule) -> None:
        """ValueError unless its scores have the statistic the file's `rule` reads."""
        rule.check_reads(CRITERIA, ("probability",))

    @property
    def has_unseen(self) -> bool:
        """Whether its scores count unseen abstract states (a design that reads them)."""
        return False

    def unseen_states(self, q_values: np.ndarray) -> np.ndarray | None:
        """Per row of Q-values, whether its abstract state is one the training episodes never
        visited (None: it reads no abstract states)."""
        return None

    @property
    def n_states(self) -> int:
        """Abstract states of its vocabulary (0 when it reads none)."""
        return 0

    @property
    def design(self) -> str:
        """What it is, in words."""
        return self.description or self.label

    def statistic_description(self, statistic: str) -> str:
        """One sentence: what the per-step `statistic` (one its rule may read) is, for every
        place a rule on it is shown (a model says it of its own; this is the fallback)."""
        return f"{statistic}, a per-step statistic of this {self.label} monitor"

    def params_from_info(self) -> Params:
        """Its settings as far as its file record tells (files written before they held
        their settings record)."""
        rule = self.rule
        return self.Params(
            seed=self.info.seed, false_alarm_rate=rule.false_alarm_rate, confidence=rule.confidence
        )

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
        not have is an error naming it. on_progress(phase, done, total, doing) follows it.

        The episodes are split (stratified, `holdout` of them held out); with a false-alarm
        rate the model is the one fitted on the fit part, and its rule is calibrated on the
        held-out part (calibration.py): it is not refitted on all episodes, the guarantee
        needs calibration episodes it never saw. With the fixed rule it is fitted on every
        episode (after a hold-out report of whole-episode predictions, where it makes them)."""
        params = with_settings(cls.Params, params, settings)
        return cls._fit_on_split(corpus, params, on_progress)

    @classmethod
    def fit_design_first(
        cls, corpus: Corpus, params: Params, *, on_progress: Progress | None = None
    ) -> Monitor | Params:
        """(`chooses_design`, no level given: fit_policy.fit) Its calibrated monitor (by default,
        by `fit`), or where the design its fit episodes support reads abstract states, the
        settings that fit that design at any level without choosing again (nothing fitted in
        full: the caller searches the level and fits the one it chooses)."""
        return cls.fit(corpus, params, on_progress=on_progress)

    @classmethod
    def _fit_split(cls, corpus: Corpus, params: Params) -> tuple[np.ndarray, np.ndarray] | None:
        """(fit, calibration) episodes of a fit with `params` (the one split), or None."""
        can_split = check_fittable(corpus, params)
        predicts = cls._predicts_episodes()
        if not (params.holdout > 0 and can_split and (calibrating(params) or predicts)):
            return None
        return corpus.split(params.holdout, params.seed)

    @classmethod
    def _fit_on_split(
        cls, corpus: Corpus, params: Params, on_progress, *, fit_statistic=None, used=None
    ) -> Monitor:
        """`fit`'s work: the model fitted on the fit episodes by `fit_statistic` (default: its
        own) with the settings `used` (default: `prepared`), its rule calibrated on the rest."""
        split = cls._fit_split(corpus, params)
        used = used if used is not None else cls.prepared(corpus, params)
        if split is None:
            return cls._fitted(corpus, used, on_progress, fit_statistic)[0]._with_params(params)
        fit_part, set_aside = split
        held_out = corpus.subset(set_aside)
        monitor, statistic = cls._fitted(corpus.subset(fit_part), used, on_progress, fit_statistic)
        probability = monitor.episode_probability(held_out)
        report = HoldoutReport.of_split(fit_part, set_aside, probability, held_out.unsafe)
        if calibrating(params):
            monitor._calibrate(held_out, statistic, params.false_alarm_rate, params.confidence)
        elif not cls.keeps_split_fit(params):
            monitor = cls._fitted(corpus, used, on_progress, fit_statistic)[0]
        monitor.info = replace(monitor.info, holdout_report=report)
        return monitor._with_params(params)

    @classmethod
    def fit_uncalibrated(
        cls, corpus: Corpus, params: Params, *, on_progress: Progress | None = None
    ) -> tuple[Monitor, str]:
        """The model fitted on every episode of `corpus`, no rule calibrated (the caller
        calibrates its own, as the comparison does), and the statistic its rule would read."""
        check_trainable(corpus, calibrating=False)
        monitor, statistic = cls._fitted(corpus, cls.prepared(corpus, params), on_progress)
        return monitor._with_params(params), statistic

    @classmethod
    def _fitted(
        cls, corpus: Corpus, params: Params, on_progress: Progress | None, fit_statistic=None
    ) -> tuple[Monitor, str]:
        fit_statistic = fit_statistic or cls.fit_statistic
        monitor, statistic = fit_statistic(corpus, params, on_progress=on_progress)
        learned = {
            "model": cls.Params.model,
            "alarm_rule": AlarmRule.fixed(PAPER_THRESHOLD, statistic).to_dict(),
        }
        monitor.info = MonitorInfo.of(corpus, seed=params.seed, **(learned | monitor.learned()))
        return monitor, statistic

    @classmethod
    def _predicts_episodes(cls) -> bool:
        return cls.episode_probability is not Monitor.episode_probability

    def _calibrate(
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

    def _with_params(self, params: Params | None) -> Monitor:
        """Records the settings it was fitted with (None: what its file says); returns it."""
        self._params = params
        return self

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

    @property
    def params(self) -> Params:
        return self._params if self._params is not None else self.params_from_info()

    # -- settings ---------------------------------------------------------------------------
    @classmethod
    def params_from(cls, common: dict, given: dict) -> Params:
        """Its settings record from the settings every model has (`common`: seed, the rule's)
        and `given` (its own and the level d, by the API's names; None: not given). A setting
        its record does not have is a SettingsError naming it (`refusal`)."""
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
        model = cls.Params.model
        if name == LEVEL:
            reason = f"the {model} model reads no abstract states: it has no level d"
            return SettingsError(
                Worded(Named(name, value), f": {reason}"), setting=name, reason=reason
            )
        names = ", ".join(name for name, _, _ in cls.settings_help()) or "none"
        return SettingsError(
            Worded(
                Named(name, value),
                f" is not a setting of the {model} model (its own settings: {names})",
            ),
            setting=name,
            reason=f"not a setting of the {model} model (its own: {names})",
        )

    @classmethod
    def settings_help(cls) -> list[tuple[str, object, str]]:
        """(name, default, help) of each of its own settings (all but those the API and the
        CLI name themselves: the common ones, d), by the API's and the CLI's names: the
        record's fields, their defaults and `help` metadata."""
        out = []
        for f in fields(cls.Params):
            if f.name in NAMED_SETTINGS:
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
        fitted through `fit_uncalibrated`: by default its own defaults at `seed` and `rate`."""
        return {name: cls.Params(seed=seed, false_alarm_rate=rate) for name in cls.candidates}

    @classmethod
    def candidate_detail(
        cls, name: str, monitor: Monitor, statistic: str, *, d: float, features: str
    ) -> str:
        """The comparison's detail column of candidate `name` fitted as `monitor`."""
        return f"{monitor.design}, rule on {statistic}"

    # -- scoring ----------------------------------------------------------------------------
    def risk_curves(self, corpus: Corpus, lag: bool = False) -> RiskCurves:
        """Its scores of every step of `corpus` as callers read them (every column filled in);
        logs it cannot read are a MonitorError, `lag` (the paper's replay of steps 0..t-1)
        for a model without it a SettingsError."""
        if lag and not self.lag_supported:
            raise SettingsError(
                Worded(
                    Named("lag", True), " is the paper's SMARLA replay; this monitor scores 0..t"
                )
            )
        self.check_fits(corpus)
        scores = self.scores(corpus, lag=True) if lag else self.scores(corpus)
        return RiskCurves.of(scores, corpus.step_episode, step_t(corpus))

    def online(self, threshold: float | None = None, alarm_on_unseen: bool = False):
        """The step-by-step monitor (`start_episode()`, `step(q_values) -> Risk`): replay's
        numbers and first alarms; threshold=None uses its own rule, a number the paper's
        fixed rule on `fixed_statistic`."""
        rule = self.rule if threshold is None else AlarmRule.fixed(threshold, self.fixed_statistic)
        return OnlineMonitor(self, rule, alarm_on_unseen)

    @property
    def rule(self) -> AlarmRule:
        return AlarmRule.from_dict(self.info.alarm_rule)

    def check_fits(self, corpus: Corpus) -> None:
        """Refuses logs this monitor cannot read: no episodes, another case or action count,
        non-finite Q-values (one MonitorError line)."""
        check_corpus_fits(corpus, self.info.case, self.info.n_actions)

    # -- files ------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        header = {"format": MONITOR_FORMAT, "info": self.info.to_record(), "n_features": 0}
        # The settings whole (holdout, refit, choose... that info does not hold): a loaded
        # monitor's params are the ones it was fitted with, not rebuilt from info.
        header["params"] = asdict(self.params)
        package = model_package(self.Params.model)  # a plug-in's: what to install to read it
        if package is not None:
            header["model_package"] = package
        write_monitor(path, header | self.file_entries(), self.arrays())

    @classmethod
    def load(cls, path: str | Path) -> Monitor:
        """A monitor file of this class (`Monitor.load`: of any kind, found by the name its
        file carries); `path` may be a URL."""
        return load_monitor(path, None if cls is Monitor else cls)


def step_t(corpus: Corpus) -> np.ndarray:
    """Each step's t within its episode (0 at its first step)."""
    return np.arange(corpus.n_steps) - corpus.offsets[:-1][corpus.step_episode]


def read_arrays(arrays: dict[str, np.ndarray], shapes: dict[str, tuple]) -> tuple[np.ndarray, ...]:
    """The arrays `shapes` names, in its order, as finite float64 arrays of those shapes: what
    a model's `from_arrays` takes of a file it must not trust (a ValueError naming the first
    that is missing, of another shape or not finite)."""
    out = []
    for name, shape in shapes.items():
        if name not in arrays:
            raise ValueError(f"the file holds no array {name!r}")
        array = np.asarray(arrays[name])
        if array.shape != tuple(shape) or array.dtype.kind not in "fiu":
            raise ValueError(f"array {name!r} must be {tuple(shape)} numbers, got {array.shape}")
        array = array.astype(np.float64)
        if not np.isfinite(array).all():
            raise ValueError(f"array {name!r} holds a value that is not a finite number")
        out.append(array)
    return tuple(out)


def _last(values):
    return None if values is None else np.asarray(values)[-1].item()


def fit_at_level(corpus: Corpus, params: Params, *, on_progress: Progress | None = None) -> Monitor:
    """The monitor of the model `params` are for, at their level, fitted and calibrated on
    the same split."""
    return model_class(params.model).fit(corpus, params, on_progress=on_progress)


def load_monitor(path: str | Path, kind: type[Monitor] | None = None) -> Monitor:
    """A monitor file of any kind (of `kind` only, where given: another is a MonitorError);
    `path` may be a URL."""
    path = Path(local_copy(path))

    def kind_of(header: dict) -> type[Monitor]:
        found = _kind_of(header) if kind is None else kind
        if not isinstance(header.get("info"), dict):
            raise ValueError("the header's info is not a record")
        if found is None and isinstance(header["info"].get("model"), str):
            raise missing_model(path, header)  # a file of a plug-in not installed here
        if found is None:
            raise ValueError(f"unknown monitor model {header['info'].get('model')!r}")
        model = header["info"].get("model", FILES_WITHOUT_MODEL)
        if kind is not None and model not in (kind.Params.model, *kind.file_models):
            raise MonitorError(f"{path}: a {model} monitor, not a {kind.label} one")
        return found

    def check_shapes(header: dict, shapes: dict[str, tuple]) -> None:
        kind_of(header).check_shapes(header, shapes)  # a refusal before the arrays are read

    header, arrays = read_monitor_file(path, before_loading=check_shapes)
    try:
        found = kind_of(header)
        info = MonitorInfo.from_record(header["info"])
        loaded = found.from_arrays(arrays, info=info, header=header)
        if not isinstance(loaded, found):
            raise TypeError(f"{found.__name__}.from_arrays made no {found.__name__}")
        loaded.info = info
        loaded.check_rule(loaded.rule)  # the rule validated now, not at its first use
        if "params" in header:  # files written before the record held them rebuild them
            loaded._with_params(_saved_params(found, header["params"]))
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
    kind = model_class(model) if isinstance(model, str) else None
    if kind is not None and not issubclass(kind, Monitor):
        raise MonitorError(f"monitor model {model!r} is not a Monitor subclass")
    return kind
