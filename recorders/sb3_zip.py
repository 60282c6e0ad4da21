"""A stable-baselines3 DQN zip read as data: nothing in the file runs.

SB3's `save_to_zip_file` writes `data`, a JSON object of the model's attributes (a value JSON
cannot hold is cloudpickled, base64, under ":serialized:", beside ":type:" and its first-level
attributes: as JSON where they can be, else as their repr strings), and `policy.pth`, the
policy's state dict (torch.save). Only the JSON-readable parts are read here (the observation
shape, the action count, net_arch and the activation of policy_kwargs) and the weights with
`torch.load(weights_only=True)`; the Q-network is rebuilt in plain torch as SB3's QNetwork
for a Box observation is: flatten, then Linear and the activation per net_arch width, then a
Linear to the actions (state dict keys q_net.q_net.0, .2, .4, ...). A zip whose needed
fields exist only as pickles, or whose network is not that one, is refused with one line;
`load_trusted` hands it to SB3 itself, which unpickles (for `--trust-agent`).
"""

from __future__ import annotations

import io
import json
import math
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

from smarla_logs.base.errors import RecordingError

DATA_LIMIT = 64 << 20  # the `data` JSON of a real DQN is ~15 KB
WEIGHTS_LIMIT = 1 << 30  # policy.pth: both networks' float32 weights
DEFAULT_NET_ARCH = (64, 64)  # SB3's DQNPolicy when policy_kwargs gives none
SERIALIZED = ":serialized:"
TRUST_HINT = "pass --trust-agent to let stable-baselines3 unpickle it (runs code from the file)"
ACTIVATIONS = (
    "ReLU", "Tanh", "ELU", "LeakyReLU", "SELU", "SiLU", "GELU", "Sigmoid", "Mish", "Softplus",
)  # fmt: skip
FLATTEN_EXTRACTOR = "<class 'stable_baselines3.common.torch_layers.FlattenExtractor'>"
# policy_kwargs that do not change the Q-network's forward pass on a Box observation
INFERENCE_NEUTRAL = {"optimizer_class", "optimizer_kwargs", "normalize_images"}


@dataclass(frozen=True)
class QNetworkSpec:
    observation_shape: tuple[int, ...]
    n_actions: int
    net_arch: tuple[int, ...]
    activation: str  # a torch.nn class name from ACTIVATIONS


class UntrustedZip(RecordingError):
    """The zip's needed fields exist only as pickles: readable only by unpickling."""


def load_q_network(path: Path):
    """(torch module obs -> Q-values, QNetworkSpec) of the DQN zip at `path`, read as data."""
    archive = _open(path)
    with archive:
        data = _json_data(archive, path)
        spec = network_spec(data, path)
        weights = _weights(archive, path)
    return build_q_network(spec, weights, path), spec


def load_trusted(path: Path):
    """SB3's own loading (it unpickles `data`): only for a zip its user vouches for."""
    from stable_baselines3 import DQN

    try:
        return DQN.load(str(path), device="cpu")
    except Exception as exc:  # SB3 raises many kinds for a bad zip
        raise RecordingError(f"{path}: not a stable-baselines3 DQN zip ({exc})") from None


def _open(path: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError) as exc:
        raise RecordingError(f"{path}: not a stable-baselines3 DQN zip ({exc})") from None


def _member(archive: zipfile.ZipFile, name: str, limit: int, path: Path) -> bytes:
    """One member's bytes, never more than `limit` (a declared size can lie)."""
    try:
        info = archive.getinfo(name)
    except KeyError:
        raise RecordingError(
            f"{path}: not a stable-baselines3 DQN zip (no {name!r} in it)"
        ) from None
    if info.file_size > limit:
        raise RecordingError(f"{path}: {name} declares {info.file_size} bytes, over {limit}")
    try:
        with archive.open(info) as stream:
            body = stream.read(limit + 1)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError) as exc:
        raise RecordingError(f"{path}: {name} is damaged ({exc})") from None
    if len(body) > limit:
        raise RecordingError(f"{path}: {name} holds more than {limit} bytes")
    return body


def _json_data(archive: zipfile.ZipFile, path: Path) -> dict:
    body = _member(archive, "data", DATA_LIMIT, path)
    try:
        data = json.loads(body)
    except (ValueError, RecursionError) as exc:
        raise RecordingError(f"{path}: its data entry is not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise RecordingError(f"{path}: its data entry is not a JSON object")
    return data


def _readable(data: dict, key: str, path: Path) -> dict:
    """A serialized entry's JSON-readable first-level attributes (its ":serialized:" blob is
    never decoded)."""
    entry = data.get(key)
    if not isinstance(entry, dict):
        raise UntrustedZip(f"{path}: no {key} in its data; {TRUST_HINT}")
    return entry


def network_spec(data: dict, path: Path) -> QNetworkSpec:
    """What the Q-network needs, from the JSON-readable parts of SB3's `data` only."""
    observations = _readable(data, "observation_space", path)
    if "spaces.box.Box" not in str(observations.get(":type:", "")):
        raise RecordingError(
            f"{path}: observations of {observations.get(':type:', 'an unknown space')}; "
            "a zip read as data needs a Box observation space"
        )
    shape = observations.get("_shape", observations.get("shape"))
    if not (isinstance(shape, list) and shape and all(_size(n) for n in shape)):
        raise UntrustedZip(
            f"{path}: its observation shape is stored only as a pickle; {TRUST_HINT}"
        )
    if str(observations.get("dtype", "")) == "uint8" and len(shape) == 3:
        raise RecordingError(f"{path}: image observations (a CNN policy) are not read as data")
    actions = _readable(data, "action_space", path)
    if "spaces.discrete.Discrete" not in str(actions.get(":type:", "")):
        raise RecordingError(
            f"{path}: actions of {actions.get(':type:', 'an unknown space')}; a DQN's are Discrete"
        )
    n = _integer(actions.get("n"))
    if n is None or n < 1:
        raise UntrustedZip(f"{path}: its action count is stored only as a pickle; {TRUST_HINT}")
    if _integer(actions.get("start", 0)) != 0:
        raise RecordingError(f"{path}: a Discrete action space that does not start at 0")
    net_arch, activation = _policy_settings(data.get("policy_kwargs"), path)
    return QNetworkSpec(tuple(int(s) for s in shape), n, net_arch, activation)


def _size(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 < value < 1 << 31


def _integer(value) -> int | None:
    """An int stored as JSON or as a numpy scalar's repr ('2')."""
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, str) and re.fullmatch(r"-?\d{1,18}", value.strip()):
        return int(value)
    return None


def _policy_settings(kwargs, path: Path) -> tuple[tuple[int, ...], str]:
    """net_arch and the activation's class name from policy_kwargs (plain JSON, or the
    readable attributes beside a pickle: an activation class is kept as its repr)."""
    if kwargs is None:
        return DEFAULT_NET_ARCH, "ReLU"
    if not isinstance(kwargs, dict):
        raise RecordingError(f"{path}: policy_kwargs is not an object")
    settings = {k: v for k, v in kwargs.items() if not k.startswith(":")}
    if SERIALIZED in kwargs and not settings:  # SB3 writes a dict's keys beside its pickle
        raise UntrustedZip(f"{path}: its policy_kwargs are stored only as a pickle; {TRUST_HINT}")
    net_arch = settings.pop("net_arch", list(DEFAULT_NET_ARCH))
    if not (isinstance(net_arch, list) and all(_size(width) for width in net_arch)):
        raise UntrustedZip(f"{path}: its net_arch is not a list of layer widths; {TRUST_HINT}")
    activation = "ReLU"
    if "activation_fn" in settings:
        found = re.fullmatch(
            r"<class 'torch\.nn\.modules\.activation\.(\w+)'>", str(settings.pop("activation_fn"))
        )
        if found is None or found.group(1) not in ACTIVATIONS:
            raise UntrustedZip(f"{path}: its activation_fn is not a known torch one; {TRUST_HINT}")
        activation = found.group(1)
    extractor = settings.pop("features_extractor_class", FLATTEN_EXTRACTOR)
    extractor_kwargs = settings.pop("features_extractor_kwargs", {})
    if extractor != FLATTEN_EXTRACTOR or extractor_kwargs not in ({}, None):
        raise UntrustedZip(f"{path}: a features extractor other than SB3's flatten; {TRUST_HINT}")
    unknown = sorted(set(settings) - INFERENCE_NEUTRAL)
    if unknown:
        raise UntrustedZip(
            f"{path}: policy_kwargs {unknown[0]!r} is not read as data; {TRUST_HINT}"
        )
    return tuple(net_arch), activation


def _weights(archive: zipfile.ZipFile, path: Path) -> dict:
    import torch

    body = _member(archive, "policy.pth", WEIGHTS_LIMIT, path)
    try:
        weights = torch.load(io.BytesIO(body), map_location="cpu", weights_only=True)
    except Exception as exc:  # weights_only refuses any object that is not tensors and plain data
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecordingError(f"{path}: policy.pth is not plain weights ({first})") from None
    if not isinstance(weights, dict):
        raise RecordingError(f"{path}: policy.pth is not a state dict")
    return weights


def build_q_network(spec: QNetworkSpec, weights: dict, path: Path):
    """SB3's QNetwork (flatten, then the MLP of torch_layers.create_mlp) holding `weights`,
    every q_net tensor checked against the spec first."""
    import torch
    from torch import nn

    widths = [math.prod(spec.observation_shape), *spec.net_arch, spec.n_actions]
    expected = {}
    for layer in range(len(widths) - 1):
        index = 2 * layer  # Linear, activation, Linear, ...: the Linears at even indices
        expected[f"q_net.q_net.{index}.weight"] = (widths[layer + 1], widths[layer])
        expected[f"q_net.q_net.{index}.bias"] = (widths[layer + 1],)
    present = {key for key in weights if isinstance(key, str) and key.startswith("q_net.")}
    if present != set(expected):
        unexpected, missing = sorted(present - set(expected)), sorted(set(expected) - present)
        which = f"{unexpected[0]} unexpected" if unexpected else f"{missing[0]} missing"
        raise RecordingError(
            f"{path}: policy.pth is not the MLP Q-network that net_arch "
            f"{list(spec.net_arch)} describes ({which})"
        )
    for key, shape in expected.items():
        tensor = weights[key]
        if not isinstance(tensor, torch.Tensor) or not tensor.is_floating_point():
            raise RecordingError(f"{path}: policy.pth {key} is not a float tensor")
        if tuple(tensor.shape) != shape:
            raise RecordingError(
                f"{path}: policy.pth {key} has shape {tuple(tensor.shape)}, the network {shape}"
            )
        if not bool(torch.isfinite(tensor).all()):
            raise RecordingError(f"{path}: policy.pth {key} holds non-finite weights")
    layers: list[nn.Module] = []
    for layer in range(len(widths) - 1):
        layers.append(nn.Linear(widths[layer], widths[layer + 1]))
        if layer < len(widths) - 2:
            layers.append(getattr(nn, spec.activation)())
    mlp = nn.Sequential(*layers)
    mlp.load_state_dict({key.removeprefix("q_net.q_net."): weights[key] for key in expected})
    network = nn.Sequential(nn.Flatten(), mlp)  # SB3's FlattenExtractor, then its q_net
    network.eval()
    return network
