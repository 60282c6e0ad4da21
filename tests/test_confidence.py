"""The confident alarm rule (training-conditional split conformal), the promise in words and
measured, and a monitor on new logs: calibrate (a new rule, the model kept) and check."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from repo_paths import SAMPLES
from scipy.stats import beta
from synthetic import metadata

from smarla_logs import api
from smarla_logs.base.errors import MonitorError, SettingsError, SmarlaError
from smarla_logs.corpus import load_corpus
from smarla_logs.logformat import LogWriter
from smarla_logs.monitors import HybridParams, SmarlaParams, load_monitor
from smarla_logs.monitors.boosted.model import BoostedMonitor
from smarla_logs.monitors.rule.calibration import (
    AlarmRule,
    calibrate,
    confident_rank,
    conformal_threshold,
    episodes_needed,
    false_alarm_quantile,
    too_few_for_budget,
)
from smarla_logs.monitors.rule.checks import calibration_warnings
from smarla_logs.monitors.rule.promise import calibration_fit, clopper_pearson, false_alarms
from smarla_logs.monitors.smarla.model import SafetyMonitor

RATE = 0.05


# -- the rule ---------------------------------------------------------------------------------
def test_episodes_needed_is_the_binomial_tail_bound() -> None:
    assert episodes_needed(0.05, 0.9) == 45  # (0.95)^45 = 0.0994 <= 0.1 < (0.95)^44 = 0.1047
    assert too_few_for_budget(44, 0.05, 0.9) and not too_few_for_budget(45, 0.05, 0.9)
    assert episodes_needed(0.05) == 19  # the marginal rule: ceil(1/A - 1)
    for rate in (0.01, 0.05, 0.1):
        for confidence in (0.8, 0.9, 0.95, 0.99):
            n = episodes_needed(rate, confidence)
            assert (1 - rate) ** n <= 1 - confidence < (1 - rate) ** (n - 1)


@pytest.mark.parametrize("n", [45, 100, 228, 1000])
def test_confident_rank_is_the_smallest_that_bounds_the_tail(n) -> None:
    """P(rate > A) = P(Beta(k, n-k+1) < 1-A): at most 1-C at rank k, more at k-1."""
    k = confident_rank(n, RATE, 0.9)
    assert beta.cdf(1 - RATE, k, n - k + 1) <= 0.1 + 1e-12
    assert beta.cdf(1 - RATE, k - 1, n - k + 2) > 0.1
    assert k >= math.ceil((n + 1) * (1 - RATE))  # never looser than the marginal rank


def test_confident_rule_bounds_the_rate_for_the_monitor_in_hand() -> None:
    """Continuous safe maxima (uniform: a threshold tau's true false-alarm rate is 1 - tau):
    over many calibration draws, the confident rule's rate exceeds A in at most 1 - C of them
    (binomial noise allowed); the marginal rule's does far more often, its mean stays <= A."""
    rng = np.random.default_rng(3)
    draws, n = 2000, 150
    confident, marginal = [], []
    for _ in range(draws):
        maxima = rng.random(n)
        confident.append(1 - conformal_threshold(maxima, RATE, 0.9))
        marginal.append(1 - conformal_threshold(maxima, RATE))
    confident, marginal = np.array(confident), np.array(marginal)
    noise = 3 * math.sqrt(0.1 * 0.9 / draws)
    assert (confident > RATE).mean() <= 0.1 + noise
    assert (confident > RATE).mean() >= 0.1 - noise - 0.05  # not vacuous: near the bound
    assert marginal.mean() <= RATE + 0.003 and (marginal > RATE).mean() > 0.3
    assert abs(np.quantile(marginal, 0.9) - false_alarm_quantile(n, RATE, None, 0.9)) < 0.005


def test_rule_record_says_which_guarantee_and_round_trips() -> None:
    values, offsets = np.linspace(0, 1, 200), np.arange(0, 201, 4)
    unsafe = np.zeros(50, dtype=bool)
    unsafe[-3:] = True
    rule = calibrate(values, offsets, unsafe, 0.1, statistic="upper", confidence=0.9)
    record = rule.to_dict()
    assert record["confidence"] == 0.9 and "with 90% confidence" in record["guarantee"]
    assert AlarmRule.from_dict(record) == rule
    assert "at 90% confidence" in rule.describe()
    marginal = calibrate(values, offsets, unsafe, 0.1, statistic="upper")
    assert "marginal rule" in marginal.describe() and "on average" in marginal.guarantee()
    assert marginal.threshold <= rule.threshold
    old = marginal.to_dict()
    for key in ("confidence", "calibration_auc", "guarantee"):
        old.pop(key)  # a file written before they existed
    assert AlarmRule.from_dict(old).confidence is None
    with pytest.raises(ValueError, match="confidence must be in"):
        AlarmRule.from_dict(record | {"confidence": 1.5})
    with pytest.raises(ValueError, match="confidence must be in"):
        calibrate(values, offsets, unsafe, 0.1, statistic="upper", confidence=1.0)
    assert "promises no false-alarm rate" in AlarmRule.fixed().guarantee()


@pytest.mark.parametrize("confidence", [0, 1, -0.5, 1.5, math.nan, True])
def test_settings_refuse_a_confidence_outside_the_open_unit_interval(confidence) -> None:
    for kind in (SmarlaParams, HybridParams):
        with pytest.raises(SettingsError, match="confidence must be in"):
            kind(confidence=confidence)
    with pytest.raises(SettingsError, match="needs a false-alarm rate"):
        HybridParams(confidence=0.9, false_alarm_rate=None)


def test_train_refuses_too_few_safe_calibration_episodes_before_fitting() -> None:
    corpus = load_corpus([SAMPLES / "cartpole" / "train"])  # 228 safe calibration episodes
    with pytest.raises(MonitorError) as caught:
        api.fit(corpus, settings=api.FitSettings(false_alarm_rate=0.01, confidence=0.99))
    message = str(caught.value)
    assert "needs 459 safe calibration episodes" in message and "holds 228" in message
    assert "\n" not in message


# -- warnings and the measured promise --------------------------------------------------------
def test_warnings_for_low_recall_and_a_small_calibration_set() -> None:
    rule = AlarmRule("calibrated", "upper", 0.5, RATE, 36, 28, calibration_recall=0.125)
    said = calibration_warnings(rule)
    assert any("only 28 safe calibration episodes" in w and "45" in w for w in said)
    assert any("catches 12% of the 8 unsafe" in w for w in said)
    fine = AlarmRule("calibrated", "upper", 0.5, RATE, 250, 228, calibration_recall=0.9)
    assert calibration_warnings(fine) == []
    confident = AlarmRule("calibrated", "upper", 0.5, RATE, 40, 30, confidence=0.9)
    assert "needs at least 45" in calibration_warnings(confident)[0]


def test_clopper_pearson_and_the_budget_verdict() -> None:
    low, high = clopper_pearson(0, 10)
    assert low == 0 and high == pytest.approx(1 - 0.025 ** (1 / 10))
    low, high = clopper_pearson(5, 10)
    assert low == pytest.approx(0.187086, abs=1e-5) and high == pytest.approx(0.812914, abs=1e-5)
    rule = AlarmRule("calibrated", "upper", 0.5, RATE, 250, 228)
    assert false_alarms(rule, 9, 300).consistent  # 3%
    above = false_alarms(rule, 40, 300)  # 13.3%: the whole interval above 5%
    assert not above.consistent and "above the 5.0% budget" in above.describe()
    assert false_alarms(rule, 0, 0) is None
    assert false_alarms(AlarmRule.fixed(), 3, 10).consistent is None


def test_calibration_fit_flags_both_directions() -> None:
    rule = AlarmRule("calibrated", "upper", 0.5, RATE, 250, 228)
    assert calibration_fit(rule, 12, 300).fits
    assert calibration_fit(rule, 0, 500).direction == "too few"
    assert calibration_fit(rule, 60, 500).direction == "too many"
    assert calibration_fit(AlarmRule.fixed(), 3, 10) is None


# -- calibrate and check ------------------------------------------------------------------------
def write_agent_corpus(
    path: Path, n: int, seed: int, *, agent: str = "0" * 64, noise: float = 0.3, signal=True
) -> Path:
    """Safe episodes: Q near (1, 1) with `noise`; unsafe ones from t=5 a wide Q-gap (with
    `signal`), else like the safe ones. A new agent is another digest and noise."""
    rng = np.random.default_rng(seed)
    writer = LogWriter(path, metadata(n_actions=2, state_dim=1, agent_sha256=agent))
    for episode in range(n):
        unsafe = rng.random() < 0.2
        length = int(rng.integers(20, 40))
        writer.begin_episode(seed * 100_000 + episode, seed=seed * 100_000 + episode)
        for t in range(length):
            if unsafe and signal and t >= 5:
                q = np.array([5.0, -5.0]) + rng.normal(0, 0.3, 2)
            else:
                q = np.array([1.0, 1.0]) + rng.normal(0, noise, 2)
            writer.write_step(t, np.array([float(t)]), int(np.argmax(q)), q, reward=1.0)
        writer.end_episode(unsafe, "violation" if unsafe else "time_limit", 0.0, np.array([0.0]))
    writer.close()
    return path


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    folder = tmp_path_factory.mktemp("loop")
    train = load_corpus([write_agent_corpus(folder / "train.mcap", 400, 1)])
    monitor = BoostedMonitor.fit(train, feature_set="step", seed=0)
    monitor.save(folder / "monitor.npz")
    new_agent = "1" * 64
    logs = {
        "same": write_agent_corpus(folder / "same.mcap", 400, 2),
        "new": write_agent_corpus(folder / "new.mcap", 400, 3, agent=new_agent, noise=0.5),
        "new2": write_agent_corpus(folder / "new2.mcap", 400, 4, agent=new_agent, noise=0.5),
        "blind": write_agent_corpus(
            folder / "blind.mcap", 400, 5, agent=new_agent, noise=0.5, signal=False
        ),
    }
    return folder, monitor, logs


def test_training_q_range_is_recorded(loop) -> None:
    folder, monitor, _ = loop
    loaded = load_monitor(folder / "monitor.npz")
    assert loaded.info.q_range == monitor.info.q_range and len(loaded.info.q_range["low"]) == 2
    assert loaded.info.state_dim == 1


def test_check_holds_on_the_same_source(loop) -> None:
    folder, _, logs = loop
    checked = api.check(folder / "monitor.npz", [logs["same"]])
    assert checked.verdict == "holds", checked.reasons
    assert checked.false_alarms.consistent and checked.separates
    assert checked.agents == [checked.training_agent]
    assert checked.q_outside_share is not None and checked.q_outside_share < 0.05
    assert checked.unseen_share is None  # the step design reads no abstract states
    assert checked.to_dict()["same_agent_as_training"]


def test_new_agent_recalibrate_then_holds(loop, tmp_path) -> None:
    folder, monitor, logs = loop
    before = api.check(folder / "monitor.npz", [logs["new"]])
    assert before.verdict == "recalibrate", before.reasons
    assert before.calibration_fit.direction == "too many" and before.separates
    same = api.check(folder / "monitor.npz", [logs["same"]])
    assert before.q_outside_share > same.q_outside_share  # the noisier agent leaves the range
    out = tmp_path / "new.npz"
    recalibrated = api.calibrate(folder / "monitor.npz", [logs["new"]], out, confidence=0.9)
    assert any("recorded with agent" in note for note in recalibrated.notes)
    assert recalibrated.rule.threshold > monitor.rule.threshold
    assert recalibrated.rule.confidence == 0.9
    loaded = load_monitor(out)
    (record,) = loaded.info.recalibrations
    assert record["agent_sha256"] == "1" * 64 and record["replaced_rule"]["confidence"] is None
    assert record["logs"][0]["sha256"] and record["safe"] + record["unsafe"] == 400
    assert loaded.info.last_agent_sha256 == "1" * 64
    after = api.check(out, [logs["new2"]])  # a fresh draw of the new agent's episodes
    assert after.verdict == "holds", after.reasons
    assert after.rule_agent == "1" * 64 != after.training_agent


def test_a_model_that_no_longer_separates_says_retrain(loop) -> None:
    folder, _, logs = loop
    checked = api.check(folder / "monitor.npz", [logs["blind"]])
    assert checked.verdict == "retrain" and checked.separates is False


def test_calibrate_refusals(loop, tmp_path) -> None:
    folder, _, logs = loop
    monitor = folder / "monitor.npz"
    with pytest.raises(MonitorError, match="the logs the monitor's model was fitted on"):
        api.calibrate(monitor, [folder / "train.mcap"])
    few = write_agent_corpus(tmp_path / "few.mcap", 30, 9)
    with pytest.raises(MonitorError, match="needs at least 45 to calibrate on"):
        api.calibrate(monitor, [few], confidence=0.9)
    with pytest.raises(MonitorError, match="confidence must be in"):
        api.calibrate(monitor, [logs["same"]], confidence=1.0)
    with pytest.raises(MonitorError, match="false-alarm rate must be in"):
        api.calibrate(monitor, [logs["same"]], false_alarm_rate=0.0)


def test_logs_the_monitor_cannot_read_are_refused_in_one_line(loop, tmp_path) -> None:
    from synthetic import write_log

    folder, _, _ = loop
    monitor = folder / "monitor.npz"
    wide = write_log(tmp_path / "wide.mcap", [(i, 5, i % 3 == 0) for i in range(30)], state_dim=4)
    three = write_log(tmp_path / "three.mcap", [(i, 5, i % 3 == 0) for i in range(30)], 3, 1)
    unsafe = write_log(tmp_path / "unsafe.mcap", [(i, 5, True) for i in range(5)], state_dim=1)
    empty = write_log(tmp_path / "empty.mcap", [], state_dim=1)
    for function in (api.calibrate, api.check):
        with pytest.raises(MonitorError, match="observations of size 4, the monitor's"):
            function(monitor, [wide])
        with pytest.raises(MonitorError, match="logs have 3 actions, monitor expects 2"):
            function(monitor, [three])
        with pytest.raises(SmarlaError, match="no complete episodes"):
            function(monitor, [empty])
    with pytest.raises(MonitorError, match="no safe episodes"):
        api.check(monitor, [unsafe])


def test_check_counts_unseen_abstract_states_for_a_design_that_reads_them(loop) -> None:
    folder, _, logs = loop
    smarla = SafetyMonitor.fit(load_corpus([folder / "train.mcap"]), d=0.5, trees=20)
    same, new = api.check(smarla, [logs["same"]]), api.check(smarla, [logs["new"]])
    assert same.unseen_share is not None and new.unseen_share > same.unseen_share


# -- the commands -------------------------------------------------------------------------------
def test_commands_show_the_promise_and_check_prints_one_verdict(loop, tmp_path) -> None:
    import json

    from cli_misuses import REPO
    from cli_run import run_cli

    folder, _, logs = loop
    trained = run_cli(
        ["train", folder / "train.mcap", "--out", tmp_path / "m.npz", "--model", "smarla"]
        + ["--d", "0.5", "--trees", "10", "--confidence", "0.9", "-q"],
        REPO,
    )
    assert trained.returncode == 0, trained.stderr
    assert (
        "(at 90% confidence)" in trained.stdout and "promise: with 90% confidence" in trained.stdout
    )
    shown = run_cli(["inspect", tmp_path / "m.npz"], REPO)
    assert shown.returncode == 0 and "promise: with 90% confidence" in shown.stdout
    as_json = json.loads(run_cli(["inspect", tmp_path / "m.npz", "--json"], REPO).stdout)
    assert as_json["monitors"][0]["alarm_rule"]["confidence"] == 0.9

    monitor = folder / "monitor.npz"
    checked = run_cli(["check", monitor, logs["new"], "--quiet"], REPO)
    assert checked.returncode == 4 and checked.stdout.startswith("verdict: recalibrate")
    assert len(checked.stdout.strip().splitlines()) == 1
    as_json = run_cli(["check", monitor, logs["new"], "--json"], REPO)
    assert as_json.returncode == 4  # the verdict's code whatever the output
    record = json.loads(as_json.stdout)
    assert record["verdict"] == "recalibrate" and not record["same_agent_as_training"]
    assert record["false_alarms"]["consistent"] is False

    new = tmp_path / "new.npz"
    calibrated = run_cli(["calibrate", monitor, logs["new"], "--out", new, "--json"], REPO)
    assert calibrated.returncode == 0, calibrated.stderr
    said = json.loads(calibrated.stdout)
    assert said["rule"]["confidence"] is None and said["calibrated_on"]["safe"] > 0
    assert said["notes"] and new.is_file()
    text = run_cli(
        ["calibrate", monitor, logs["new"], "--out", new, "--confidence", "0.9", "--overwrite"],
        REPO,
    )
    assert "note: these logs were recorded with agent" in text.stdout
    assert "replaced: probability >" in text.stdout and f"wrote {new}" in text.stdout


@pytest.mark.parametrize(
    "field, value",
    [
        ("q_range", {"low": [0.0], "high": [1.0, 2.0]}),
        ("q_range", {"low": ["a", 0.0], "high": [1.0, 2.0]}),
        ("recalibrations", "not a list"),
        ("recalibrations", [{"agent_sha256": 7}]),
        ("train_files", [{"file": "x"}]),
        ("state_dim", "three"),
    ],
)
def test_a_forged_provenance_record_is_a_malformed_file(loop, tmp_path, field, value) -> None:
    from forge_monitors import arrays_of, rewrite

    folder, _, _ = loop
    header, arrays = arrays_of(folder / "monitor.npz")
    header["info"][field] = value
    rewrite(tmp_path / "forged.npz", header, arrays)
    with pytest.raises(MonitorError, match="malformed monitor file"):
        load_monitor(tmp_path / "forged.npz")


def test_check_exits_with_its_verdict_so_a_pipeline_can_gate_on_it(loop) -> None:
    """0 holds, 4 recalibrate, 5 retrain (docs/cli.md), with --json and --quiet alike."""
    from cli_misuses import REPO
    from cli_run import run_cli

    folder, _, logs = loop
    for name, verdict, code in (
        ("same", "holds", 0),
        ("new", "recalibrate", 4),
        ("blind", "retrain", 5),
    ):
        for mode in ("--quiet", "--json"):
            ran = run_cli(["check", folder / "monitor.npz", logs[name], mode], REPO)
            assert ran.returncode == code, (name, mode, ran.stdout, ran.stderr)
            assert verdict in ran.stdout
