"""What a case is: a plug-in that says how to make the env and when a step is unsafe.

Everything else is optional: names of state fields and actions (derived from the spaces when
not given), a scene for the viewers, how to put the env in a given start state, and a training
recipe for `smarla train-agent`. docs/your-own-environment.md walks through writing one.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from smarla_logs.base.errors import RecordingError
from smarla_logs.logformat.scene import SceneFrame


@dataclass(frozen=True)
class StepOutcome:
    """How one environment step ended, as the safety rule sees it."""

    done: bool
    unsafe: bool
    termination: str  # "" while the episode runs, else why it ended


def outcome_of(
    terminated: bool,
    truncated: bool,
    unsafe: bool,
    why: str = "unsafe",
    *,
    ended: str = "terminated",
) -> StepOutcome:
    """The usual rule: an unsafe step ends the episode (a violation is irrecoverable), `why`
    its termination; otherwise the env's own termination (`ended`) or truncation does."""
    if unsafe:
        return StepOutcome(True, True, why)
    if terminated:
        return StepOutcome(True, False, ended)
    if truncated:
        return StepOutcome(True, False, "time_limit")
    return StepOutcome(False, False, "")


@dataclass(frozen=True)
class TrainingRecipe:
    """SB3 DQN settings plus the budget and the checkpoint screening that picks the agent."""

    dqn_kwargs: dict[str, Any]
    total_steps: int
    checkpoint_every: int
    # Greedy unsafe rate we want the kept agent to have (the monitor needs some failures).
    target_unsafe_rate: float
    band: tuple[float, float] = (0.03, 0.20)
    screen_episodes: int = 100
    seed: int = 0  # training seed (a seed whose kept agent fails in a way a monitor can see)


# classify(env, next_obs, terminated, truncated, info, t): t is the index of the step just taken.
Classify = Callable[[gym.Env, np.ndarray, bool, bool, dict, int], StepOutcome]


def set_unwrapped_state(env: gym.Env, state) -> np.ndarray:
    """Default start-state hook: classic-control envs keep their whole state in
    `unwrapped.state`; the observation is rebuilt from it where the env can (`_get_obs`,
    Acrobot's `_get_ob`), else it is the state itself when the shapes agree."""
    base = env.unwrapped
    name = type(base).__name__
    if not hasattr(base, "state"):
        raise RecordingError(
            f"{name} has no `state` to set; give the case a set_start hook or use reset "
            "options instead of start states"
        )
    base.state = np.asarray(state, dtype=np.float64)
    for observe in ("_get_obs", "_get_ob"):
        if hasattr(base, observe):
            return np.asarray(getattr(base, observe)())
    if base.state.shape != env.observation_space.shape:
        raise RecordingError(
            f"{name}: a start state of shape {base.state.shape} is not an observation of shape "
            f"{env.observation_space.shape}; give the case a set_start hook"
        )
    return np.asarray(base.state, dtype=env.observation_space.dtype)


@dataclass(frozen=True)
class CaseStudy:
    name: str
    # The env episodes are recorded in (with the safety rule's wrappers, if any).
    make_env: Callable[[], gym.Env]
    classify: Classify
    state_fields: tuple[str, ...] | None = None  # None: obs_0, obs_1, ... from the space
    action_names: tuple[str, ...] | None = None  # None: action_0, ... from the space
    env_id: str = ""  # None given: the env's spec id
    env_config: dict[str, Any] = field(default_factory=dict)
    safety_rule: str = ""  # in words, for the log's metadata
    # Seconds of simulated time per agent step: gives MCAP log times a physical meaning.
    step_seconds: float = 1.0
    # Viewers draw what these return: static shapes once, moving shapes per step (before the
    # step's action), in the case's coordinates with y up. Either may be absent.
    static_scene: Callable[[], SceneFrame] | None = None
    scene: Callable[[gym.Env], SceneFrame] | None = None
    # Or, where the moving shapes follow from the logged states alone: the frames of a whole
    # episode from its states (steps x state fields), as one SceneFrame whose numbers are
    # arrays with a value per step (or scalars). Drawn when the episode is written, with no
    # per-step cost; used instead of `scene` when both are given.
    scene_of_states: Callable[[np.ndarray], SceneFrame] | None = None
    # Puts a reset env in a given start state and returns the observation there.
    set_start: Callable[[gym.Env, Any], np.ndarray] = set_unwrapped_state
    recipe: TrainingRecipe | None = None  # for train-agent only
    make_training_env: Callable[[], gym.Env] | None = None  # None: make_env
    notes: dict[str, str] = field(default_factory=dict)
    # Where it was loaded from ("cartpole", "pkg.module:CASE"): how parallel workers load it.
    spec: str = ""
    # A Foxglove layout (JSON, Foxglove's layout format) shipped with the plug-in, which
    # `smarla replay --overlay` writes beside the overlay (a path, or a package resource:
    # importlib.resources.files(...) / NAME); None: one made from the names.
    foxglove_layout: str | Path | Traversable | None = None

    def layout(self) -> dict | None:
        """The shipped Foxglove layout, read; a file that is not a JSON object is an error
        naming it."""
        if self.foxglove_layout is None:
            return None
        try:
            source = self.foxglove_layout
            source = source if hasattr(source, "read_text") else Path(source)
            layout = json.loads(source.read_text())
        except (OSError, ValueError) as exc:
            raise RecordingError(
                f"case {self.name!r}: its Foxglove layout {self.foxglove_layout} cannot be "
                f"read ({exc})"
            ) from None
        if not isinstance(layout, dict) or "configById" not in layout:
            raise RecordingError(
                f"case {self.name!r}: {self.foxglove_layout} is not a Foxglove layout "
                "(a JSON object with configById)"
            )
        return layout

    @property
    def n_actions(self) -> int:
        if self.action_names is None:
            raise RecordingError(f"case {self.name!r}: action names not resolved yet")
        return len(self.action_names)

    @property
    def scene_per_step(self) -> Callable[[gym.Env], SceneFrame] | None:
        """`scene`, where the frames must be drawn step by step from the env."""
        return self.scene if self.scene_of_states is None else None

    def training_env(self) -> gym.Env:
        return (self.make_training_env or self.make_env)()

    def flatten_obs(self, obs: np.ndarray) -> np.ndarray:
        # A copy: envs may reuse their observation buffer, and the writer holds steps a while.
        return np.array(obs, dtype=np.float64).reshape(-1)

    def resolved(self, env: gym.Env) -> CaseStudy:
        """The case with every name filled in from the env's spaces, checked against them:
        a count that differs is an error naming both numbers, before any step is written."""
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise RecordingError(
                f"case {self.name!r}: Q-learning agents need a discrete action space; the env "
                f"has {env.action_space}"
            )
        n_actions = int(env.action_space.n)
        shape = env.observation_space.shape
        if shape is None:
            raise RecordingError(
                f"case {self.name!r}: the env's observation space {env.observation_space} has "
                "no fixed shape (flatten it with a gymnasium wrapper)"
            )
        n_values = int(np.prod(shape))
        fields = self.state_fields or tuple(f"obs_{i}" for i in range(n_values))
        actions = self.action_names or tuple(f"action_{i}" for i in range(n_actions))
        if len(fields) != n_values:
            raise RecordingError(
                f"case {self.name!r} names {len(fields)} state fields but its env's "
                f"observations have {n_values} values ({env.observation_space})"
            )
        if len(actions) != n_actions:
            raise RecordingError(
                f"case {self.name!r} names {len(actions)} actions but its env has {n_actions} "
                f"({env.action_space})"
            )
        env_id = self.env_id or (env.spec.id if env.spec is not None else type(env).__name__)
        return replace(self, state_fields=tuple(fields), action_names=tuple(actions), env_id=env_id)
