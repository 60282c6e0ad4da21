"""The live monitor inside a gymnasium env equals the replay of the same episode's log."""

from __future__ import annotations

import numpy as np
import pytest
from repo_paths import SAMPLES

from smarla_logs.corpus import load_corpus
from smarla_logs.monitors.smarla.model import SafetyMonitor

pytestmark = pytest.mark.slow  # records episodes with real agents


def test_wrapper_risk_equals_replay_and_can_stop(tmp_path, cartpole_agent) -> None:
    from recorders.agents import load_agent
    from recorders.cases import get_case
    from recorders.recorder import record
    from recorders.safety_wrapper import SafetyMonitorWrapper, stop_on_alarm

    train = load_corpus([SAMPLES / "cartpole" / "train"])
    monitor = SafetyMonitor.fit(train, d=2.0, trees=30)
    agent = load_agent(cartpole_agent)
    case = get_case("cartpole")
    # Re-record two unsafe and two safe training episodes: the monitor alarms on the former.
    seeds = [*train.seed[train.unsafe][:2], *train.seed[~train.unsafe][:2]]
    corpus = load_corpus(
        [
            record(case, cartpole_agent, 1, int(seed), out_dir=tmp_path / str(seed))[0]
            for seed in seeds
        ]
    )
    curves = monitor.risk_curves(corpus)
    env = SafetyMonitorWrapper(case.make_env(), monitor, agent.q_values)
    for episode in range(corpus.n_episodes):
        obs, _ = env.reset(seed=int(corpus.seed[episode]))
        live = []
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(int(np.argmax(agent.q_values(obs))))
            live.append(info["smarla_risk"].up)
            done = terminated or truncated
        np.testing.assert_allclose(live, curves.up[corpus.episode_slice(episode)], atol=1e-12)
    # With a stopping mechanism, an episode whose replay alarms ends at its first alarm step.
    alarmed = [
        e for e in range(corpus.n_episodes) if (curves.up[corpus.episode_slice(e)] >= 0.5).any()
    ]
    assert alarmed
    episode = alarmed[0]
    first = int(np.argmax(curves.up[corpus.episode_slice(episode)] >= 0.5))
    env = SafetyMonitorWrapper(
        case.make_env(), monitor, agent.q_values, mechanism=stop_on_alarm("upper")
    )
    obs, _ = env.reset(seed=int(corpus.seed[episode]))
    for _ in range(first + 1):
        obs, _, terminated, truncated, info = env.step(int(np.argmax(agent.q_values(obs))))
    assert info["smarla_stopped"] and truncated and info["smarla_risk"].t == first
