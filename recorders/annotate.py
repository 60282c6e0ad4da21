"""Another agent's Q-values for runs already logged (`smarla annotate`): no environment needed.

Every logged observation goes through the agent in batches; the new logs keep the originals'
episodes (states, actions, rewards, labels, how each started) and scene, their metadata names the
annotating agent, and `extra["annotation"]` says where they came from (the source file's name
and sha256, the agent that recorded it, and what the source had lost: source_damage). Logged
states are flat: they are reshaped to the agent's observation space where the sizes agree. The
originals are never written to, nor is any other file: an output name that exists already is
refused unless overwrite=True. Every answer of the agent is checked (a number per action, all
finite); one that fails names the episode and step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from smarla_logs.base.callbacks import ignore
from smarla_logs.base.errors import RecordingError
from smarla_logs.corpus import expand_paths, read_columns
from smarla_logs.io.atomic import save_with
from smarla_logs.logformat import FORMAT_VERSION, LogWriter, RecordingMetadata, WholeEpisode
from smarla_logs.logformat.scene_reader import read_scenes

from .agents import CallableAgent, QAgent, file_sha256, load_agent
from .recorder import library_versions, refuse_existing
from .source_damage import SourceDamage

BATCH = 4096  # observations per forward pass of a network agent


@dataclass
class AnnotatedFile:
    """One log annotated: where from, where to, what it holds."""

    source: str
    written: Path
    episodes: int
    steps: int
    lost: int  # incomplete episodes of the source, not carried over (as any reader skips them)
    damage: SourceDamage  # what the source lost, also in the new log's provenance


def annotate(
    logs: Sequence[str | Path],
    agent: QAgent | str | Path,
    out: str | Path,
    *,
    overwrite: bool = False,
    trust_agent: bool = False,
    on_start: Callable[[int], None] | None = None,
    on_file: Callable[[AnnotatedFile], None] | None = None,
) -> list[AnnotatedFile]:
    """The logs' episodes with `agent`'s Q-values, one new log per source under `out` (same
    file names). Before any log is written: every output name is free (or overwrite), every
    log fits the agent (observation size, action count: one line naming both numbers) and
    holds finite states and rewards; on_start(files) is called then, on_file as each is
    written. trust_agent lets stable-baselines3 unpickle a zip that cannot be read as data."""
    if isinstance(agent, str | Path):
        agent = load_agent(agent, trust=trust_agent)
    files = expand_paths(logs)
    if not files:
        raise RecordingError("no .mcap logs found in the given paths")
    out = Path(out)
    sources = {Path(f).resolve() for f in files}
    targets = [out / Path(f).name for f in files]
    clash = next((t for t in targets if t.resolve() in sources), None)
    if clash is not None:
        raise RecordingError(f"{clash}: is one of the logs to annotate; give another --out")
    if len({t.name for t in targets}) != len(targets):
        raise RecordingError("two logs to annotate have the same file name; annotate them apart")
    refuse_existing(out, targets, overwrite)
    for source in files:  # every log checked against the agent before any is written
        meta, columns, _ = read_columns(Path(source))
        if len(columns.episode_id) == 0:
            raise RecordingError(f"{source}: no complete episode to annotate")
        check_fits(agent, columns.states.shape[1], meta.n_actions, str(source))
        check_finite(columns, str(source))
    out.mkdir(parents=True, exist_ok=True)
    (on_start or ignore)(len(files))
    done = []
    for source, target in zip(files, targets, strict=True):
        done.append(_annotate_file(Path(source), agent, target))
        (on_file or ignore)(done[-1])
    return done


def check_finite(columns, source: str) -> None:
    """Logged states, final states and rewards are finite: a NaN would pass into the new log
    (and a monitor) as a state like any other."""
    for name, values in (("state", columns.states), ("reward", columns.rewards)):
        bad = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1)
        if bad.any():
            episode, step = step_of(columns, int(np.argmax(bad)))
            raise RecordingError(
                f"{source}: episode {episode} step {step}: the logged {name} is not finite"
            )
    bad = ~np.isfinite(columns.final_state.reshape(len(columns.final_state), -1)).all(axis=1)
    if bad.any():
        episode = columns.episode_id[int(np.argmax(bad))]
        raise RecordingError(f"{source}: episode {episode}: the logged final state is not finite")


def step_of(columns, row: int) -> tuple[int, int]:
    """(episode id, step) of a row of the columns."""
    e = int(np.searchsorted(columns.offsets, row, side="right")) - 1
    return int(columns.episode_id[e]), row - int(columns.offsets[e])


def observation_shape(agent: QAgent, dimension: int) -> tuple[int, ...]:
    """The shape the agent takes its observations in (a function agent: the logged one)."""
    shape = getattr(agent, "observation_shape", None)
    return tuple(shape) if shape is not None else (dimension,)


def check_fits(agent: QAgent, dimension: int, n_actions: int, source: str) -> None:
    """Logged states of `dimension` numbers and `n_actions` actions against the agent."""
    shape = observation_shape(agent, dimension)
    if math.prod(shape) != dimension:
        raise RecordingError(
            f"{source}: logged states have {dimension} numbers, the agent {agent.name!r} "
            f"expects {math.prod(shape)} (observation shape {shape})"
        )
    known = getattr(agent, "n_actions", None)
    if known is not None and known != n_actions:
        raise RecordingError(
            f"{source}: the log has {n_actions} actions, the agent {agent.name!r} {known}"
        )


def agent_q_values(
    agent: QAgent,
    states: np.ndarray,
    n_actions: int,
    source: str,
    *,
    locate: Callable[[int], str] = lambda row: f"step {row}",
) -> np.ndarray:
    """(steps, actions) Q-values of every logged state, each checked: a number per action,
    finite. An agent that fails or answers otherwise stops with one line naming where
    (`locate(row)`: the episode and step). The states' size the caller has checked already
    (check_fits, once per file)."""
    observations = states.reshape(len(states), *observation_shape(agent, states.shape[1]))
    if hasattr(agent, "q_values_batch"):
        parts = []
        for i in range(0, len(observations), BATCH):
            part = _answer(
                agent,
                agent.q_values_batch,
                observations[i : i + BATCH],
                source,
                row=i,
                locate=locate,
            )
            parts.append(
                _checked(
                    part,
                    (len(observations[i : i + BATCH]), n_actions),
                    agent,
                    source,
                    where=locate(i),
                )
            )
        q = np.concatenate(parts) if parts else np.empty((0, n_actions))
    else:  # a plain `obs -> Q-values` function answers one observation at a time
        answer = agent.function if isinstance(agent, CallableAgent) else agent.q_values
        q = np.empty((len(observations), n_actions))
        for row, obs in enumerate(observations):
            raw = _answer(agent, answer, obs, source, row=row, locate=locate)
            q[row] = _checked(raw, (n_actions,), agent, source, where=locate(row))
    bad = ~np.isfinite(q).all(axis=1)
    if bad.any():
        row = int(np.argmax(bad))
        raise RecordingError(
            f"{source}: {locate(row)}: the agent {agent.name!r} gave non-finite Q-values "
            f"{q[row].tolist()}"
        )
    return q


def _answer(agent: QAgent, ask, observation, source: str, *, row: int, locate) -> object:
    try:
        return ask(observation)
    except Exception as exc:  # the user's function failed: where, and what it said
        raise RecordingError(
            f"{source}: {locate(row)}: the agent {agent.name!r} failed "
            f"({type(exc).__name__}: {exc})"
        ) from None


def _checked(raw, shape: tuple[int, ...], agent: QAgent, source: str, *, where: str) -> np.ndarray:
    """An agent's answer as float64 of `shape` (a (1, n) or (n, 1) vector is n values), or
    one line saying what it gave instead."""
    said = f"{source}: {where}: the agent {agent.name!r} gave"
    try:
        values = np.asarray(raw)
    except (ValueError, TypeError) as exc:  # ragged lists
        raise RecordingError(f"{said} no array of numbers ({exc})") from None
    if values.dtype.kind not in "iuf":
        raise RecordingError(f"{said} {values.dtype} values, not numbers")
    if values.size != math.prod(shape):
        raise RecordingError(
            f"{source}: {where}: the log has {shape[-1]} actions, the agent {agent.name!r} "
            f"gives {values.size // max(1, math.prod(shape[:-1]))} Q-values (shape {values.shape})"
        )
    return values.astype(np.float64).reshape(shape)


def annotated_metadata(
    meta: RecordingMetadata, agent: QAgent, source: Path, damage: SourceDamage
) -> RecordingMetadata:
    provenance = {
        "source_file": source.name,
        "source_sha256": file_sha256(source),
        "source_format": meta.format_version,
        "source_agent": meta.agent_name,
        "source_agent_sha256": meta.agent_sha256,
        **damage.provenance(),
    }
    return replace(
        meta,
        agent_name=agent.name,
        agent_sha256=agent.sha256,
        format_version=FORMAT_VERSION,
        library_versions=library_versions(),
        extra={**meta.extra, "annotation": provenance},
    )


def _annotate_file(source: Path, agent: QAgent, target: Path) -> AnnotatedFile:
    meta, columns, report = read_columns(source)  # the check above cached it
    q = agent_q_values(
        agent,
        columns.states,
        meta.n_actions,
        str(source),
        locate=lambda row: "episode {} step {}".format(*step_of(columns, row)),
    )
    scenes = read_scenes(source)
    damage = SourceDamage.of([report])
    new_meta = annotated_metadata(meta, agent, source, damage)

    def write(path: Path) -> None:
        with LogWriter(
            path, new_meta, scenes.static, with_scene=bool(scenes.frames), foxglove=True
        ) as writer:
            for e, episode_id in enumerate(columns.episode_id.tolist()):
                steps = slice(columns.offsets[e], columns.offsets[e + 1])
                writer.write_episode(
                    WholeEpisode(
                        episode_id,
                        int(columns.seed[e]),
                        str(columns.reset[e]),
                        columns.states[steps],
                        columns.actions[steps],
                        q[steps],
                        columns.rewards[steps],
                        bool(columns.unsafe[e]),
                        str(columns.termination[e]),
                        float(columns.episode_return[e]),
                        columns.final_state[e],
                        frames=scenes.frames.get(episode_id, []),
                    )
                )

    save_with(target, write)
    return AnnotatedFile(
        str(source), target, len(columns.episode_id), len(q), len(report.lost), damage
    )
