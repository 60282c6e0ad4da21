"""The calibrated alarm rule: the conformal guarantee on exchangeable data, a shared prefix that
must not alarm, and the shipped cases within the budget plus binomial noise."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from repo_paths import SAMPLES
from synthetic import metadata

from smarla_logs.corpus import load_corpus
from smarla_logs.logformat import LogWriter
from smarla_logs.monitors.rule.calibration import (
    AlarmRule,
    calibrate,
    conformal_threshold,
    episode_maxima,
)
from smarla_logs.monitors.smarla.model import SafetyMonitor
from smarla_logs.scoring import first_alarm_steps, rule_flags

RATE = 0.05


def noise_bound(rate: float, n_safe: int) -> float:
    return rate + 2 * math.sqrt(rate * (1 - rate) / n_safe)


def test_conformal_rank_and_small_sets() -> None:
    maxima = np.arange(1, 20, dtype=float)  # n = 19: rank ceil(20 * 0.95) = 19
    assert conformal_threshold(maxima, 0.05) == 19.0
    assert math.isinf(conformal_threshold(maxima[:18], 0.05))  # 18 < 1/A - 1 = 19
    rule = calibrate(
        np.array([0.1, 0.9, 0.2]),
        np.array([0, 2, 3]),
        np.array([False, True]),
        0.5,
        statistic="upper",
    )
    assert rule.threshold == 0.9 and rule.calibration_recall == 0.0  # strict: 0.2 > 0.9 no
    restored = AlarmRule.from_dict(rule.to_dict())
    assert restored == rule and not restored.fires(np.array([0.9])).any()


def test_guarantee_on_exchangeable_synthetic_statistics() -> None:
    """Safe episodes drawn i.i.d.: over many calibration/test draws, the mean share of test
    safe episodes that ever alarm stays at most A (the split-conformal guarantee)."""
    rng = np.random.default_rng(7)
    shares = []
    for _ in range(400):
        lengths = rng.integers(5, 30, size=120)
        offsets = np.concatenate([[0], np.cumsum(lengths)])
        values = rng.beta(2, 5, size=offsets[-1])
        maxima = episode_maxima(values, offsets)
        tau = conformal_threshold(maxima[:60], RATE)  # 60 calibration, 60 test episodes
        shares.append(float((maxima[60:] > tau).mean()))
    assert np.mean(shares) <= RATE + 0.01  # the guarantee holds in expectation
    assert np.mean(shares) >= RATE / 3  # and is not vacuous (the rule does alarm)


def write_shared_prefix_corpus(path: Path, n: int, seed: int) -> Path:
    """Every episode starts with the same 5 steps; unsafe ones then show a clear early signal
    (a Q-gap the safe ones never have) for the rest of the episode."""
    rng = np.random.default_rng(seed)
    writer = LogWriter(path, metadata(n_actions=2, state_dim=1))
    for episode in range(n):
        unsafe = rng.random() < 0.2
        length = int(rng.integers(20, 40))
        writer.begin_episode(seed * 100_000 + episode, seed=seed * 100_000 + episode)
        for t in range(length):
            if t < 5:
                q = np.array([1.0 + 0.1 * t, 1.0])
            elif unsafe:
                q = np.array([5.0, -5.0]) + rng.normal(0, 0.3, 2)
            else:
                q = np.array([1.0, 1.0]) + rng.normal(0, 0.3, 2)
            writer.write_step(t, np.array([float(t)]), int(np.argmax(q)), q, reward=1.0)
        writer.end_episode(unsafe, "violation" if unsafe else "time_limit", 0.0, np.array([0.0]))
    writer.close()
    return path


def test_shared_prefix_never_alarms_and_the_signal_does(tmp_path) -> None:
    train = load_corpus([write_shared_prefix_corpus(tmp_path / "train.mcap", 400, 1)])
    test = load_corpus([write_shared_prefix_corpus(tmp_path / "test.mcap", 300, 2)])
    monitor = SafetyMonitor.fit(train, d=0.5, trees=30, false_alarm_rate=RATE)
    curves = monitor.risk_curves(test)
    first = first_alarm_steps(test, rule_flags(curves, monitor.rule))
    safe, unsafe = ~test.unsafe, test.unsafe
    assert (first[safe] >= 0).mean() <= noise_bound(RATE, int(safe.sum()))
    assert not (first[safe] == 0).any() and not ((first >= 0) & (first < 5)).any()
    assert (first[unsafe] >= 0).mean() >= 0.9  # the signal at t=5 is caught
    assert np.median(first[unsafe & (first >= 0)]) <= 8


@pytest.mark.parametrize("case", ["cartpole", "mountaincar", "highway"])
def test_shipped_cases_keep_the_budget(case) -> None:
    train = load_corpus([SAMPLES / case / "train"])
    test = load_corpus([SAMPLES / case / "test"])
    d = {"cartpole": 0.35, "mountaincar": 0.3, "highway": 0.4}[case]  # the sample run's levels
    monitor = SafetyMonitor.fit(train, d=d, trees=50, false_alarm_rate=RATE)
    curves = monitor.risk_curves(test)
    first = first_alarm_steps(test, rule_flags(curves, monitor.rule))
    safe = ~test.unsafe
    assert (first[safe] >= 0).mean() <= noise_bound(RATE, int(safe.sum()))
    assert (first[safe] == 0).mean() <= RATE  # no t=0 alarm storm


def test_t0_storm_warning_allows_noise_only_for_a_calibrated_rule() -> None:
    from types import SimpleNamespace

    from smarla_logs.monitors import RiskCurves
    from smarla_logs.monitors.rule.checks import rule_warnings

    n, length = 300, 4
    offsets = np.arange(n + 1) * length
    values = np.full(n * length, 0.1)

    def warnings_for(rule, t0_alarming: int) -> list[str]:
        v = values.copy()
        v[offsets[:t0_alarming]] = 0.9  # these safe episodes alarm at t=0
        curves = RiskCurves(
            np.repeat(np.arange(n), length), np.tile(np.arange(length), n), v, 0 * v, v, v, 0 * v
        )
        corpus = SimpleNamespace(offsets=offsets, unsafe=np.zeros(n, dtype=bool))
        return rule_warnings(rule, curves, corpus, "test episodes")

    calibrated = AlarmRule("calibrated", "upper", 0.5, RATE, 100, 100)
    assert not warnings_for(calibrated, 18)  # 6%: within 5% + 2 sd (7.5%) on 300 episodes
    assert "alarms at t=0 on 10%" in warnings_for(calibrated, 30)[0]  # beyond the noise
    assert warnings_for(AlarmRule.fixed(0.5), 18)  # a fixed rule promises nothing: 6% > 5%
