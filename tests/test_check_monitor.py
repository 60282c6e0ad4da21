"""The author's kit (issue 47 item 5): `check_monitor(model_class)` passes every model that keeps
its side of the interface (the shipped ones, the example plug-in, the smallest model there is)
and fails a model that breaks a duty with a MonitorDutyError naming that duty."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from smarla_logs.monitors import (
    DUTIES,
    Monitor,
    MonitorDutyError,
    Params,
    Scores,
    SettingsError,
    check_monitor,
    gap_corpus,
    read_arrays,
    registered,
    step_t,
)


@dataclass(frozen=True)
class LowQParams(Params):
    model = "low-q"


class LowQMonitor(Monitor):
    """The smallest model: P rises as the agent's best Q-value falls below its training mean."""

    Params = LowQParams
    label = "low max Q"

    def __init__(self, mean: float, scale: float):
        self.mean, self.scale = mean, scale

    @classmethod
    def fit_statistic(cls, corpus, params, *, on_progress=None):
        best = corpus.q_values.max(axis=1)
        return cls(float(best.mean()), float(best.std()) or 1.0), "probability"

    def scores(self, corpus) -> Scores:
        return Scores(p=1 / (1 + np.exp((corpus.q_values.max(axis=1) - self.mean) / self.scale)))

    def arrays(self) -> dict[str, np.ndarray]:
        return {"mean_scale": np.array([self.mean, self.scale])}

    @classmethod
    def from_arrays(cls, arrays, *, info, header):
        (values,) = read_arrays(arrays, {"mean_scale": (2,)})
        if values[1] <= 0:
            raise ValueError("the scale must be positive")
        return cls(*values)


def test_the_smallest_model_keeps_every_duty() -> None:
    assert check_monitor(LowQMonitor) == list(DUTIES)


def test_the_example_plug_in_keeps_every_duty() -> None:
    assert check_monitor(registered("qgap")) == list(DUTIES)


@pytest.mark.parametrize(
    ("model", "settings"),
    [
        ("smarla", {"d": 1.0, "trees": 5}),
        ("smarla", {"d": 1.0, "trees": 4, "features": "frequency", "train_on": "prefixes"}),
        # the design chosen on the fit episodes (seven designs judged out-of-fold: ~25 s)
        pytest.param("hybrid", {}, marks=pytest.mark.slow),
        ("hybrid", {"d": 1.0, "choose": False}),  # the model on all features: abstract states
        ("hybrid", {"feature_set": "step"}),
    ],
)
def test_the_shipped_models_keep_every_duty(model, settings) -> None:
    assert check_monitor(registered(model), settings=settings) == list(DUTIES)


def test_a_corpus_and_settings_of_ones_own_may_be_given() -> None:
    corpus = gap_corpus(60, n_actions=2, seed=5, case="mine")
    settings = {"false_alarm_rate": 0.2, "seed": 3}
    assert check_monitor(LowQMonitor, corpus=corpus, settings=settings) == list(DUTIES)
    with pytest.raises(MonitorDutyError, match="the kit checks a calibrated fit"):
        check_monitor(LowQMonitor, settings={"false_alarm_rate": None})


# Models that each break one duty, each registered with the duty the kit names and what its
# error says.
BREAKS: list[tuple[type[Monitor], str, str]] = []


def breaks(duty: str, says: str):
    """Registers the class below in BREAKS: it breaks `duty`, the kit's error saying `says`."""

    def register(model: type[Monitor]) -> type[Monitor]:
        BREAKS.append((model, duty, says))
        return model

    return register


@breaks("settings record", "does not subclass smarla_logs.monitors.Params")
class NotAParams(LowQMonitor):
    @dataclass(frozen=True)
    class Params:  # not a smarla_logs.monitors.Params
        model = "low-q"
        seed: int = 0


@dataclass(frozen=True)
class UncheckedParams(Params):
    k: int = 3  # never checked
    model = "low-q"


@breaks("bad settings refused", "k=<a value of no kind> was taken")
class UncheckedSettings(LowQMonitor):
    Params = UncheckedParams


@breaks("episodes scored alone", "replay by file would not equal")
class ScaledByItsCorpus(LowQMonitor):
    def scores(self, corpus) -> Scores:  # each episode's P depends on the others
        best = corpus.q_values.max(axis=1)
        return Scores(p=1 / (1 + np.exp((best - best.mean()) / self.scale)))


@breaks("scores", "has_bounds says True, its scores lack bounds")
class ClaimsBounds(LowQMonitor):
    has_bounds = True  # but its scores have none


@breaks("scores", "its P leaves [0, 1]")
class OutOfRange(LowQMonitor):
    def scores(self, corpus) -> Scores:
        return Scores(p=super().scores(corpus).p * 2)


@breaks("reproducible fit", "a second fit with the same settings")
class Unrepeatable(LowQMonitor):
    @classmethod
    def fit_statistic(cls, corpus, params, *, on_progress=None):
        monitor, statistic = super().fit_statistic(corpus, params)
        monitor.mean += np.random.default_rng().normal()  # no seed
        return monitor, statistic


@breaks("lag", "its lagged p at t is not its p at t-1")
class ClaimsLag(LowQMonitor):
    lag_supported = True

    def scores(self, corpus, lag: bool = False) -> Scores:
        return super().scores(corpus)  # lag ignored


@breaks("file round trip", "the loaded monitor's")
class ForgetsItsScale(LowQMonitor):
    def arrays(self) -> dict[str, np.ndarray]:
        return {"mean_scale": np.array([self.mean, 1.0])}


@breaks("damaged file refused", "holding a NaN")
class TrustsItsFile(LowQMonitor):
    @classmethod
    def from_arrays(cls, arrays, *, info, header):
        return cls(*np.asarray(arrays["mean_scale"], dtype=float).ravel()[:2])  # NaN taken


@breaks("online equals replay", "online p is not replay's")
class LateOnline(LowQMonitor):
    def online_scorer(self, statistic):
        previous = []

        def score(q_values) -> Scores:  # the step before's P: one step late
            q = previous[-1] if previous else q_values
            previous.append(q_values)
            return Scores(p=float(1 / (1 + np.exp((np.max(q) - self.mean) / self.scale))))

        return score


@breaks("recalibration", "changed the monitor it was copied from")
class MutedRecalibration(LowQMonitor):
    def __copy__(self):  # a copy that shares and changes its original
        self.mean += 1.0
        return self


@breaks("describes itself", "its design says nothing")
class Speechless(LowQMonitor):
    label = "low max Q"
    description = ""

    @property
    def design(self) -> str:
        return ""


@pytest.mark.parametrize(("model", "duty", "says"), BREAKS)
def test_a_model_that_breaks_a_duty_fails_naming_it(model, duty, says) -> None:
    with pytest.raises(MonitorDutyError) as raised:
        check_monitor(model)
    assert raised.value.duty == duty, str(raised.value)
    assert says in str(raised.value) and model.__name__ in str(raised.value)
    assert isinstance(raised.value, AssertionError)  # a failed check in any test runner


def test_a_model_that_crashes_fails_naming_the_duty_it_was_at() -> None:
    class Crashes(LowQMonitor):
        def scores(self, corpus) -> Scores:
            raise RuntimeError("boom")

    with pytest.raises(MonitorDutyError, match="breaks its duty 'fit': RuntimeError: boom"):
        check_monitor(Crashes)


def test_the_refusal_names_the_setting() -> None:
    @dataclass(frozen=True)
    class WrongName(Params):
        k: int = field(default=3)
        model = "low-q"

        def check(self) -> None:
            if not isinstance(self.k, int):
                raise SettingsError("k must be a whole number", setting="K")

    class Misnamed(LowQMonitor):
        Params = WrongName

    with pytest.raises(MonitorDutyError, match="naming the setting 'K', not 'k'"):
        check_monitor(Misnamed)


def test_every_duty_is_checked_in_order_and_named_once() -> None:
    assert len(set(DUTIES)) == len(DUTIES)
    assert DUTIES[0] == "settings record" and DUTIES[2] == "fit"
    assert step_t(gap_corpus(3)).tolist()[:2] == [0, 1]
