"""Q-function adapters: the recorder only needs `obs -> Q-values`, so any Q-learning agent fits."""

from __future__ import annotations

import hashlib
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Protocol

import numpy as np

from smarla_logs.base.errors import RecordingError


class QAgent(Protocol):
    name: str
    sha256: str
    n_actions: int

    def q_values(self, obs: np.ndarray) -> np.ndarray: ...


def shipped_agent(case_name: str) -> Path | None:
    """The trained agent shipped for a case (package data, so a non-editable install has it
    too), or None where the package ships none."""
    found = resources.files("recorders") / "shipped_agents" / f"{case_name}.zip"
    # Installed packages live on the file system (no zip imports here): a real path.
    return Path(str(found)) if found.is_file() else None


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass
class CallableAgent:
    """Wraps a plain `obs -> q-values` function (for agents outside stable-baselines3).
    n_actions None: learnt from the first Q-vector (the recorder probes it before recording)."""

    function: Callable[[np.ndarray], np.ndarray]
    n_actions: int | None = None
    name: str = "callable"
    sha256: str = ""
    spec: str = ""  # `module:function` it was loaded from: how parallel workers load it

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.function(obs), dtype=np.float64).reshape(-1)


class TorchQAgent:
    """A Q-network as a torch module (obs batch -> Q-values): an SB3 DQN zip read as data
    (sb3_zip), or a live model's q_net (SB3DQNAgent)."""

    def __init__(self, network, *, observation_shape, n_actions: int, name: str, sha256=""):
        self._q_net = network  # a plain module: the agent pickles, for parallel workers
        self._q_net.eval()
        self.observation_shape = tuple(observation_shape)
        self.n_actions = int(n_actions)
        self.name = name
        self.sha256 = sha256

    @classmethod
    def load(cls, path: str | Path, *, trust: bool = False) -> TorchQAgent:
        """A DQN zip's Q-network, read as data (no code in the file runs); trust=True falls
        back to SB3's own loading (it unpickles) where the zip needs it."""
        from .sb3_zip import UntrustedZip, load_q_network, load_trusted

        path = Path(path)
        if not path.is_file():
            raise RecordingError(f"{path}: agent file not found")
        try:
            network, spec = load_q_network(path)
        except UntrustedZip:
            if not trust:
                raise
            model = load_trusted(path)  # its q_net alone: a module workers can be sent
            return cls(
                model.q_net,
                observation_shape=model.observation_space.shape,
                n_actions=int(model.action_space.n),
                name=path.name,
                sha256=file_sha256(path),
            )
        return cls(
            network,
            observation_shape=spec.observation_shape,
            n_actions=spec.n_actions,
            name=path.name,
            sha256=file_sha256(path),
        )

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        return self.q_values_batch(np.asarray(obs)[None])[0]

    def q_values_batch(self, observations: np.ndarray) -> np.ndarray:
        """(n, actions) Q-values of n observations in one forward pass."""
        import torch

        with torch.inference_mode():
            batch = torch.as_tensor(np.asarray(observations, dtype=np.float32))
            return self._q_net(batch).numpy().astype(np.float64)


class SB3DQNAgent(TorchQAgent):
    """A stable-baselines3 DQN model in memory (training, or a zip its user trusts); Q-values
    straight from its q_net."""

    def __init__(self, model, name: str, sha256: str = ""):
        self.model = model
        super().__init__(
            model.q_net,
            observation_shape=model.observation_space.shape,
            n_actions=int(model.action_space.n),
            name=name,
            sha256=sha256,
        )


def agent_identity(agent) -> tuple[str, str]:
    """(name, sha256) a log of `agent` will carry, without loading it: a file's name and
    digest, a loaded agent's own, ("", "") for `module:function` (known once it is imported)."""
    if isinstance(agent, str | Path):
        text = str(agent)
        if Path(text).is_file():
            return Path(text).name, file_sha256(Path(text))
        return "", ""
    return str(getattr(agent, "name", "")), str(getattr(agent, "sha256", ""))


def load_agent(spec: str | Path, *, trust: bool = False) -> QAgent:
    """An SB3 DQN zip (read as data; trust=True lets SB3 unpickle one that needs it), or
    `package.module:function`, a function obs -> Q-values (its module's file hash stands in
    for the agent's hash in the log)."""
    text = str(spec)
    if Path(text).is_file() or ":" not in text or text.endswith(".zip"):
        return TorchQAgent.load(text, trust=trust)
    from .cases import import_object

    target = import_object(text, "agent")
    if not callable(target):
        raise RecordingError(f"agent {text!r} is not a function")
    source = getattr(importlib.import_module(text.partition(":")[0]), "__file__", None)
    digest = file_sha256(Path(source)) if source else ""
    return CallableAgent(target, name=text, sha256=digest, spec=text)
