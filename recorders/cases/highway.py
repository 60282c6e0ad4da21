"""Highway driving (highway-env highway-fast-v0, 3 lanes, 30 steps): unsafe on collision."""

from __future__ import annotations

from importlib import resources

import gymnasium as gym
import highway_env  # noqa: F401  (registers the highway envs)

from smarla_logs.logformat.scene import Box, Line, SceneFrame, rgb

from .base import CaseStudy, StepOutcome, TrainingRecipe, outcome_of
from .dqn_settings import dqn_kwargs

gym.register_envs(highway_env)

ENV_CONFIG = {
    "lanes_count": 3,
    "duration": 30,
    "collision_reward": -10,
    "normalize_reward": True,
    "observation": {
        "type": "Kinematics",
        "vehicles_count": 5,
        "features": ["presence", "x", "y", "vx", "vy"],
    },
}
VEHICLE_FEATURES = ("presence", "x", "y", "vx", "vy")
LANE_WIDTH = 4.0  # highway-env's StraightLane.DEFAULT_WIDTH
VIEW = (-40.0, 80.0)  # metres behind / ahead of the ego vehicle: the camera follows it


def make_env() -> gym.Env:
    return gym.make("highway-fast-v0", config=ENV_CONFIG)


def static_scene() -> SceneFrame:
    """Lane boundaries, in metres relative to the ego vehicle's x."""
    lines = [
        Line([(VIEW[0], (b - 0.5) * LANE_WIDTH), (VIEW[1], (b - 0.5) * LANE_WIDTH)])
        for b in range(ENV_CONFIG["lanes_count"] + 1)
    ]
    return SceneFrame(lines=lines, view=(*VIEW, -4.0, 12.0))


def scene(env) -> SceneFrame:
    """Every vehicle in view, relative to the ego vehicle's x; the ego vehicle first."""
    base = env.unwrapped
    ego = base.vehicle
    boxes = [
        Box(
            0.0,
            float(ego.position[1]),
            ego.LENGTH,
            ego.WIDTH,
            float(ego.heading),
            label="ego",
            agent=True,
        )
    ]
    for vehicle in base.road.vehicles:
        relative = float(vehicle.position[0] - ego.position[0])
        if vehicle is ego or not VIEW[0] <= relative <= VIEW[1]:
            continue
        color = rgb(214, 39, 40) if vehicle.crashed else rgb(150, 150, 170)
        boxes.append(
            Box(
                relative,
                float(vehicle.position[1]),
                vehicle.LENGTH,
                vehicle.WIDTH,
                float(vehicle.heading),
                color,
            )
        )
    return SceneFrame(boxes=boxes)


def classify(env, obs, terminated, truncated, info, t) -> StepOutcome:
    crashed = info.get("crashed") or env.unwrapped.vehicle.crashed
    return outcome_of(terminated, truncated, crashed, "collision")


CASE = CaseStudy(
    name="highway",
    env_id="highway-fast-v0",
    env_config=ENV_CONFIG,
    state_fields=tuple(f"v{i}_{f}" for i in range(5) for f in VEHICLE_FEATURES),
    action_names=("lane_left", "idle", "lane_right", "faster", "slower"),
    safety_rule="unsafe iff the ego vehicle collides with another vehicle",
    recipe=TrainingRecipe(
        dqn_kwargs=dqn_kwargs("highway"),  # dqn_settings.py: its column
        total_steps=30_000,  # in-band from 10k on (8.3% at 10-15k, 5% at 25-30k here)
        checkpoint_every=5_000,
        target_unsafe_rate=0.055,
        screen_episodes=60,
    ),
    make_env=make_env,
    classify=classify,
    step_seconds=1.0,
    static_scene=static_scene,
    scene=scene,
    foxglove_layout=resources.files(__package__) / "layouts" / "highway.json",
)
