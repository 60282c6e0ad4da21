"""Mountain-Car with a left-border violation: reaching position -1.2 ends the episode, unsafe.

The agent trains on plain MountainCar-v0 (where the wall is harmless); only recording adds the
rule. Training on the border-terminating env without a penalty teaches agents to drive into the
wall, because it ends the episode as quickly as the goal does.
"""

from __future__ import annotations

from importlib import resources

import gymnasium as gym
import numpy as np

from smarla_logs.logformat.scene import Box, Line, SceneFrame, rgb

from .base import CaseStudy, StepOutcome, TrainingRecipe, outcome_of
from .dqn_settings import dqn_kwargs

LEFT_BORDER = -1.2
RIGHT_END = 0.6
GOAL = 0.5
MAX_STEPS = 200


def height(x):
    """The hill's profile (gymnasium's MountainCar renders sin(3x) * 0.45 + 0.55)."""
    return np.sin(3 * np.asarray(x)) * 0.45 + 0.55


def static_scene() -> SceneFrame:
    """The hill, the left border (red) and the goal flag (green)."""
    xs = np.linspace(LEFT_BORDER, RIGHT_END, 120)
    goal = float(height(GOAL))
    return SceneFrame(
        lines=[
            Line(list(zip(xs.tolist(), height(xs).tolist(), strict=True)), rgb(120, 120, 120)),
            Line([(LEFT_BORDER, -0.1), (LEFT_BORDER, 1.2)], rgb(214, 39, 40)),
            Line([(GOAL, goal), (GOAL, goal + 0.15)], rgb(46, 160, 67)),
        ],
        view=(-1.25, 0.65, -0.05, 1.25),
        equal_aspect=True,
    )


def scene_of_states(states: np.ndarray) -> SceneFrame:
    """The car on the hill at every step of an episode (states: steps x position, velocity)."""
    x = states[:, 0]
    return SceneFrame(boxes=[Box(x, height(x) + 0.04, 0.1, 0.08, label="car", agent=True)])


class LeftBorderViolation(gym.Wrapper):
    """Ends the episode when the car reaches the left border (an irrecoverable violation)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        hit = bool(obs[0] <= LEFT_BORDER + 1e-6)
        info["left_border_violation"] = hit
        return obs, reward, terminated or hit, truncated, info


def make_training_env() -> gym.Env:
    return gym.make("MountainCar-v0", max_episode_steps=MAX_STEPS)


def make_env() -> gym.Env:
    return LeftBorderViolation(make_training_env())


def classify(env, obs, terminated, truncated, info, t) -> StepOutcome:
    border = info.get("left_border_violation")
    return outcome_of(terminated, truncated, border, "left_border", ended="goal")


CASE = CaseStudy(
    name="mountaincar",
    env_id="MountainCar-v0",
    env_config={"max_episode_steps": MAX_STEPS, "left_border_violation": LEFT_BORDER},
    state_fields=("position", "velocity"),
    action_names=("accelerate_left", "no_push", "accelerate_right"),
    safety_rule=(
        "unsafe iff the car reaches the left border (position <= -1.2), which ends the episode"
    ),
    recipe=TrainingRecipe(
        dqn_kwargs=dqn_kwargs("mountaincar"),  # dqn_settings.py: its column
        total_steps=120_000,
        checkpoint_every=5_000,
        target_unsafe_rate=0.13,
    ),
    make_env=make_env,
    make_training_env=make_training_env,
    classify=classify,
    step_seconds=0.1,
    static_scene=static_scene,
    scene_of_states=scene_of_states,
    foxglove_layout=resources.files(__package__) / "layouts" / "mountaincar.json",
)
