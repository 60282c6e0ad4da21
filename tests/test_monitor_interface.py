"""One monitor interface: both models are a `Monitor`, fitted from a frozen settings record,
opened by `Monitor.load` whatever their kind, and strict about settings they do not have."""

from __future__ import annotations

import dataclasses
import inspect
import re
import zipfile
from pathlib import Path

import pytest

from smarla_logs.base.errors import MonitorError, SettingsError
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors import (
    FitSettings,
    HybridParams,
    Monitor,
    MonitorInfo,
    SmarlaParams,
    params_for,
)
from smarla_logs.monitors.boosted.model import BoostedMonitor
from smarla_logs.monitors.smarla.model import SafetyMonitor

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_logs"


@pytest.fixture(scope="module")
def small():
    return load_corpus([SAMPLES / "cartpole" / "train"]).subset(range(200))


@pytest.fixture(scope="module")
def fitted(small):
    return {
        "smarla": SafetyMonitor.fit(small, d=1.0, trees=8, seed=1),
        "hybrid": BoostedMonitor.fit(small, d=1.0, seed=1),
        "step": BoostedMonitor.fit(small, feature_set="step", seed=1),
    }


@pytest.mark.parametrize("kind", ["smarla", "hybrid", "step"])
def test_every_model_is_a_monitor_and_opens_through_the_base(fitted, kind, tmp_path) -> None:
    import smarla_logs

    monitor = fitted[kind]
    assert isinstance(monitor, Monitor) and smarla_logs.Monitor is Monitor
    for name in ("fit", "risk_curves", "online", "save", "load", "rule", "info", "params"):
        assert hasattr(monitor, name), name
    path = tmp_path / f"{kind}.npz"
    monitor.save(path)
    loaded = Monitor.load(path)
    assert type(loaded) is type(monitor) and loaded.info == monitor.info
    assert loaded.params == dataclasses.replace(loaded.params)  # a frozen record, comparable
    assert loaded.design == monitor.design and loaded.n_states == monitor.n_states
    other = BoostedMonitor if isinstance(monitor, SafetyMonitor) else SafetyMonitor
    with pytest.raises(MonitorError, match=re.escape(f"not a {other.label} one")):
        other.load(path)


def test_settings_and_learned_state_are_apart(fitted) -> None:
    smarla = fitted["smarla"]
    assert smarla.params == SmarlaParams(d=1.0, trees=8, seed=1)  # what was asked for
    hybrid = fitted["hybrid"]
    assert hybrid.params == HybridParams(d=1.0, seed=1)
    assert hybrid.info.trees >= 1  # what it learned is its record's, not its settings'
    with pytest.raises(dataclasses.FrozenInstanceError):
        smarla.params.trees = 500
    with pytest.raises(dataclasses.FrozenInstanceError):
        smarla.info.alarm_rule = {}
    assert isinstance(smarla.info, MonitorInfo)


@pytest.mark.parametrize("kind", ["smarla", "hybrid", "step"])
def test_params_round_trip_through_the_file_whole(small, kind, tmp_path) -> None:
    # Settings info does not hold (holdout, refit, prefixes, choose) come back as fitted.
    made = {
        "smarla": lambda: SafetyMonitor.fit(
            small, d=1.0, trees=4, seed=2, holdout=0.4, train_on="prefixes",
            prefixes_per_episode=3, false_alarm_rate=None, refit=False,
        ),
        "hybrid": lambda: BoostedMonitor.fit(small, d=1.0, seed=2, holdout=0.4, choose=False),
        "step": lambda: BoostedMonitor.fit(small, feature_set="step", holdout=0.35),
    }  # fmt: skip
    monitor = made[kind]()
    monitor.save(tmp_path / "m.npz")
    assert Monitor.load(tmp_path / "m.npz").params == monitor.params


def test_a_file_whose_settings_record_is_bad_is_refused(fitted, tmp_path) -> None:
    from smarla_logs.monitors.monitor_file import read_monitor_file, write_monitor

    fitted["smarla"].save(tmp_path / "m.npz")
    header, arrays = read_monitor_file(tmp_path / "m.npz")
    header["params"]["trees"] = 0
    write_monitor(tmp_path / "bad.npz", header, arrays)
    with pytest.raises(MonitorError, match="malformed monitor file .its settings: trees must be"):
        Monitor.load(tmp_path / "bad.npz")


@pytest.mark.parametrize(
    ("make", "setting"),
    [
        (lambda: SmarlaParams(prefixes_per_episode=5), "prefixes_per_episode"),
        (lambda: SmarlaParams(refit=True), "refit"),  # calibrating: never refitted
        (lambda: SmarlaParams(refit=False, holdout=0.2), "refit"),
        (lambda: SmarlaParams(refit=True, holdout=0, false_alarm_rate=None), "refit"),
        (lambda: HybridParams(feature_set="step", choose=True), "choose"),
        (lambda: params_for("hybrid", train_on="prefixes"), "train_on"),
    ],
)
def test_a_setting_that_means_nothing_with_the_others_is_an_error_naming_it(make, setting):
    with pytest.raises(SettingsError, match=f"^{setting}=") as raised:
        make()
    assert raised.value.setting == setting


def test_the_settings_that_go_together_are_taken() -> None:
    assert SmarlaParams(train_on="prefixes", prefixes_per_episode=5).prefixes_per_episode == 5
    assert SmarlaParams(refit=False, false_alarm_rate=None).refit is False
    assert SmarlaParams(refit=True, false_alarm_rate=None).refit is True
    assert HybridParams(choose=False).chooses is False and HybridParams().chooses
    assert not HybridParams(feature_set="step").chooses


def test_a_loaded_smarla_monitor_refits_to_the_same_file(fitted, small, tmp_path) -> None:
    first, again = tmp_path / "first.npz", tmp_path / "again.npz"
    fitted["smarla"].save(first)
    loaded = SafetyMonitor.load(first)
    SafetyMonitor.fit(small, loaded.params).save(again)
    assert first.read_bytes() == again.read_bytes()


def test_a_setting_the_model_does_not_have_is_an_error_naming_it(small) -> None:
    with pytest.raises(SettingsError, match="'trees' is not a setting of the hybrid model"):
        BoostedMonitor.fit(small, trees=5)
    with pytest.raises(SettingsError, match="'feature_set' is not a setting of the smarla"):
        SafetyMonitor.fit(small, d=1.0, feature_set="step")
    with pytest.raises(SettingsError, match="settings are keywords"):
        SafetyMonitor.fit(small, 1.0)  # the level given positionally, as before the records
    with pytest.raises(SettingsError, match="is not a SmarlaParams"):
        SafetyMonitor.fit(small, HybridParams(d=1.0))


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"d": -1.0}, "abstraction level d must be a finite number > 0"),
        ({"trees": 0}, "trees must be a whole number >= 1"),
        ({"features": "counts"}, "features must be one of"),
        ({"holdout": 1.0}, r"holdout must be a share in \[0, 1\)"),
        ({"false_alarm_rate": 0.0}, r"false-alarm rate must be in \(0, 1\)"),
        ({"statistic": "median"}, "statistic must be one of"),
        ({"seed": -2}, "seed must be a whole number >= 0"),
    ],
)
def test_a_settings_record_checks_its_values_when_made(settings, message) -> None:
    with pytest.raises(SettingsError, match=message):
        SmarlaParams(**settings)


def test_the_api_names_map_to_each_models_record() -> None:
    assert params_for("smarla", trees=7, d=0.5) == SmarlaParams(d=0.5, trees=7)
    assert params_for("hybrid", seed=3) == HybridParams(seed=3)
    with pytest.raises(SettingsError, match="trees=7 is a setting of the smarla model"):
        params_for("hybrid", trees=7)


def test_a_fit_settings_record_is_the_models_record_checked_when_made() -> None:
    assert FitSettings(model="smarla", d=0.5, trees=7).params() == SmarlaParams(d=0.5, trees=7)
    assert FitSettings(seed=3).params() == HybridParams(seed=3)
    taken = FitSettings.of(FitSettings(model="smarla", trees=7), seed=2)  # keywords replace
    assert taken == FitSettings(model="smarla", trees=7, seed=2)
    assert FitSettings.of(None, d=1.0) == FitSettings(d=1.0)
    with pytest.raises(SettingsError, match="^train_on='prefixes' is a setting") as raised:
        FitSettings(train_on="prefixes")  # the hybrid's default model refuses it when made
    assert raised.value.setting == "train_on"
    with pytest.raises(SettingsError, match="^trees=7 is a setting"):
        FitSettings.of(FitSettings(model="smarla", trees=7), model="hybrid")
    with pytest.raises(TypeError, match="n_trees"):
        FitSettings.of(None, n_trees=7)  # the files' old name is no name of the API


def test_select_level_refuses_the_settings_its_search_does_not_read(tmp_path) -> None:
    from smarla_logs import api

    nowhere = [tmp_path / "no-logs"]  # refused before any log is read
    with pytest.raises(SettingsError, match="the level search chooses d") as raised:
        api.select_level(nowhere, settings=FitSettings(d=0.5))
    assert raised.value.setting == "d"
    smarla = FitSettings(model="smarla", confidence=0.9)
    with pytest.raises(SettingsError, match="calibrates no rule") as raised:
        api.select_level(nowhere, settings=smarla, method="paper")
    assert raised.value.setting == "confidence"
    with pytest.raises(SettingsError, match="calibrates no rule") as raised:
        api.select_level(
            nowhere, settings=FitSettings(model="smarla", false_alarm_rate=0.1), method="paper"
        )
    assert raised.value.setting == "false_alarm_rate"


def test_fits_take_their_settings_by_keyword() -> None:
    for model in (SafetyMonitor, BoostedMonitor):
        parameters = inspect.signature(model.fit).parameters.values()
        named = [p.name for p in parameters if p.kind is p.POSITIONAL_OR_KEYWORD]
        assert named == [], model  # corpus and params are positional-only, the rest keywords


def test_the_library_names_no_path_of_the_repository() -> None:
    """Library code finds its data through the package, so a non-editable install works."""
    for folder in ("smarla_logs", "recorders"):
        for path in (REPO / folder).rglob("*.py"):
            text = path.read_text()
            assert "Path(__file__)" not in text and ".parents[" not in text, path


@pytest.mark.slow
def test_the_wheel_carries_the_shipped_agents(tmp_path) -> None:
    import subprocess
    import sys

    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(tmp_path), str(REPO)],
        check=True,
    )  # fmt: skip
    (wheel,) = tmp_path.glob("smarla_logs-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for case in ("cartpole", "mountaincar", "highway"):
        assert f"recorders/shipped_agents/{case}.zip" in names


def test_the_public_surface_takes_every_name_from_its_home() -> None:
    import smarla_logs.monitors as monitors

    for name in monitors.__all__:
        assert getattr(monitors, name) is not None, name


def test_a_record_without_smarlas_vocabulary_writes_none_of_it() -> None:
    info = MonitorInfo(
        case="c", n_actions=2, action_names=["a", "b"], seed=0, agent_sha256="0" * 64,
        corpus_fingerprint="f", train_episodes=1, train_unsafe=0,
    )  # fmt: skip
    record = info.to_record()
    assert not {"d", "features", "trees", "train_on"} & set(record)
    assert MonitorInfo.from_record(record) == info
    with pytest.raises(TypeError, match="unknown field 'forest'"):
        MonitorInfo.from_record(record | {"forest": 1})


def test_the_common_settings_are_every_records_and_refused_by_name() -> None:
    from smarla_logs.monitors import COMMON_SETTINGS, Params

    assert {f.name for f in dataclasses.fields(Params)} == set(COMMON_SETTINGS)
    bad = {"seed": -1, "holdout": 1.0, "false_alarm_rate": 0.0, "confidence": 2.0}
    for record in (SmarlaParams, HybridParams):
        assert issubclass(record, Params)
        for name, value in bad.items():
            with pytest.raises(SettingsError) as raised:
                record(**{name: value})
            assert raised.value.setting == name


def test_a_level_given_to_a_model_without_one_is_refused_naming_it() -> None:
    from smarla_logs.monitors import registered

    with pytest.raises(SettingsError, match="reads no abstract states") as raised:
        FitSettings(model="qgap", d=0.5)
    assert raised.value.setting == "d"
    with pytest.raises(SettingsError, match="d is a setting of its own name") as raised:
        FitSettings(model="smarla", own={"d": 0.5})
    assert raised.value.setting == "d"
    assert "d" not in [name for name, _, _ in registered("smarla").settings_help()]


def test_a_registered_class_that_is_no_monitor_model_is_refused(monkeypatch) -> None:
    from importlib.metadata import EntryPoint

    from smarla_logs.monitors import registry

    entry = EntryPoint("fake", "collections:OrderedDict", registry.ENTRY_POINT_GROUP)
    real = dict(registry._entries())
    monkeypatch.setattr(registry, "_entries", lambda: real | {"fake": entry})
    with pytest.raises(MonitorError, match="'fake' .* is not a monitor model"):
        registry.registered("fake")


def test_the_fixed_rule_reads_the_statistic_asked_for(small) -> None:
    # SmarlaParams: with false_alarm_rate=None the forest "alarms at the fixed `statistic` >=
    # 0.5"; before the interface owned the fit, the rule read the upper bound whatever was asked.
    from smarla_logs.monitors import AlarmRule

    fixed = SafetyMonitor.fit(small, d=1.0, trees=4, statistic="probability", false_alarm_rate=None)
    assert fixed.rule == AlarmRule.fixed(0.5, "probability")
    paper = SafetyMonitor.fit(small, d=1.0, trees=4, false_alarm_rate=None)
    assert paper.rule == AlarmRule.fixed(0.5, "upper")  # the paper's: Up(t) >= T
