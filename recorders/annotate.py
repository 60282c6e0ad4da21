"""Another agent's Q-values for runs already logged (`smarla annotate`): no environment needed.

Every logged observation goes through the agent in batches; the new logs keep the originals'
episodes (states, actions, rewards, labels, how each started) and scene, their metadata names the
annotating agent, and `extra["annotation"]` says where they came from (the source file's name
and sha256, the agent that recorded it). Logged states are flat: they are reshaped to the
agent's observation space where the sizes agree. The originals are never written to.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from smarla_logs.atomic import save_with
from smarla_logs.callbacks import ignore
from smarla_logs.corpus import expand_paths, read_columns
from smarla_logs.errors import RecordingError
from smarla_logs.logformat import FORMAT_VERSION, LogWriter, RecordingMetadata, WholeEpisode
from smarla_logs.logformat.scene_reader import read_scenes

from .agents import QAgent, file_sha256, load_agent
from .recorder import library_versions

BATCH = 4096  # observations per forward pass of a network agent


@dataclass
class AnnotatedFile:
    """One log annotated: where from, where to, what it holds."""

    source: str
    written: Path
    episodes: int
    steps: int
    lost: int  # incomplete episodes of the source, not carried over (as any reader skips them)


def annotate(
    logs: Sequence[str | Path],
    agent: QAgent | str | Path,
    out: str | Path,
    *,
    on_start: Callable[[int], None] | None = None,
    on_file: Callable[[AnnotatedFile], None] | None = None,
) -> list[AnnotatedFile]:
    """The logs' episodes with `agent`'s Q-values, one new log per source under `out` (same
    file names). An agent whose observation size or action count does not fit a log stops
    with one line naming both numbers before any log is written; on_start(files) is called
    once every log fits, on_file as each is written."""
    agent = load_agent(agent) if isinstance(agent, str | Path) else agent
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
    for source in files:  # every log checked against the agent before any is written
        meta, columns, _ = read_columns(Path(source))
        check_fits(agent, columns.states.shape[1], meta.n_actions, str(source))
    out.mkdir(parents=True, exist_ok=True)
    (on_start or ignore)(len(files))
    done = []
    for source, target in zip(files, targets, strict=True):
        done.append(_annotate_file(Path(source), agent, target))
        (on_file or ignore)(done[-1])
    return done


def observation_shape(agent: QAgent, dimension: int) -> tuple[int, ...]:
    """The shape the agent takes its observations in (a function agent: the logged one)."""
    model = getattr(agent, "model", None)
    return tuple(model.observation_space.shape) if model is not None else (dimension,)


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


def agent_q_values(agent: QAgent, states: np.ndarray, n_actions: int, source: str) -> np.ndarray:
    """(steps, actions) Q-values of every logged state, checked against the log's actions;
    the states' size the caller has checked already (check_fits, once per file)."""
    observations = states.reshape(len(states), *observation_shape(agent, states.shape[1]))
    if hasattr(agent, "q_values_batch"):
        parts = [
            agent.q_values_batch(observations[i : i + BATCH])
            for i in range(0, len(observations), BATCH)
        ]
        q = np.concatenate(parts) if parts else np.empty((0, n_actions))
    else:  # a plain `obs -> Q-values` function answers one observation at a time
        q = np.array([agent.q_values(obs) for obs in observations], dtype=np.float64)
    q = q.reshape(len(states), -1)
    if q.shape[1] != n_actions:
        raise RecordingError(
            f"{source}: the log has {n_actions} actions, the agent {agent.name!r} gives "
            f"{q.shape[1]} Q-values"
        )
    if not np.isfinite(q).all():
        raise RecordingError(f"{source}: the agent {agent.name!r} gave non-finite Q-values")
    return q


def annotated_metadata(meta: RecordingMetadata, agent: QAgent, source: Path) -> RecordingMetadata:
    provenance = {
        "source_file": source.name,
        "source_sha256": file_sha256(source),
        "source_format": meta.format_version,
        "source_agent": meta.agent_name,
        "source_agent_sha256": meta.agent_sha256,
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
    q = agent_q_values(agent, columns.states, meta.n_actions, str(source))
    scenes = read_scenes(source)
    new_meta = annotated_metadata(meta, agent, source)

    def write(path: Path) -> None:
        with LogWriter(path, new_meta, scenes.static, with_scene=bool(scenes.frames)) as writer:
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
    return AnnotatedFile(str(source), target, len(columns.episode_id), len(q), len(report.lost))
