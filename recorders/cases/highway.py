"""Highway driving (highway-env highway-fast-v0, 3 lanes, 30 steps): unsafe on collision."""

from __future__ import annotations

import gymnasium as gym
import highway_env  # noqa: F401  (registers the highway envs)
import numpy as np

from .base import CaseStudy, StepOutcome, TrainingRecipe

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


def make_env(for_recording: bool) -> gym.Env:
    return gym.make("highway-fast-v0", config=ENV_CONFIG)


def classify(env, obs, terminated, truncated, info) -> StepOutcome:
    if info.get("crashed") or env.unwrapped.vehicle.crashed:
        return StepOutcome(True, True, "collision")
    if terminated:
        return StepOutcome(True, False, "terminated")
    if truncated:
        return StepOutcome(True, False, "time_limit")
    return StepOutcome(False, False, "")


def scene(env) -> dict[str, np.ndarray]:
    """Every vehicle on the road in world coordinates; the ego vehicle first."""
    base = env.unwrapped
    ego = base.vehicle
    vehicles = [ego] + [v for v in base.road.vehicles if v is not ego]
    return {
        "x": np.array([v.position[0] for v in vehicles], dtype=np.float64),
        "y": np.array([v.position[1] for v in vehicles], dtype=np.float64),
        "heading": np.array([v.heading for v in vehicles], dtype=np.float64),
        "speed": np.array([v.speed for v in vehicles], dtype=np.float64),
        "length": np.array([v.LENGTH for v in vehicles], dtype=np.float64),
        "width": np.array([v.WIDTH for v in vehicles], dtype=np.float64),
        "crashed": np.array([bool(v.crashed) for v in vehicles]),
    }


CASE = CaseStudy(
    name="highway",
    env_id="highway-fast-v0",
    env_config=ENV_CONFIG,
    state_fields=tuple(f"v{i}_{f}" for i in range(5) for f in VEHICLE_FEATURES),
    action_names=("lane_left", "idle", "lane_right", "faster", "slower"),
    safety_rule="unsafe iff the ego vehicle collides with another vehicle",
    recipe=TrainingRecipe(
        # highway-env's published DQN settings for highway-fast.
        dqn_kwargs=dict(
            learning_rate=5e-4,
            batch_size=32,
            buffer_size=15_000,
            learning_starts=200,
            gamma=0.8,
            target_update_interval=50,
            train_freq=1,
            gradient_steps=1,
            exploration_fraction=0.7,
            policy_kwargs=dict(net_arch=[256, 256]),
        ),
        total_steps=30_000,  # in-band from 10k on (8.3% at 10-15k, 5% at 25-30k here)
        checkpoint_every=5_000,
        target_unsafe_rate=0.055,
        screen_episodes=60,
    ),
    make_env=make_env,
    classify=classify,
    step_seconds=1.0,
    scene=scene,
)
