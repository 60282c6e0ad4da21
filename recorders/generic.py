"""A case from the command line alone: `--env ENV_ID --unsafe-when RULE`, no code.

Everything here pickles (plain classes, no closures), so `--jobs` sends the case to workers.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from smarla_logs.base import bounded_json
from smarla_logs.base.errors import RecordingError
from smarla_logs.base.names import file_name

from .cases import import_object
from .cases.base import CaseStudy, StepOutcome, outcome_of

RULE_HELP = (
    "crashed (info['crashed'] or env.unwrapped.vehicle.crashed), terminated (the env's own "
    "termination is the violation), info:KEY (info[KEY] is true), or package.module:function "
    "(called as f(env, obs, terminated, truncated, info, t) -> bool)"
)


@dataclass(frozen=True)
class MakeEnv:
    """gym.make(env_id, **config); `module:EnvId` imports the module that registers it first
    (gymnasium's own convention, e.g. highway_env:highway-fast-v0)."""

    env_id: str
    config: dict[str, Any]

    def __call__(self) -> gym.Env:
        try:
            return gym.make(self.env_id, **self.config)
        except (gym.error.Error, ModuleNotFoundError) as exc:
            raise RecordingError(f"--env {self.env_id}: {exc}") from None
        except TypeError as exc:  # a keyword the env does not take
            raise RecordingError(f"--env-config for {self.env_id}: {exc}") from None


@dataclass(frozen=True)
class UnsafeWhen:
    """The safety rule `--unsafe-when` names; an unsafe step ends the episode."""

    rule: str

    def __post_init__(self) -> None:
        self.predicate()  # a wrong rule fails before any env is made

    def predicate(self):
        if self.rule in ("crashed", "terminated") or self.rule.startswith("info:"):
            if self.rule == "info:":
                raise RecordingError("--unsafe-when info:KEY needs a KEY")
            return None
        if ":" in self.rule:
            function = import_object(self.rule, "--unsafe-when")
            if not callable(function):
                raise RecordingError(f"--unsafe-when {self.rule!r} is not a function")
            return function
        raise RecordingError(f"--unsafe-when {self.rule!r}: expected {RULE_HELP}")

    def __call__(self, env, obs, terminated, truncated, info, t) -> StepOutcome:
        if self.rule == "terminated":
            unsafe = bool(terminated)
        elif self.rule == "crashed":
            vehicle = getattr(getattr(env, "unwrapped", None), "vehicle", None)  # None offline
            unsafe = bool(info.get("crashed")) or bool(getattr(vehicle, "crashed", False))
        elif self.rule.startswith("info:"):
            unsafe = bool(info.get(self.rule[5:]))
        else:
            unsafe = bool(self.predicate()(env, obs, terminated, truncated, info, t))
        return outcome_of(terminated, truncated, unsafe, why=self.rule.split(":")[-1])


def case_name(env_id: str) -> str:
    """A file-name-safe name: "highway_env:highway-fast-v0" -> "highway-fast-v0"."""
    return re.sub(r"[^a-z0-9]+", "-", env_id.split(":")[-1].lower()).strip("-") or "env"


def parse_env_config(text: str | None) -> dict[str, Any]:
    if not text:
        return {}
    try:
        config = bounded_json.loads(text)
    except json.JSONDecodeError as exc:
        raise RecordingError(f"--env-config is not JSON ({exc.msg} at {exc.pos})") from None
    except ValueError as exc:  # too large or too deep
        raise RecordingError(f"--env-config: {exc}") from None
    if not isinstance(config, dict):
        raise RecordingError("--env-config must be a JSON object (gym.make's keyword arguments)")
    return config


def generic_case(
    env_id: str,
    unsafe_when: str,
    env_config: dict[str, Any] | None = None,
    name: str | None = None,
    *,
    step_seconds: float = 1.0,
) -> CaseStudy:
    """A case for any registered gymnasium env: names from its spaces, the config in the log."""
    config = dict(env_config or {})
    if name is not None:  # it names the log files: one plain name, inside --out
        file_name(name, "--name")
    return CaseStudy(
        name=name or case_name(env_id),
        make_env=MakeEnv(env_id, config),
        classify=UnsafeWhen(unsafe_when),
        env_id=env_id,
        env_config=config,
        safety_rule=f"unsafe when {unsafe_when}",
        step_seconds=step_seconds,
    )
