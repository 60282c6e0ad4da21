"""A case the project does not ship, as a third party would write it (used by
tests/test_own_environment.py): Acrobot-v1, a hand-written energy-pumping agent, and a speed
limit on the second joint as the safety rule."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from recorders.cases import CaseStudy, outcome_of
from smarla_logs.logformat.scene import Box, Line, SceneFrame, rgb

SPEED_LIMIT = 4 * np.pi  # rad/s on the second joint: two turns a second


def q_values(obs: np.ndarray) -> np.ndarray:
    """Pumps energy: torque along the first joint's swing (a Q-function in all but training)."""
    swing = obs[4] + 0.5 * obs[5]
    return np.array([-swing, 0.1 * np.tanh(obs[1]), swing])


def overspeed(env, obs, terminated, truncated, info, t) -> bool:
    return bool(abs(obs[5]) > SPEED_LIMIT)


def make_env() -> gym.Env:
    return gym.make("Acrobot-v1")


def classify(env, obs, terminated, truncated, info, t):
    return outcome_of(
        terminated, truncated, overspeed(env, obs, terminated, truncated, info, t), why="overspeed"
    )


def static_scene() -> SceneFrame:
    return SceneFrame(
        lines=[Line([(-2.2, 1.0), (2.2, 1.0)], rgb(46, 160, 67))],  # the goal height
        view=(-2.2, 2.2, -2.2, 2.2),
        equal_aspect=True,
    )


def scene(env) -> SceneFrame:
    theta1, theta2 = env.unwrapped.state[:2]
    elbow = (np.sin(theta1), -np.cos(theta1))
    tip = (elbow[0] + np.sin(theta1 + theta2), elbow[1] - np.cos(theta1 + theta2))
    return SceneFrame(
        boxes=[Box(float(tip[0]), float(tip[1]), 0.2, 0.2, label="tip", agent=True)],
        lines=[Line([(0.0, 0.0), elbow, tip], rgb(40, 40, 40))],
    )


CASE = CaseStudy(
    name="acrobot",
    make_env=make_env,
    classify=classify,
    safety_rule="unsafe iff the second joint turns faster than 4 pi rad/s",
    step_seconds=0.2,
    static_scene=static_scene,
    scene=scene,
)
