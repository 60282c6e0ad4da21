"""The author's kit: `check_monitor(model_class)` checks every duty a model owes the interface,
on a small corpus it makes itself, as scikit-learn's check_estimator checks an estimator. A
model's author runs it in their own tests; it returns the duties it checked and raises a
`MonitorDutyError` (an AssertionError) naming the first one broken.

The duties (DUTIES, in the order checked):
- "settings record": `Params` subclasses smarla_logs.monitors.Params, frozen, with `model` a
  name and a default for every field, its defaults JSON (the file holds them);
- "bad settings refused": a value of no kind for each of its own settings, an out-of-range
  common one, a setting it has not (a level d where it has none): each a SettingsError whose
  `setting` names it;
- "fit": `fit` on the kit's corpus makes an instance of the class, its rule calibrated to the
  asked budget on the held-out episodes, its settings those asked, its rule's statistic one its
  scores have;
- "scores": one finite value per step of every statistic, P in [0, 1], bounds exactly where
  `has_bounds` says (low <= P <= up), unseen states exactly where `has_unseen` says (a running
  count, `unseen_states`' own);
- "episodes scored alone": an episode's scores do not depend on the episodes beside it (replay
  by file equals replay of all);
- "lag": with `lag_supported`, step t's lagged scores are step t-1's; else lag is refused;
- "other logs refused": logs of another case or action count are a MonitorError;
- "reproducible fit": the same settings on the same episodes make the same scores;
- "the rule": the rule is the split-conformal one its calibration episodes' scores set;
- "file round trip": `save` then `load` give the same class, record, settings and scores;
- "damaged file refused": a truncated file, a missing array, an array of another shape or
  holding a NaN are a MonitorError (or, where that part is unused, load to the same scores);
- "online equals replay": step by step, on episodes it never saw, the online monitor's P,
  bounds, unseen states and alarms (its own rule, a fixed threshold, alarms on unseen states)
  equal replay's and its first alarm is replay's;
- "recalibration": `smarla calibrate`'s new rule on new logs, saved and loaded, reads the same;
- "describes itself": `smarla inspect`'s record is JSON, its design and its rule's statistic
  are said in words.
"""

from __future__ import annotations

import json
import math
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import MISSING, asdict, fields, is_dataclass
from pathlib import Path

import numpy as np

from ..base.errors import MonitorError, SettingsError
from ..corpus import Corpus
from .episodes import gap_corpus
from .interface import Monitor
from .monitor_file import read_monitor_file, write_monitor
from .rule.calibration import AlarmRule, calibrate, first_flagged
from .settings import COMMON_SETTINGS, LEVEL, Params

DUTIES = (
    "settings record",
    "bad settings refused",
    "fit",
    "scores",
    "episodes scored alone",
    "lag",
    "other logs refused",
    "reproducible fit",
    "the rule",
    "file round trip",
    "damaged file refused",
    "online equals replay",
    "recalibration",
    "describes itself",
)
RATE = 0.1  # the kit's false-alarm budget: its 30 calibration episodes can set a threshold
TOLERANCE = 1e-9  # online against replay: the same arithmetic, maybe in another order
BAD_COMMON = {"seed": -1, "holdout": 1.0, "false_alarm_rate": 0.0, "confidence": 1.5}


class MonitorDutyError(AssertionError):
    """A model broke one of its duties to the interface: `duty` names it (one of DUTIES)."""

    def __init__(self, model: str, duty: str, message: str):
        super().__init__(f"{model} breaks its duty {duty!r}: {message}")
        self.model, self.duty = model, duty


class _NoValue:
    """A value of no kind: what a settings record must refuse for each of its settings."""

    def __repr__(self) -> str:
        return "<a value of no kind>"


def check_monitor(
    model_class: type[Monitor], *, corpus: Corpus | None = None, settings: dict | None = None
) -> list[str]:
    """Checks `model_class` against every duty (DUTIES) and returns their names; the first
    one broken raises a MonitorDutyError naming it. `corpus`: the episodes to fit on (default:
    90 made ones of 3 actions whose unsafe ones close their Q-gap); `settings`: the model's
    settings for the kit's fits (default: its record's, at a 10% false-alarm budget)."""
    return _Check(model_class, corpus, dict(settings or {})).run()


class _Check:
    def __init__(self, kind: type[Monitor], corpus: Corpus | None, settings: dict):
        self.kind, self.settings = kind, {"false_alarm_rate": RATE} | settings
        self.name = getattr(kind, "__name__", repr(kind))
        self.train = corpus if corpus is not None else gap_corpus(90, seed=0)
        names = self.train.metadata[0].action_names
        self.test = gap_corpus(
            45, n_actions=len(names), seed=1, case=self.train.case, first_id=10_000
        )
        self.new = gap_corpus(
            60, n_actions=len(names), seed=2, case=self.train.case, first_id=20_000
        )

    def run(self) -> list[str]:
        with tempfile.TemporaryDirectory(prefix="check-monitor-") as folder:
            self.folder = Path(folder)  # the files it writes and forges
            for duty in DUTIES:
                check = getattr(self, "_" + duty.replace(" ", "_"))
                try:
                    check()
                except MonitorDutyError:
                    raise
                except Exception as exc:  # an error where a duty expects none names the duty
                    raise MonitorDutyError(
                        self.name, duty, f"{type(exc).__name__}: {exc}".strip()
                    ) from exc
        return list(DUTIES)

    def fail(self, duty: str, message: str) -> None:
        raise MonitorDutyError(self.name, duty, message)

    def expect(self, duty: str, condition: bool, message: str) -> None:
        if not condition:
            self.fail(duty, message)

    def expect_raises(
        self, duty: str, error: type[Exception], message: str, call: Callable, *args, **kw
    ) -> None:
        """The duty is kept where `call(*args, **kw)` refuses with `error`; where it returns,
        broken with `message` (another error, as anywhere, names the duty it was at)."""
        try:
            call(*args, **kw)
        except error:
            return
        self.fail(duty, message)

    # -- its settings ---------------------------------------------------------------------
    def _settings_record(self) -> None:
        duty, record = "settings record", getattr(self.kind, "Params", None)
        self.expect(
            duty,
            isinstance(self.kind, type) and issubclass(self.kind, Monitor),
            "the model is not a smarla_logs.monitors.Monitor subclass",
        )
        self.expect(
            duty,
            isinstance(record, type) and issubclass(record, Params),
            "its Params does not subclass smarla_logs.monitors.Params",
        )
        self.expect(
            duty,
            is_dataclass(record) and record.__dataclass_params__.frozen,
            "its Params is not a frozen dataclass",
        )
        self.expect(
            duty,
            isinstance(getattr(record, "model", None), str) and record.model,
            "its Params has no `model` (the name it is registered by)",
        )
        self.expect(
            duty,
            isinstance(getattr(self.kind, "label", None), str),
            "it has no `label` (its kind in words)",
        )
        missing = [
            f.name for f in fields(record) if f.default is MISSING and f.default_factory is MISSING
        ]
        self.expect(duty, not missing, f"its setting {missing[:1]} has no default")
        self.params = record(**self.settings)
        json.dumps(asdict(self.params))  # the file holds them
        self.rate = self.params.false_alarm_rate
        if self.rate is None or not self.params.holdout > 0:
            raise ValueError("the kit checks a calibrated fit: give a false_alarm_rate and holdout")

    def _bad_settings_refused(self) -> None:
        duty, record = "bad settings refused", self.kind.Params
        own = [f.name for f in fields(record) if f.name not in COMMON_SETTINGS]
        for name, value in [(n, _NoValue()) for n in own] + list(BAD_COMMON.items()):
            given = self.settings | {name: value}
            if name == "confidence":
                given["false_alarm_rate"] = self.rate
            self.refused(duty, name, value, lambda given=given: record(**given))
        self.refused(
            duty, "no_such_setting", 1, lambda: self.kind.params_from({}, {"no_such_setting": 1})
        )
        if LEVEL not in own:
            self.refused(duty, LEVEL, 0.5, lambda: self.kind.params_from({}, {LEVEL: 0.5}))

    def refused(self, duty: str, name: str, value, make) -> None:
        try:
            make()
        except SettingsError as exc:
            self.expect(
                duty,
                exc.setting == name,
                f"{name}={value!r} was refused naming the setting {exc.setting!r}, "
                f"not {name!r} ({exc})",
            )
            return
        self.fail(duty, f"{name}={value!r} was taken: a record refuses it with a SettingsError")

    # -- its fit and its scores -----------------------------------------------------------
    def _fit(self) -> None:
        duty = "fit"
        monitor = self.kind.fit(self.train, self.params)
        self.expect(duty, type(monitor) is self.kind, f"fit made a {type(monitor).__name__}")
        self.monitor, rule = monitor, monitor.rule
        self.expect(duty, monitor.params == self.params, "its params are not the ones asked for")
        names = (self.kind.Params.model, *self.kind.file_models)
        self.expect(
            duty,
            monitor.info.model in names,
            f"its record says model {monitor.info.model!r}, not one of {names}",
        )
        self.expect(
            duty,
            rule.kind == "calibrated" and rule.false_alarm_rate == self.rate,
            f"its rule is not calibrated to the {self.rate:.0%} budget: {rule.describe()}",
        )
        report = monitor.info.holdout_report
        self.expect(
            duty,
            report is not None and report.n_test and report.test_episodes,
            "its record holds no hold-out report of its split",
        )
        self.curves = monitor.risk_curves(self.test)
        self.expect(
            duty,
            rule.statistic in self.curves.names(),
            f"its rule reads {rule.statistic!r}, which its scores do not have",
        )

    def _scores(self) -> None:
        duty, monitor, curves = "scores", self.monitor, self.curves
        scores = monitor.scores(self.test)
        for name in curves.names():
            values = np.asarray(curves.value(name), dtype=np.float64)
            self.expect(duty, np.isfinite(values).all(), f"its {name} is not finite everywhere")
        self.expect(duty, ((curves.p >= 0) & (curves.p <= 1)).all(), "its P leaves [0, 1]")
        self.expect(
            duty,
            scores.has_bounds == monitor.has_bounds,
            f"has_bounds says {monitor.has_bounds}, its scores "
            f"{'have' if scores.has_bounds else 'lack'} bounds",
        )
        if scores.has_bounds:
            self.expect(
                duty,
                ((curves.low <= curves.p) & (curves.p <= curves.up)).all(),
                "its P lies outside its bounds",
            )
        self.expect(
            duty,
            scores.has_unseen == monitor.has_unseen,
            f"has_unseen says {monitor.has_unseen}, its scores "
            f"{'count' if scores.has_unseen else 'lack'} unseen states",
        )
        states = monitor.unseen_states(self.test.q_values)
        self.expect(
            duty,
            (states is None) == (not monitor.has_unseen),
            "unseen_states answers where has_unseen says otherwise",
        )
        if states is not None:
            running = _running_count(np.asarray(states, dtype=bool), self.test.offsets)
            self.expect(
                duty,
                np.array_equal(curves.unseen, running),
                "its unseen count is not the running count of unseen_states",
            )

    def _episodes_scored_alone(self) -> None:
        picked = [7, 2, 30]
        alone = self.monitor.risk_curves(self.test.subset(picked))
        rows = np.concatenate([np.arange(*_bounds(self.test, i)) for i in picked])
        for name in self.curves.names():
            same = _close(alone.value(name), self.curves.value(name)[rows])
            self.expect(
                "episodes scored alone",
                same,
                f"its {name} of episodes scored apart differs from theirs beside "
                "others: replay by file would not equal replay of all",
            )

    def _lag(self) -> None:
        duty = "lag"
        if not self.kind.lag_supported:
            taken = "lag=True was taken by a model without lag_supported"
            self.expect_raises(
                duty, SettingsError, taken, self.monitor.risk_curves, self.test, lag=True
            )
            return
        lagged = self.monitor.risk_curves(self.test, lag=True)
        later = self.curves.t > 0
        for name in ("p", "low", "up", "unseen"):
            now, before = getattr(lagged, name)[later], getattr(self.curves, name)[:-1][later[1:]]
            self.expect(
                duty, _close(now, before), f"its lagged {name} at t is not its {name} at t-1"
            )

    def _other_logs_refused(self) -> None:
        duty, n_actions = "other logs refused", self.train.n_actions
        for other, what in (
            (gap_corpus(6, n_actions=n_actions, case=self.train.case + "-other"), "case"),
            (gap_corpus(6, n_actions=n_actions + 1, case=self.train.case), "action count"),
        ):
            scored = f"logs of another {what} were scored, not refused"
            self.expect_raises(duty, MonitorError, scored, self.monitor.risk_curves, other)

    def _reproducible_fit(self) -> None:
        again = self.kind.fit(self.train, self.params).risk_curves(self.test)
        self.expect(
            "reproducible fit",
            np.array_equal(again.p, self.curves.p),
            "a second fit with the same settings on the same episodes scores otherwise",
        )

    def _the_rule(self) -> None:
        rule, report = self.monitor.rule, self.monitor.info.holdout_report
        held_out = self.train.subset(report.test_episodes)
        values = self.monitor.risk_curves(held_out).value(rule.statistic)
        expected = calibrate(
            values,
            held_out.offsets,
            held_out.unsafe,
            self.rate,
            statistic=rule.statistic,
            confidence=rule.confidence,
        )
        self.expect(
            "the rule",
            expected.threshold == rule.threshold,
            f"its threshold {rule.threshold} is not the {expected.threshold} its "
            "calibration episodes' scores set",
        )

    # -- its file -------------------------------------------------------------------------
    def _file_round_trip(self) -> None:
        duty, path = "file round trip", self.folder / "monitor.npz"
        for name, array in self.monitor.arrays().items():
            self.expect(
                duty,
                isinstance(array, np.ndarray) and array.dtype.kind != "O",
                f"its array {name!r} is not an array of numbers",
            )
        self.monitor.save(path)
        loaded = self.kind.load(path)
        self.expect(duty, type(loaded) is self.kind, f"load made a {type(loaded).__name__}")
        self.expect(duty, loaded.info == self.monitor.info, "its loaded record differs")
        self.expect(duty, loaded.params == self.monitor.params, "its loaded settings differ")
        self.expect(duty, loaded.rule == self.monitor.rule, "its loaded rule differs")
        self.expect(duty, loaded.design == self.monitor.design, "its loaded design differs")
        curves = loaded.risk_curves(self.test)
        for name in self.curves.names():
            self.expect(
                duty,
                np.array_equal(curves.value(name), self.curves.value(name)),
                f"the loaded monitor's {name} differs from the fitted one's",
            )
        self.path, self.loaded = path, loaded

    def _damaged_file_refused(self) -> None:
        duty = "damaged file refused"
        truncated = self.folder / "truncated.npz"
        truncated.write_bytes(self.path.read_bytes()[: self.path.stat().st_size // 2])
        refused = "a truncated file was loaded, not refused with a MonitorError"
        self.expect_raises(duty, MonitorError, refused, self.kind.load, truncated)
        header, arrays = read_monitor_file(self.path)
        for name, array in arrays.items():
            rest = {k: v for k, v in arrays.items() if k != name}
            self.forged(duty, header, rest, f"the file without its array {name!r}", strict=True)
            self.forged(
                duty,
                header,
                arrays | {name: array[..., None]},
                f"its array {name!r} of shape {array.shape + (1,)}",
            )
            if array.size and _has_floats(array):
                self.forged(
                    duty,
                    header,
                    arrays | {name: _with_nan(array)},
                    f"its array {name!r} holding a NaN",
                )

    def forged(self, duty: str, header: dict, arrays: dict, what: str, *, strict=False) -> None:
        path = self.folder / "forged.npz"
        write_monitor(path, header, arrays)
        try:
            loaded = self.kind.load(path)
        except MonitorError:
            return
        self.expect(duty, not strict, f"{what} was loaded, not refused with a MonitorError")
        try:
            curves = loaded.risk_curves(self.test)
        except MonitorError:
            return
        same = all(
            np.array_equal(curves.value(n), self.curves.value(n)) for n in self.curves.names()
        )
        self.expect(duty, same, f"{what} was loaded, not refused, and scores otherwise")

    # -- online ---------------------------------------------------------------------------
    def _online_equals_replay(self) -> None:
        monitor = self.loaded
        self.same_online(monitor.online(), monitor.rule, what="its own rule")
        statistic = monitor.fixed_statistic
        values = np.unique(self.curves.value(statistic))
        if len(values) > 1:  # a threshold between two values it takes: no step sits on it
            middle = len(values) // 2
            threshold = float((values[middle - 1] + values[middle]) / 2)
            fixed = AlarmRule.fixed(threshold, statistic)
            self.same_online(monitor.online(threshold), fixed, what="a fixed threshold")
        if monitor.has_unseen:
            online = monitor.online(alarm_on_unseen=True)
            self.same_online(online, monitor.rule, unseen=True, what="alarms on unseen states")

    def same_online(self, online, rule: AlarmRule, *, unseen: bool = False, what: str) -> None:
        """Every episode of the test corpus step by step through `online` against replay's
        curves and `rule`'s flags (with alarms on unseen states where `unseen`)."""
        duty, corpus, curves = "online equals replay", self.test, self.curves
        values = curves.value(rule.statistic)
        flags = rule.fires(values) | (unseen & (curves.unseen > 0))
        first = first_flagged(flags, corpus.offsets)
        for episode in range(corpus.n_episodes):
            start, stop = _bounds(corpus, episode)
            online.start_episode()
            risks = [online.step(corpus.q_values[i]) for i in range(start, stop)]
            for name, column in (("p", "p"), ("low", "low"), ("up", "up"), ("sigma", "sigma")):
                live = np.array([getattr(r, name) for r in risks], dtype=np.float64)
                self.expect(
                    duty,
                    _close(live, getattr(curves, column)[start:stop]),
                    f"episode {episode} ({what}): online {name} is not replay's",
                )
            live_unseen = [r.unseen for r in risks]
            self.expect(
                duty,
                live_unseen == curves.unseen[start:stop].tolist(),
                f"episode {episode} ({what}): online unseen states are not replay's",
            )
            alarms = np.array([r.alarm for r in risks])
            differ = alarms != flags[start:stop]
            ties = np.abs(values[start:stop] - rule.threshold) <= TOLERANCE
            self.expect(
                duty,
                not (differ & ~ties).any(),
                f"episode {episode} ({what}): online alarms at steps "
                f"{np.flatnonzero(alarms).tolist()}, replay at "
                f"{np.flatnonzero(flags[start:stop]).tolist()}",
            )
            live_first = risks[-1].first_alarm_step
            expected = None if first[episode] < 0 else int(first[episode])
            self.expect(
                duty,
                live_first == expected or differ.any(),
                f"episode {episode} ({what}): online first alarm {live_first}, replay's {expected}",
            )

    # -- what callers do with it ----------------------------------------------------------
    def _recalibration(self) -> None:
        from .recalibration import recalibrate

        duty = "recalibration"
        recalibrated = recalibrate(self.loaded, self.new, false_alarm_rate=self.rate)
        path = self.folder / "recalibrated.npz"
        recalibrated.monitor.save(path)
        again = self.kind.load(path)
        self.expect(duty, again.rule == recalibrated.rule, "the new rule does not load as saved")
        self.expect(
            duty,
            self.loaded.rule == self.monitor.rule,
            "recalibrating a copy changed the monitor it was copied from",
        )
        curves = again.risk_curves(self.test)
        self.expect(
            duty,
            np.array_equal(curves.p, self.curves.p),
            "the recalibrated monitor scores otherwise: only its rule may change",
        )

    def _describes_itself(self) -> None:
        from .description import describe

        duty, monitor = "describes itself", self.loaded
        record = describe(monitor)
        json.dumps(record)
        if monitor.info.trees is None:
            self.expect(duty, record["trees"] is None, "it says it has trees it has not")
        for name in ("design", "model_label", "described_design", "model_text"):
            text = getattr(monitor, name)
            self.expect(duty, isinstance(text, str) and text.strip(), f"its {name} says nothing")
        meaning = monitor.statistic_description(monitor.rule.statistic)
        self.expect(
            duty,
            isinstance(meaning, str) and meaning.strip(),
            "it says nothing of the statistic its rule reads",
        )
        self.expect(duty, zipfile.is_zipfile(self.path), "its file is not an .npz archive")


def _bounds(corpus: Corpus, episode: int) -> tuple[int, int]:
    return int(corpus.offsets[episode]), int(corpus.offsets[episode + 1])


def _running_count(flags: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    total = np.cumsum(flags, dtype=np.int64)
    before = np.concatenate([[0], total])[offsets[:-1]]
    return total - np.repeat(before, np.diff(offsets))


def _close(a, b) -> bool:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=TOLERANCE, atol=TOLERANCE))


def _has_floats(array: np.ndarray) -> bool:
    kinds = (
        [array.dtype[n].kind for n in array.dtype.names]
        if array.dtype.names
        else [array.dtype.kind]
    )
    return "f" in kinds


def _with_nan(array: np.ndarray) -> np.ndarray:
    """`array` with a NaN in its first element's first float field (a copy), or unchanged
    where it holds no float."""
    forged = array.copy()
    if forged.dtype.names:
        floats = [n for n in forged.dtype.names if forged.dtype[n].kind == "f"]
        if floats:
            forged[floats[0]].flat[0] = math.nan
    elif forged.dtype.kind == "f":
        forged.flat[0] = math.nan
    return forged
