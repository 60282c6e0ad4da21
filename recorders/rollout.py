"""One greedy episode of an agent in an env, step by step (for recording and screening)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from .agents import QAgent
from .cases.base import CaseStudy


@dataclass
class StepRecord:
    t: int
    state: np.ndarray  # the observation the agent acted on, flattened
    action: int
    q_values: np.ndarray
    reward: float
    scene: dict[str, np.ndarray] | None  # world state at the time of `state`


@dataclass
class EpisodeSummary:
    length: int
    unsafe: bool
    termination: str
    episode_return: float
    final_state: np.ndarray  # the observation the episode ended in (shows the violation)


def greedy_episode(
    env, case: CaseStudy, agent: QAgent, seed: int, with_scene: bool = False
) -> Iterator[StepRecord | EpisodeSummary]:
    """Yields a StepRecord per step, then the EpisodeSummary. Greedy = argmax of the logged Q."""
    obs, _ = env.reset(seed=seed)
    total = 0.0
    t = 0
    while True:
        q = agent.q_values(obs)
        if not np.all(np.isfinite(q)):
            raise ValueError(f"agent returned non-finite Q-values at step {t}: {q}")
        action = int(np.argmax(q))
        scene = case.scene(env) if (with_scene and case.scene) else None
        next_obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        yield StepRecord(t, case.flatten_obs(obs), action, q, float(reward), scene)
        outcome = case.classify(env, next_obs, terminated, truncated, info)
        t += 1
        if outcome.done:
            yield EpisodeSummary(
                t, outcome.unsafe, outcome.termination, total, case.flatten_obs(next_obs)
            )
            return
        obs = next_obs
