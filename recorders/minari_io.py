"""Minari datasets both ways: our logs to a dataset offline-RL libraries load, and a dataset (ours
or anyone's, recorded with `minari.DataCollector`) to our logs, local datasets only
(`MINARI_DATASETS_PATH`, else ~/.minari/datasets).

Export: per episode the observations (its steps' states and its final state), the actions, the
rewards, the terminations and truncations (truncated where the log says the time limit ended it,
terminated otherwise), and in the infos (one entry per observation) `smarla_q_values` (the
logged agent's Q-values; NaN at the final observation, which no action followed) and
`smarla_unsafe` (true at the final observation of an unsafe episode). The dataset's metadata
keeps what the logs said of the recording (`smarla_recording`: case, names, agent, each
episode's id, termination reason and start), so a round trip gives back the same episodes.

Import: Q-values from an agent over every observation (batched, annotate.agent_q_values), or
from the infos where an export put them; the safety rule of `smarla record --unsafe-when`
applied to the logged steps (an episode ends at its first unsafe step, as a recording does).

Both doors check what comes in (minari_read for a dataset: ids, arrays, infos, metadata; the
logs' states, Q-values and rewards finite for an export), never replace a file or dataset they
did not make (import: unless overwrite=True), and an export of damaged logs keeps their loss
in the dataset's metadata (`smarla_recording["source_damage"]`, source_damage.py).
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smarla_logs.base.errors import RecordingError
from smarla_logs.corpus import load_corpus
from smarla_logs.io.atomic import save_with
from smarla_logs.io.staged_outputs import locked
from smarla_logs.logformat import LogWriter, RecordingMetadata, WholeEpisode
from smarla_logs.logformat.clock import recording_start_ns

from .agents import QAgent, load_agent
from .annotate import agent_q_values, check_fits
from .generic import UnsafeWhen, case_name
from .minari_read import RECORDING_KEY, RawEpisode, check_id, read_episodes, read_recording
from .minari_staging import isolated, staged
from .recorder import library_versions, refuse_existing
from .source_damage import SourceDamage

Q_KEY, UNSAFE_KEY = "smarla_q_values", "smarla_unsafe"
TIME_LIMIT = "time_limit"  # the termination reason of a truncated episode
EPISODES_PER_FILE = 500
EPISODE_BYTES = 24 << 10  # HDF5's groups and attributes per episode (21 KB measured, 300 short)


def _minari():
    try:
        import minari
    except ImportError as exc:
        raise RecordingError(
            f"Minari datasets need the minari extra ({exc.name} is not installed): "
            'pip install -e ".[minari]"'
        ) from None
    return minari


def _dataset_folder(dataset_id: str) -> Path:
    """Where Minari keeps a local dataset (MINARI_DATASETS_PATH, else ~/.minari/datasets)."""
    from minari.storage import get_dataset_path

    return Path(get_dataset_path(dataset_id))


# -- export -----------------------------------------------------------------------------------
@dataclass
class Exported:
    dataset: object  # the MinariDataset, loaded back
    damage: SourceDamage  # what the logs had lost (also in the dataset's metadata)


def export_minari(
    logs: Sequence[str | Path], dataset_id: str, *, description: str = "", overwrite: bool = False
) -> Exported:
    """A Minari dataset `dataset_id` of the logs' complete episodes, and what damaged logs
    had lost. Logs holding a non-finite state, Q-value or reward are refused (a dataset
    user's offline RL would take them as values). A dataset of that id is refused unless
    overwrite: then the new one takes its place whole once it is written."""
    import gymnasium as gym

    minari = _minari()
    from minari.data_collector.episode_buffer import EpisodeBuffer

    check_id(dataset_id)
    _check_absent(dataset_id, overwrite)
    corpus = load_corpus(list(logs))
    if len({(m.case, m.agent_sha256) for m in corpus.metadata}) > 1:
        raise RecordingError("the logs hold more than one case or agent: export them apart")
    meta = corpus.metadata[0]
    if corpus.n_episodes == 0:
        raise RecordingError("the logs hold no complete episode: nothing to export")
    check_finite_corpus(corpus)
    damage = SourceDamage.of(corpus.reports)
    buffers = []
    for e in range(corpus.n_episodes):
        part = corpus.episode_slice(e)
        n = part.stop - part.start
        observations = np.vstack([corpus.states[part], corpus.final_state[e][None]])
        q = np.vstack([corpus.q_values[part], np.full((1, corpus.n_actions), np.nan)])
        unsafe = np.zeros(n + 1, dtype=bool)
        unsafe[-1] = bool(corpus.unsafe[e])
        truncated = str(corpus.termination[e]) == TIME_LIMIT
        ends = np.zeros(n, dtype=bool)
        ends[-1] = True
        buffers.append(
            EpisodeBuffer(
                id=e,
                seed=int(corpus.seed[e]),
                observations=observations,
                actions=corpus.actions[part].astype(np.int64),
                rewards=list(corpus.rewards[part]),
                terminations=list(ends & (not truncated)),
                truncations=list(ends & truncated),
                infos={Q_KEY: q, UNSAFE_KEY: unsafe},
            )
        )
    dimension = corpus.states.shape[1]
    folder = _dataset_folder(dataset_id)
    recording = {
        "case": meta.case,
        "env_id": meta.env_id,
        "env_config": meta.env_config,
        "agent_name": meta.agent_name,
        "agent_sha256": meta.agent_sha256,
        "action_names": list(meta.action_names),
        "state_fields": list(meta.state_fields),
        "safety_rule": meta.safety_rule,
        "step_seconds": meta.step_seconds,
        "episode_id": corpus.episode_id.tolist(),
        "termination": corpus.termination.tolist(),
        "reset": corpus.reset.tolist(),
        "episode_return": corpus.episode_return.tolist(),
        "source_damage": damage.provenance(),
    }
    needed = sum(b.observations.nbytes + b.infos[Q_KEY].nbytes for b in buffers) * 2
    needed += EPISODE_BYTES * len(buffers)

    # Built under a staging root and moved into place whole (minari_staging.py).
    def write() -> None:
        with warnings.catch_warnings():
            # Minari's advice to dataset authors (an email, an eval env): not ours to give.
            warnings.simplefilter("ignore", UserWarning)
            dataset = minari.create_dataset_from_buffers(
                dataset_id,
                buffers,
                observation_space=gym.spaces.Box(-np.inf, np.inf, (dimension,), np.float64),
                action_space=gym.spaces.Discrete(corpus.n_actions),
                algorithm_name=f"smarla-logs recording of {meta.agent_name}",
                description=description or f"{meta.case}: {meta.safety_rule}",
            )
        dataset.storage.update_metadata({RECORDING_KEY: json.dumps(recording)})

    # Built in a child under a staging root, moved into place whole (minari_staging.py).
    with locked(folder, "--dataset-id"):
        _check_absent(dataset_id, overwrite)
        with staged(dataset_id, folder, needed, overwrite=overwrite):
            isolated(write, folder, dataset_id)
    return Exported(minari.load_dataset(dataset_id), damage)


def _check_absent(dataset_id: str, overwrite: bool) -> None:
    if not overwrite and _dataset_folder(dataset_id).exists():
        raise RecordingError(
            f"{dataset_id}: a local Minari dataset of that id exists already; give --overwrite "
            "to replace it, or another --dataset-id"
        )


def check_finite_corpus(corpus) -> None:
    """Every state, final state, Q-value and reward finite, or one line naming the first
    episode and step that is not."""
    for name, values in (
        ("state", corpus.states),
        ("Q-value", corpus.q_values),
        ("reward", corpus.rewards),
    ):
        bad = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1)
        if bad.any():
            row = int(np.argmax(bad))
            e = int(np.searchsorted(corpus.offsets, row, side="right")) - 1
            raise RecordingError(
                f"{corpus.files[corpus.file_index[e]]}: episode {int(corpus.episode_id[e])} "
                f"step {row - int(corpus.offsets[e])}: the logged {name} is not finite; a Minari "
                "dataset takes no NaN or infinite values"
            )
    bad = ~np.isfinite(corpus.final_state.reshape(len(corpus.final_state), -1)).all(axis=1)
    if bad.any():
        e = int(np.argmax(bad))
        raise RecordingError(
            f"{corpus.files[corpus.file_index[e]]}: episode {int(corpus.episode_id[e])}: the "
            "logged final state is not finite"
        )


# -- import -----------------------------------------------------------------------------------
@dataclass
class Imported:
    files: list[Path]
    episodes: int
    unsafe: int
    q_from: str  # "agent NAME" or "the dataset's infos"


def import_minari(
    dataset_id: str,
    out: str | Path,
    *,
    unsafe_when: str | None = None,
    agent: QAgent | str | Path | None = None,
    overwrite: bool = False,
    trust_agent: bool = False,
) -> Imported:
    """Our logs (files of EPISODES_PER_FILE episodes under `out`) from a local Minari dataset,
    every episode checked first (minari_read); a log name that exists under `out` is refused
    unless overwrite."""
    minari = _minari()
    check_id(dataset_id)
    if not (_dataset_folder(dataset_id) / "data" / "metadata.json").is_file():
        raise RecordingError(
            f"{dataset_id}: no such local Minari dataset (MINARI_DATASETS_PATH or "
            "~/.minari/datasets; this tool does not download)"
        )
    try:
        dataset = minari.load_dataset(dataset_id)
    except Exception as exc:  # Minari raises many kinds for a damaged dataset
        raise RecordingError(f"{dataset_id}: cannot load the dataset ({exc})") from None
    n_actions = _discrete_actions(dataset, dataset_id)
    episodes = read_episodes(dataset, dataset_id, n_actions)
    recording = read_recording(dataset, dataset_id, episodes, n_actions)
    if isinstance(agent, str | Path):
        agent = load_agent(agent, trust=trust_agent)
    rule = UnsafeWhen(unsafe_when) if unsafe_when is not None else None
    if rule is None and not all(UNSAFE_KEY in ep.infos for ep in episodes):
        raise RecordingError(
            f"{dataset_id}: its infos carry no safety label ({UNSAFE_KEY}); say which steps are "
            "unsafe with --unsafe-when terminated|info:KEY|module:function"
        )
    if rule is not None and rule.rule.startswith("info:"):
        key, held = rule.rule[5:], sorted({k for ep in episodes for k in ep.infos})
        if key not in held:
            raise RecordingError(
                f"{dataset_id}: --unsafe-when {rule.rule}: no episode's infos hold {key!r} "
                f"(they hold: {', '.join(held) or 'nothing'})"
            )
    if agent is None and not all(Q_KEY in ep.infos for ep in episodes):
        raise RecordingError(
            f"{dataset_id}: no Q-values in its infos, and a monitor needs an agent's Q-values: "
            "give the agent with --agent ZIP|module:function"
        )
    taken = [
        _episode(
            dataset_id, i, ep, rule=rule, agent=agent, n_actions=n_actions, recording=recording
        )
        for i, ep in enumerate(episodes)
    ]
    meta = _metadata(
        dataset, dataset_id, taken, agent, recording=recording, unsafe_when=unsafe_when
    )
    out = Path(out)
    paths = [
        out / f"{meta.case}-{start // EPISODES_PER_FILE:03d}.mcap"
        for start in range(0, len(taken), EPISODES_PER_FILE)
    ]
    refuse_existing(out, paths, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    for number, path in enumerate(paths):
        part = taken[number * EPISODES_PER_FILE : (number + 1) * EPISODES_PER_FILE]
        save_with(path, lambda temporary, part=part: _write(temporary, meta, part))
    q_from = f"agent {agent.name}" if agent is not None else "the dataset's infos"
    return Imported(paths, len(taken), sum(e.unsafe for e in taken), q_from)


def _discrete_actions(dataset, dataset_id: str) -> int:
    import gymnasium as gym

    space = dataset.action_space
    if not isinstance(space, gym.spaces.Discrete) or int(space.start) != 0:
        raise RecordingError(
            f"{dataset_id}: actions of space {space}; a Q-learning agent's are Discrete from 0"
        )
    return int(space.n)


def _episode(
    dataset_id, index, ep: RawEpisode, *, rule, agent, n_actions, recording
) -> WholeEpisode:
    where = f"{dataset_id} episode {ep.index}"
    observations = ep.observations
    flat = observations.reshape(len(observations), -1)
    n = ep.steps
    length, unsafe, termination = n, False, ""
    if rule is None and not _label_fits(ep.infos[UNSAFE_KEY], n):
        raise RecordingError(f"{where}: its {UNSAFE_KEY} infos are not one flag per observation")
    for t in range(n):
        terminated, truncated = bool(ep.terminations[t]), bool(ep.truncations[t])
        if rule is None:
            unsafe_now = bool(ep.infos[UNSAFE_KEY][t + 1])
            done = unsafe_now or terminated or truncated
            why = "unsafe" if unsafe_now else "terminated" if terminated else TIME_LIMIT
        else:
            info = {key: value[t + 1] for key, value in ep.infos.items() if len(value) > t + 1}
            outcome = _ruled(
                rule, observations[t + 1], terminated, truncated, info=info, t=t, where=where
            )
            done, unsafe_now, why = outcome.done, outcome.unsafe, outcome.termination
        if done or t == n - 1:
            length, unsafe, termination = t + 1, unsafe_now, why or TIME_LIMIT
            break
    episode_return = float(np.sum(ep.rewards[:length]))
    if recording is not None and rule is None:  # an export of ours: the log's own words
        termination = recording["termination"][index]
        episode_return = float(recording["episode_return"][index])
    states = flat[:length]
    if agent is not None:
        check_fits(agent, states.shape[1], n_actions, where)
        q = agent_q_values(agent, states, n_actions, where, locate=lambda row: f"step {row}")
    else:
        q = _logged_q_values(ep.infos[Q_KEY], length, n_actions, where)
    episode_id = recording["episode_id"][index] if recording is not None else ep.index
    reset = recording["reset"][index] if recording is not None else ""
    return WholeEpisode(
        int(episode_id),
        ep.seed if ep.seed is not None else ep.index,
        reset,
        states,
        ep.actions[:length],
        q,
        ep.rewards[:length],
        bool(unsafe),
        termination,
        episode_return,
        flat[length],
    )


def _label_fits(labels: np.ndarray, n: int) -> bool:
    return labels.shape == (n + 1,) and labels.dtype.kind in "biu"


def _ruled(rule, obs, terminated, truncated, *, info, t, where):
    """The --unsafe-when rule on one logged step; a user's function that fails is one line."""
    try:
        return rule(None, obs, terminated, truncated, info, t)
    except Exception as exc:
        raise RecordingError(
            f"{where} step {t}: --unsafe-when {rule.rule} failed ({type(exc).__name__}: {exc})"
        ) from None


def _logged_q_values(values: np.ndarray, length: int, n_actions: int, where: str) -> np.ndarray:
    """The Q-values an export put in the infos: n_actions finite numbers per observation."""
    if (
        values.dtype.kind not in "iuf"
        or values.ndim != 2
        or values.shape[1] != n_actions
        or len(values) < length
        or not np.isfinite(values[:length]).all()
    ):
        raise RecordingError(f"{where}: its {Q_KEY} infos are not {n_actions} finite values")
    return values[:length].astype(np.float64)


def _metadata(dataset, dataset_id, episodes, agent, *, recording, unsafe_when) -> RecordingMetadata:
    n_actions = int(dataset.action_space.n)
    dimension = episodes[0].states.shape[1] if episodes else 0
    try:
        spec = dataset.spec.env_spec
    except Exception:  # a damaged or foreign env spec: the env id is only informative here
        spec = None
    provenance = {"minari_dataset": dataset_id, "unsafe_when": unsafe_when or UNSAFE_KEY}
    if recording is not None:
        base = dict(recording)
        if "source_damage" in recording:  # what the logs it was exported from had lost
            provenance["source_damage"] = recording["source_damage"]
    else:
        base = {
            "case": case_name(dataset_id.split("/")[-1].rsplit("-v", 1)[0]),
            "env_id": spec.id if spec is not None else "",
            "env_config": {},
            "agent_name": "",
            "agent_sha256": "",
            "action_names": [f"action_{i}" for i in range(n_actions)],
            "state_fields": [f"s{i}" for i in range(dimension)],
            "safety_rule": f"unsafe when {unsafe_when}",
            "step_seconds": 1.0,
        }
    if agent is not None:
        base["agent_name"], base["agent_sha256"] = agent.name, agent.sha256
        if recording is not None:
            provenance["source_agent"] = recording["agent_name"]
    if len(base["state_fields"]) != dimension:  # observations of another shape than logged
        base["state_fields"] = [f"s{i}" for i in range(dimension)]
    return RecordingMetadata(
        case=base["case"],
        env_id=base["env_id"],
        env_config=base["env_config"],
        agent_name=base["agent_name"],
        agent_sha256=base["agent_sha256"],
        action_names=tuple(base["action_names"]),
        state_fields=tuple(base["state_fields"]),
        safety_rule=base["safety_rule"] or f"unsafe when {unsafe_when}",
        step_seconds=float(base["step_seconds"]),
        library_versions=library_versions(),
        extra={"import": provenance},
        # The exported log's start where the dataset kept its metadata, else the import's.
        start_time_ns=_start_of(base),
    )


def _start_of(base: dict) -> int:
    """The exported log's start where the dataset kept its metadata (a whole number in range,
    as text or a number: it is untrusted input), else the import's own (clock.py)."""
    value = str(base.get("start_time_ns", ""))
    if value.isdigit() and int(value) < 2**63:
        return int(value)
    return recording_start_ns()


def _write(path: Path, meta: RecordingMetadata, episodes: list[WholeEpisode]) -> None:
    with LogWriter(path, meta, foxglove=True) as writer:
        for episode in episodes:
            writer.write_episode(episode)
