"""Recording from the user's own loop: a gymnasium wrapper, and an SB3 callback built on it.

`RecordEpisodes(env, q_function, path)` writes every episode the loop runs through it to one
smarla log, in the same format `smarla record` writes: the observation each action was chosen
on, that action (whatever chose it), the Q-values of `q_function` there, the reward, and at the
end the safety label of the case's rule. Like Minari's DataCollector, the loop stays the user's.

The rule may end an episode the env would have let run (an unsafe step is irrecoverable): the
wrapper then returns terminated=True, so the loop resets as it would at any episode's end.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

from smarla_logs.base.errors import RecordingError
from smarla_logs.base.names import file_name
from smarla_logs.logformat import LogWriter
from smarla_logs.logformat.clock import recording_start_ns

from .agents import CallableAgent, QAgent
from .cases.base import CaseStudy
from .generic import generic_case
from .recorder import check_agent_fits, recording_metadata
from .rollout import checked_q, start_json


class RecordEpisodes(gym.Wrapper):
    """Writes each episode run through it to `path` (closed by close()). Episode ids count from
    `first_episode_id`;
    the seed given to reset() is logged with it (0 when none). `reset(options={"state": s})`
    starts from state s through the case's set_start hook; other options go to the env."""

    def __init__(
        self,
        env: gym.Env,
        q_function: Callable[[np.ndarray], np.ndarray] | QAgent,
        path: str | Path,
        case: CaseStudy | None = None,
        unsafe_when: str = "terminated",
        first_episode_id: int = 0,
        agent_name: str | None = None,
        start_time: str | int | None = None,
    ):
        """start_time: the wall-clock start the log's times count from (clock.py; None:
        SOURCE_DATE_EPOCH if set, else now)."""
        super().__init__(env)
        spec_id = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
        if case is None:
            case = generic_case(spec_id, unsafe_when)
        self.case = case.resolved(env)
        if hasattr(q_function, "q_values"):
            self.agent = q_function
        else:
            name = agent_name or getattr(q_function, "__qualname__", "callable")
            self.agent = CallableAgent(q_function, name=name)
        static = self.case.static_scene() if self.case.static_scene is not None else None
        self.log = LogWriter(
            path,
            recording_metadata(self.case, self.agent, recording_start_ns(start_time)),
            static,
            self.case.scene_per_step is not None,
            scene_of_states=self.case.scene_of_states,
            foxglove=True,
        )
        self.next_episode_id = int(first_episode_id)
        self._agent_checked = False
        self.episodes_written = 0
        self._obs = None
        self._t = 0
        self._return = 0.0
        self._open = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self._open:
            self._end_abandoned()
        options = dict(options or {})
        state = options.pop("state", None)
        obs, info = self.env.reset(seed=seed, options=options or None)
        start = {key: value for key, value in (("options", options), ("state", state)) if value}
        if state is not None:
            obs = self.case.set_start(self.env, state)
        if not self._agent_checked:
            # Checked on the loop's own first observation: a reset of ours would move its RNG.
            check_agent_fits(self.case, self.agent, self.env, obs)
            self._agent_checked = True
        episode_id = self.next_episode_id
        self.next_episode_id += 1
        self.log.begin_episode(episode_id, seed if seed is not None else 0, start_json(start))
        self._obs, self._t, self._return, self._open = obs, 0, 0.0, True
        return obs, info

    def step(self, action):
        if not self._open:
            raise RecordingError("RecordEpisodes.step before reset")
        q = checked_q(self.agent, self._obs, self._t)
        if self.case.scene_per_step is not None:
            self.log.write_scene(self._t, self.case.scene_per_step(self.env))
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.log.write_step(
            self._t, self.case.flatten_obs(self._obs), int(action), q, reward=float(reward)
        )
        self._return += float(reward)
        outcome = self.case.classify(self.env, obs, terminated, truncated, info, self._t)
        self._t += 1
        self._obs = obs
        if outcome.done:
            self.log.end_episode(
                outcome.unsafe, outcome.termination, self._return, self.case.flatten_obs(obs)
            )
            self._open = False
            self.episodes_written += 1
            info = dict(info, smarla_unsafe=outcome.unsafe)
            if not (terminated or truncated):  # the rule ended it: the loop must see it end
                terminated = True
        return obs, reward, terminated, truncated, info

    def _end_abandoned(self) -> None:
        """An episode the loop left before it ended (reset or close mid-way) is kept as one
        cut short without a violation, as a time limit is: "abandoned"."""
        self.log.end_episode(False, "abandoned", self._return, self.case.flatten_obs(self._obs))
        self._open = False
        self.episodes_written += 1

    def close(self):
        if self._open:
            self._end_abandoned()
        self.log.close()
        super().close()


def record_evaluations_callback(
    case: CaseStudy,
    out_dir: str | Path,
    every: int,
    n_episodes: int = 10,
    *,
    seed: int = 0,
):
    """An SB3 callback: every `every` training steps, `n_episodes` greedy episodes of the model
    being trained, from seeds seed.., written to OUT/{case}-step{N}.mcap (one log per
    evaluation, so each checkpoint's episodes stay apart). Evaluation runs in an env of its
    own, so training's env and episodes are untouched."""
    from stable_baselines3.common.callbacks import BaseCallback

    from .agents import SB3DQNAgent
    from .recorder import Shard, record_shard

    class RecordEvaluations(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.files: list[Path] = []

        def _on_step(self) -> bool:
            if self.num_timesteps % every == 0:
                folder = Path(out_dir)
                folder.mkdir(parents=True, exist_ok=True)
                path = (
                    folder
                    / f"{file_name(case.name, 'the case name')}-step{self.num_timesteps}.mcap"
                )
                agent = SB3DQNAgent(self.model, name=f"step {self.num_timesteps}")
                self.files.append(record_shard(case, agent, Shard(path, seed, n_episodes)))
            return True

    return RecordEvaluations()
