"""A gymnasium wrapper that runs the SMARLA monitor live and can stop an episode on alarm.

The risk of step t is computed from the Q-values of the state the agent is about to act on,
before the action runs, so a safety mechanism can intervene in time. The mechanism is a hook:
`mechanism(risk, env) -> bool` (True stops the episode); by default alarms are only reported.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from smarla_logs.monitors import CRITERIA, Monitor, Risk

Mechanism = Callable[[Risk, gym.Env], bool]


def stop_on_alarm(criterion: str | None = None) -> Mechanism:
    """The simplest mechanism: end the episode at the first alarm of the monitor's rule (or of
    `criterion` at the rule's threshold)."""
    if criterion is None:
        return lambda risk, env: risk.alarm
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}")
    return lambda risk, env: risk.alarms[criterion]


class SafetyMonitorWrapper(gym.Wrapper):
    def __init__(
        self,
        env: gym.Env,
        monitor: Monitor,
        q_function: Callable[[np.ndarray], np.ndarray],
        threshold: float | None = None,  # None: the monitor's own rule
        mechanism: Mechanism | None = None,
        alarm_on_unseen: bool = False,
    ):
        super().__init__(env)
        self.online = monitor.online(threshold, alarm_on_unseen)
        self.q_function = q_function
        self.mechanism = mechanism
        self._obs = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.online.start_episode()
        self._obs = obs
        return obs, info

    def step(self, action):
        risk = self.online.step(self.q_function(self._obs))
        if self.mechanism is not None and self.mechanism(risk, self.env):
            # Stopped before the action runs: the env does not advance.
            return self._obs, 0.0, False, True, {"smarla_risk": risk, "smarla_stopped": True}
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["smarla_risk"] = risk
        info["smarla_stopped"] = False
        self._obs = obs
        return obs, reward, terminated, truncated, info
