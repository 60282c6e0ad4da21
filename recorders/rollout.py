"""One greedy episode of an agent in an env, step by step (for recording and screening)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from smarla_logs.logformat.scene import SceneFrame

from .agents import QAgent
from .cases.base import CaseStudy

# A start: {"options": {...}} (passed to env.reset) and/or {"state": [...]} (set after reset).
Start = dict[str, Any]


@dataclass
class StepRecord:
    t: int
    state: np.ndarray  # the observation the agent acted on, flattened
    action: int
    q_values: np.ndarray
    reward: float
    scene: SceneFrame | None  # the world at the time of `state`


@dataclass
class EpisodeSummary:
    length: int
    unsafe: bool
    termination: str
    episode_return: float
    final_state: np.ndarray  # the observation the episode ended in (shows the violation)


def start_json(start: Start | None) -> str:
    return json.dumps(start, sort_keys=True) if start else ""


def reset_env(env, case: CaseStudy, seed: int | None, start: Start | None):
    obs, _ = env.reset(seed=seed, options=(start or {}).get("options"))
    if start and "state" in start:
        obs = case.set_start(env, start["state"])
    return obs


def checked_q(agent: QAgent, obs, t: int) -> np.ndarray:
    q = agent.q_values(obs)
    if not np.all(np.isfinite(q)):
        raise ValueError(f"agent returned non-finite Q-values at step {t}: {q}")
    return q


def greedy_episode(
    env,
    case: CaseStudy,
    agent: QAgent,
    seed: int,
    *,
    with_scene: bool = False,
    start: Start | None = None,
) -> Iterator[StepRecord | EpisodeSummary]:
    """Yields a StepRecord per step, then the EpisodeSummary. Greedy = argmax of the logged Q."""
    obs = reset_env(env, case, seed, start)
    total = 0.0
    t = 0
    while True:
        q = checked_q(agent, obs, t)
        action = int(np.argmax(q))
        scene = case.scene_per_step(env) if (with_scene and case.scene_per_step) else None
        next_obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        yield StepRecord(t, case.flatten_obs(obs), action, q, float(reward), scene)
        outcome = case.classify(env, next_obs, terminated, truncated, info, t)
        t += 1
        if outcome.done:
            yield EpisodeSummary(
                t, outcome.unsafe, outcome.termination, total, case.flatten_obs(next_obs)
            )
            return
        obs = next_obs
