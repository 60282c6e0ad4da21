"""A local Minari dataset read as untrusted input (`smarla import minari`): every episode as plain
arrays, each checked before use, and the `smarla_recording` metadata an export of ours leaves,
checked field by field. Anything that does not hold is one line naming the dataset, and the
episode where there is one; Minari's own errors on a damaged file (h5py, its asserts, missing
groups) become such a line too: reading the file is reading untrusted data."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from smarla_logs.base import bounded_json
from smarla_logs.base.errors import RecordingError
from smarla_logs.base.names import is_file_name

ID_FORM = "[NAMESPACE/]NAME-vN: letters, digits, - and _, a namespace of 2 or more, N a number"
RECORDING_KEY = "smarla_recording"
MAX_ID = 2**63 - 1  # episode ids and seeds are int64 in the log


def check_id(dataset_id: str) -> None:
    """Minari's own id rule, and a version it can parse (its parser raises TypeError where
    the version is missing or not a number), checked before anything is made."""
    from minari.dataset.minari_dataset import parse_dataset_id

    try:
        _, _, version = parse_dataset_id(dataset_id)
    except (ValueError, TypeError):
        version = None
    if version is None:
        raise RecordingError(f"{dataset_id!r}: not a Minari dataset id ({ID_FORM})")


@dataclass
class RawEpisode:
    """One dataset episode, checked: n steps, n + 1 observations."""

    index: int
    seed: int | None
    observations: np.ndarray  # (n + 1, ...) float64, finite
    actions: np.ndarray  # (n,) int64 in [0, n_actions)
    rewards: np.ndarray  # (n,) float64, finite
    terminations: np.ndarray  # (n,) bool
    truncations: np.ndarray  # (n,) bool
    infos: dict[str, np.ndarray]  # only the keys held as arrays

    @property
    def steps(self) -> int:
        return len(self.actions)


def read_episodes(dataset, dataset_id: str, n_actions: int) -> list[RawEpisode]:
    """Every episode the dataset's metadata counts, read one at a time and checked."""
    try:
        total = int(dataset.total_episodes)
        indices = [int(i) for i in dataset.episode_indices]
    except Exception as exc:  # Minari's reading of a damaged metadata file
        raise _unreadable(dataset_id, "its episode count", exc) from None
    if total < 1 or not indices:
        raise RecordingError(f"{dataset_id}: the dataset holds no episodes: nothing to import")
    episodes = []
    contents = iter(dataset.storage.get_episodes(indices))  # one open file for all
    metadata = iter(dataset.storage.get_episode_metadata(indices))
    for position, index in enumerate(indices):
        where = f"{dataset_id} episode {index}"
        try:
            data, meta = next(contents), next(metadata)
        except Exception as exc:  # a group missing, a zeroed span, an assert of Minari's
            raise _unreadable(
                dataset_id, f"episode {index} ({position + 1} of the {total} it counts)", exc
            ) from None
        episodes.append(_checked_episode(where, index, data, meta, n_actions=n_actions))
    return episodes


def _unreadable(dataset_id: str, what: str, exc: Exception) -> RecordingError:
    said = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return RecordingError(
        f"{dataset_id}: cannot read {what}: the dataset is damaged "
        f"({type(exc).__name__}{': ' + said if said else ''})"
    )


def _checked_episode(where: str, index: int, data: dict, meta: dict, *, n_actions: int):
    observations = _numbers(data.get("observations"), where, "observations")
    actions = np.asarray(data.get("actions"))
    n = actions.shape[0] if actions.ndim == 1 else -1
    if n < 1:
        raise RecordingError(f"{where}: no steps (actions of shape {actions.shape})")
    if actions.dtype.kind not in "iu" or actions.min() < 0 or actions.max() >= n_actions:
        raise RecordingError(f"{where}: actions are not whole numbers in 0..{n_actions - 1}")
    if observations.ndim < 2 or len(observations) != n + 1:
        raise RecordingError(
            f"{where}: {len(observations)} observations for {n} steps (one per step plus the "
            "final one)"
        )
    rewards = _numbers(data.get("rewards"), where, "rewards")
    ends = [np.asarray(data.get(key)) for key in ("terminations", "truncations")]
    for name, values in (("rewards", rewards), ("terminations", ends[0]), ("truncations", ends[1])):
        if values.shape != (n,):
            raise RecordingError(f"{where}: {name} of shape {values.shape} for {n} steps")
    if any(values.dtype.kind not in "biu" for values in ends):
        raise RecordingError(f"{where}: terminations or truncations are not booleans")
    infos = data.get("infos")
    if infos is None:  # Minari allows an episode without infos
        infos = {}
    if not isinstance(infos, dict):
        raise RecordingError(f"{where}: its infos are not a mapping")
    arrays = {str(k): np.asarray(v) for k, v in infos.items() if isinstance(v, np.ndarray)}
    seed = meta.get("seed") if isinstance(meta, dict) else None
    if seed is not None and not (isinstance(seed, int | np.integer) and 0 <= seed <= MAX_ID):
        raise RecordingError(f"{where}: its seed {seed!r} is not a whole number in 0..2^63-1")
    return RawEpisode(
        index,
        None if seed is None else int(seed),
        observations,
        actions.astype(np.int64),
        rewards,
        ends[0].astype(bool),
        ends[1].astype(bool),
        arrays,
    )


def _numbers(values, where: str, name: str) -> np.ndarray:
    """Finite float64: a NaN or infinite observation or reward would pass into the logs (and a
    monitor) as a value like any other."""
    if not isinstance(values, np.ndarray) or values.dtype.kind not in "biuf":
        raise RecordingError(f"{where}: {name} are not an array of numbers (a Box space's)")
    values = values.astype(np.float64)
    if not np.isfinite(values).all():
        step = int(np.argmax(~np.isfinite(values.reshape(len(values), -1)).all(axis=1)))
        raise RecordingError(f"{where}: {name} at step {step} are not finite")
    return values


def read_recording(
    dataset, dataset_id: str, episodes: list[RawEpisode], n_actions: int
) -> dict | None:
    """The `smarla_recording` metadata an export of ours left, every field checked against
    the episodes; None where there is none (a dataset recorded by anyone else)."""
    try:
        text = dataset.storage.metadata.get(RECORDING_KEY)
    except Exception as exc:
        raise _unreadable(dataset_id, "its metadata", exc) from None
    if text is None:
        return None
    damaged = f"{dataset_id}: its {RECORDING_KEY} metadata is damaged"
    try:
        recording = bounded_json.loads(text) if isinstance(text, str) else None
    except ValueError:
        raise RecordingError(f"{damaged} (not JSON)") from None
    if not isinstance(recording, dict):
        raise RecordingError(f"{damaged} (not a JSON object)")
    for key, kind in RECORDING_FIELDS.items():
        if not _is(recording.get(key), kind):
            raise RecordingError(f"{damaged} ({key!r} missing or not {kind})")
    if not is_file_name(recording["case"]):
        raise RecordingError(f"{damaged} (case {recording['case'][:40]!r} is not a file name)")
    damage = recording.get("source_damage")
    if damage is not None and not _source_damage(damage):
        raise RecordingError(f"{damaged} ('source_damage' is not what an export writes)")
    n = len(episodes)
    for key in PER_EPISODE:
        if len(recording[key]) != n:
            raise RecordingError(
                f"{damaged} ({key!r} lists {len(recording[key])} episodes, the dataset {n})"
            )
    ids = recording["episode_id"]
    if len(set(ids)) != n or any(not 0 <= i <= MAX_ID for i in ids):
        raise RecordingError(f"{damaged} (episode ids repeat or are out of 0..2^63-1)")
    if not all(math.isfinite(value) for value in recording["episode_return"]):
        raise RecordingError(f"{damaged} (an episode return is not finite)")
    dimension = math.prod(episodes[0].observations.shape[1:])
    if not (math.isfinite(recording["step_seconds"]) and recording["step_seconds"] > 0):
        raise RecordingError(f"{damaged} (step_seconds is not a positive number)")
    if len(recording["action_names"]) != n_actions:
        raise RecordingError(f"{damaged} (action_names do not match the {n_actions} actions)")
    if len(recording["state_fields"]) not in (0, dimension):
        raise RecordingError(f"{damaged} (state_fields do not match the observations)")
    return recording


def _source_damage(damage) -> bool:
    """source_damage.SourceDamage.provenance()'s shape: flags, counts and a list of ids."""
    return (
        isinstance(damage, dict)
        and all(
            isinstance(value, bool | int)
            or (isinstance(value, list) and all(_is_int(v) for v in value))
            for value in damage.values()
        )
        and len(damage) <= 10
    )


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


# Field -> what it must be. "ints"/"strs"/"floats": a list of those.
RECORDING_FIELDS = {
    "case": "str",
    "env_id": "str",
    "env_config": "dict",
    "agent_name": "str",
    "agent_sha256": "str",
    "action_names": "strs",
    "state_fields": "strs",
    "safety_rule": "str",
    "step_seconds": "float",
    "episode_id": "ints",
    "termination": "strs",
    "reset": "strs",
    "episode_return": "floats",
}
PER_EPISODE = ("episode_id", "termination", "reset", "episode_return")


def _is(value, kind: str) -> bool:
    def integer(v) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)

    def number(v) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool)

    checks = {
        "str": lambda: isinstance(value, str),
        "dict": lambda: isinstance(value, dict),
        "float": lambda: number(value),
        "strs": lambda: isinstance(value, list) and all(isinstance(v, str) for v in value),
        "ints": lambda: isinstance(value, list) and all(integer(v) for v in value),
        "floats": lambda: isinstance(value, list) and all(number(v) for v in value),
    }
    return checks[kind]()
