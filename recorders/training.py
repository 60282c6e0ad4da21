"""Train an SB3 DQN for a case study and keep the checkpoint whose greedy unsafe rate fits.

Greedy unsafe rates of DQN agents swing from 0% to 100% between seeds, budgets and checkpoints,
so a fixed budget cannot promise a useful agent. We train in slices, screen each checkpoint on
held-out seeds with the recording env, and keep the one inside the band nearest the target rate.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from smarla_logs.base.callbacks import ignore
from smarla_logs.base.errors import RecordingError

from .agents import SB3DQNAgent
from .cases.base import CaseStudy
from .rollout import EpisodeSummary, greedy_episode

# Screening seeds never overlap recording seeds used by the shipped corpora (0.. and 1_000_000..).
SCREEN_SEED_BASE = 900_000_000


@dataclass
class CheckpointScreen:
    steps: int
    unsafe_rate: float
    mean_length: float
    mean_return: float


@dataclass
class TrainingReport:
    case: str
    chosen: CheckpointScreen | None
    in_band: bool
    screens: list[CheckpointScreen] = field(default_factory=list)


def screen_agent(
    case: CaseStudy, agent, n_episodes: int, seed_base: int = SCREEN_SEED_BASE
) -> CheckpointScreen:
    env = case.make_env()
    summaries = []
    for i in range(n_episodes):
        for item in greedy_episode(env, case, agent, seed_base + i):
            if isinstance(item, EpisodeSummary):
                summaries.append(item)
    env.close()
    return CheckpointScreen(
        steps=0,
        unsafe_rate=float(np.mean([s.unsafe for s in summaries])),
        mean_length=float(np.mean([s.length for s in summaries])),
        mean_return=float(np.mean([s.episode_return for s in summaries])),
    )


def choose_checkpoint(
    screens: list[CheckpointScreen], band: tuple[float, float], target: float
) -> tuple[int | None, bool]:
    """Index of the screen to keep and whether it lies in the band (else the nearest to it)."""
    if not screens:
        return None, False
    low, high = band
    inside = [i for i, s in enumerate(screens) if low <= s.unsafe_rate <= high]
    candidates = inside or list(range(len(screens)))
    best = min(candidates, key=lambda i: (abs(screens[i].unsafe_rate - target), -screens[i].steps))
    return best, bool(inside)


def train_agent(
    case: CaseStudy,
    total_steps: int | None,
    out: Path,
    seed: int | None = None,
    *,
    on_screen: Callable[[CheckpointScreen], None] | None = None,
) -> TrainingReport:
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(1)  # small MLPs: threads cost more than they give
    recipe = case.recipe
    if recipe is None:
        raise RecordingError(f"case {case.name!r} has no training recipe; train the agent yourself")
    total_steps = total_steps or recipe.total_steps
    seed = recipe.seed if seed is None else seed
    env = case.training_env()
    model = DQN("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **recipe.dqn_kwargs)
    screens: list[CheckpointScreen] = []
    snapshots: list[bytes] = []
    done = 0
    while done < total_steps:
        chunk = min(recipe.checkpoint_every, total_steps - done)
        model.learn(chunk, reset_num_timesteps=False)
        done += chunk
        screen = screen_agent(case, SB3DQNAgent(model, name="checkpoint"), recipe.screen_episodes)
        screen.steps = done
        screens.append(screen)
        buffer = io.BytesIO()
        model.save(buffer, exclude=["replay_buffer"])
        snapshots.append(buffer.getvalue())
        (on_screen or ignore)(screen)
    env.close()
    best, in_band = choose_checkpoint(screens, recipe.band, recipe.target_unsafe_rate)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(snapshots[best])
    return TrainingReport(case.name, screens[best], in_band, screens)
