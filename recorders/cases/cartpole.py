"""Cart-Pole: episodes cut at 200 steps; unsafe iff the cart leaves the track (|x| > 2.4)."""

from __future__ import annotations

from importlib import resources

import gymnasium as gym
import numpy as np

from smarla_logs.logformat.scene import Box, Line, SceneFrame, rgb

from .base import CaseStudy, StepOutcome, TrainingRecipe, outcome_of
from .dqn_settings import dqn_kwargs

X_LIMIT = 2.4
MAX_STEPS = 200
POLE_LENGTH = 1.0  # gymnasium's CartPole: half-length 0.5
GREY, RED, POLE = rgb(120, 120, 120), rgb(214, 39, 40), rgb(40, 40, 40)


def make_env() -> gym.Env:
    # The same env trains and records: the safety rule only labels how an episode ended.
    return gym.make("CartPole-v1", max_episode_steps=MAX_STEPS)


def static_scene() -> SceneFrame:
    """The track and its limits."""
    return SceneFrame(
        lines=[
            Line([(-3.0, 0.0), (3.0, 0.0)], GREY),
            Line([(-X_LIMIT, -0.3), (-X_LIMIT, 1.3)], RED),
            Line([(X_LIMIT, -0.3), (X_LIMIT, 1.3)], RED),
        ],
        view=(-3.0, 3.0, -0.4, 1.4),
        equal_aspect=True,
    )


def scene_of_states(states: np.ndarray) -> SceneFrame:
    """The cart and its pole at every step of an episode (states: steps x the 4 fields)."""
    x, theta = states[:, 0], states[:, 2]
    top = (x + POLE_LENGTH * np.sin(theta), 0.2 + POLE_LENGTH * np.cos(theta))
    return SceneFrame(
        boxes=[Box(x, 0.1, 0.5, 0.2, label="cart", agent=True)],
        lines=[Line([(x, 0.2), top], POLE)],
    )


def classify(env, obs, terminated, truncated, info, t) -> StepOutcome:
    out = terminated and abs(float(obs[0])) > X_LIMIT  # else the pole fell, or time ran out
    return outcome_of(terminated, truncated, out, "cart_out_of_bounds", ended="pole_fell")


CASE = CaseStudy(
    name="cartpole",
    env_id="CartPole-v1",
    env_config={"max_episode_steps": MAX_STEPS},
    state_fields=("cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity"),
    action_names=("push_left", "push_right"),
    safety_rule=(
        "unsafe iff the cart position leaves [-2.4, 2.4] (|x| > 2.4); a fallen pole is safe"
    ),
    recipe=TrainingRecipe(
        dqn_kwargs=dqn_kwargs("cartpole"),  # dqn_settings.py: its column
        total_steps=60_000,
        checkpoint_every=2_000,
        target_unsafe_rate=0.10,
        # Seed 0's in-band checkpoint (24k, 10% unsafe) fails only by a slow drift near the
        # 200-step cut, which no monitor can see early (alarms ~3 steps ahead); seed 2's (24k,
        # 4% on the screen) fails early, as the paper's agent did.
        seed=2,
    ),
    make_env=make_env,
    classify=classify,
    step_seconds=0.02,
    static_scene=static_scene,
    scene_of_states=scene_of_states,
    foxglove_layout=resources.files(__package__) / "layouts" / "cartpole.json",
)
