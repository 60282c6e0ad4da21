"""What a case study is: an environment, its safety rule, and how to train an agent for it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np


@dataclass(frozen=True)
class StepOutcome:
    """How one environment step ended, as the safety rule sees it."""

    done: bool
    unsafe: bool
    termination: str  # "" while the episode runs, else why it ended


@dataclass(frozen=True)
class TrainingRecipe:
    """SB3 DQN settings plus the budget and the checkpoint screening that picks the agent."""

    dqn_kwargs: dict[str, Any]
    total_steps: int
    checkpoint_every: int
    # Greedy unsafe rate we want the shipped agent to have (the monitor needs some failures).
    target_unsafe_rate: float
    band: tuple[float, float] = (0.03, 0.20)
    screen_episodes: int = 100
    seed: int = 0  # training seed (a seed whose kept agent fails in a way a monitor can see)


@dataclass(frozen=True)
class CaseStudy:
    name: str
    env_id: str
    env_config: dict[str, Any]
    state_fields: tuple[str, ...]
    action_names: tuple[str, ...]
    safety_rule: str
    recipe: TrainingRecipe
    # Builds the env used for training (unmodified) or recording (with the safety rule).
    make_env: Callable[[bool], gym.Env]
    classify: Callable[[gym.Env, np.ndarray, bool, bool, dict], StepOutcome]
    # Seconds of simulated time per agent step: gives MCAP log times a physical meaning.
    step_seconds: float
    # Optional per-step scene (e.g. every vehicle on the road) for the visual replay.
    scene: Callable[[gym.Env], dict[str, np.ndarray]] | None = None
    notes: dict[str, str] = field(default_factory=dict)

    @property
    def n_actions(self) -> int:
        return len(self.action_names)

    def flatten_obs(self, obs: np.ndarray) -> np.ndarray:
        # A copy: envs may reuse their observation buffer, and the writer holds steps a while.
        return np.array(obs, dtype=np.float64).reshape(-1)
