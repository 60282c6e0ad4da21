"""record(): greedy runs of an agent from seeded random initial states, written as smarla logs.

Episode i of a recording with base seed S resets the env with seed S + i and gets episode id
S + i, so an episode id says how to regenerate it and recordings with disjoint seed ranges can
share a corpus. Shards (files of at most `shard_size` episodes) can run in parallel processes.
"""

from __future__ import annotations

import contextlib
import functools
import pickle
import platform
import tempfile
import uuid
from collections.abc import Callable
from dataclasses import dataclass, replace
from importlib import metadata as importlib_metadata
from pathlib import Path

from smarla_logs.base.callbacks import ignore
from smarla_logs.base.errors import OutputError, RecordingError
from smarla_logs.base.names import file_name
from smarla_logs.io.storage import filesystem, is_url, upload
from smarla_logs.logformat import LogWriter, RecordingMetadata
from smarla_logs.logformat.clock import recording_start_ns

from .agents import CallableAgent, QAgent, load_agent
from .cases import get_case
from .cases.base import CaseStudy
from .resume import complete_shard
from .rollout import EpisodeSummary, Start, checked_q, greedy_episode, reset_env, start_json


@dataclass(frozen=True)
class Shard:
    path: Path
    first_seed: int
    n_episodes: int
    starts: tuple[Start, ...] | None = None  # one per episode, when given
    with_scene: bool = True  # log the case's scene, if it has one (for viewing only)
    upload_to: str | None = None  # a URL: `path` is a local staging file, copied there after
    # The recording's wall-clock start (ns since 1970), one for every shard of a recording
    # whatever runs it: the file's times count from it, so its bytes do not depend on when or
    # where the shard ran.
    start_ns: int = 0
    # With the scene, the channels for Foxglove too (the scene as foxglove.SceneUpdate, each
    # step's values by name): about as large as the steps themselves, and for people only.
    with_foxglove: bool = True

    @property
    def logs_foxglove(self) -> bool:
        return self.with_scene and self.with_foxglove


@functools.cache
def library_versions() -> dict[str, str]:
    """Looked up once per process: importlib.metadata scans site-packages (~0.1 s)."""
    versions = {"python": platform.python_version()}
    for name in (
        "smarla-logs",
        "gymnasium",
        "stable-baselines3",
        "torch",
        "highway-env",
        "mcap",
        "protobuf",
    ):
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            pass
    return versions


def recording_metadata(case: CaseStudy, agent: QAgent, start_ns: int = 0) -> RecordingMetadata:
    return RecordingMetadata(
        case=case.name,
        env_id=case.env_id,
        env_config=case.env_config,
        agent_name=agent.name,
        agent_sha256=agent.sha256,
        action_names=case.action_names,
        state_fields=case.state_fields,
        safety_rule=case.safety_rule,
        step_seconds=case.step_seconds,
        library_versions=library_versions(),
        start_time_ns=start_ns,
    )


def check_agent_fits(case: CaseStudy, agent: QAgent, env, obs=None) -> None:
    """Before any step is written: the agent's Q-vector against the env's actions, probed on a
    real observation (a function agent says its action count only by answering): `obs`, or
    the one a reset with seed 0 gives."""
    shape = getattr(agent, "observation_shape", None)  # a network's; a function says none
    if shape is not None and tuple(shape) != tuple(env.observation_space.shape):
        raise RecordingError(
            f"agent {agent.name!r} expects observations of shape {tuple(shape)}, "
            f"{case.name} gives {env.observation_space.shape}"
        )
    try:
        q = checked_q(agent, reset_env(env, case, 0, None) if obs is None else obs, 0)
    except RecordingError:
        raise
    except Exception as exc:  # the user's function failed on a real observation
        raise RecordingError(
            f"agent {agent.name!r} failed on {case.name}'s first observation: "
            f"{type(exc).__name__}: {exc}"
        ) from None
    if agent.n_actions is None and isinstance(agent, CallableAgent):
        agent.n_actions = len(q)
    n_env = int(env.action_space.n)
    if len(q) != n_env or agent.n_actions != n_env:
        raise RecordingError(
            f"agent {agent.name!r} gives {len(q)} Q-values but {case.name}'s env has "
            f"{n_env} actions"
        )


def plan_shards(
    case: CaseStudy,
    n_episodes: int,
    seed: int,
    out_dir: Path | str,
    *,
    shard_size: int,
    starts: list[Start] | None = None,
    scenes: bool = True,
    foxglove: bool = True,
    start_ns: int = 0,
) -> list[Shard]:
    """Shards of `out_dir`, a folder or a URL (then each shard is staged in a local temporary
    folder of the process that records it, and copied up when whole), all timed from
    `start_ns`, the recording's wall-clock start."""
    shards = []
    staging = Path(tempfile.gettempdir()) / f"smarla-staging-{uuid.uuid4().hex}"
    for index, first in enumerate(range(0, n_episodes, shard_size)):
        count = min(shard_size, n_episodes - first)
        name = f"{file_name(case.name, 'the case name')}-seed{seed}-{index:03d}.mcap"
        part = tuple(starts[first : first + count]) if starts is not None else None
        if is_url(out_dir):
            where, url = staging / name, f"{str(out_dir).rstrip('/')}/{name}"
        else:
            where, url = Path(out_dir) / name, None
        shards.append(
            Shard(where, seed + first, count, part, scenes, url, start_ns, with_foxglove=foxglove)
        )
    return shards


def refuse_existing(
    out_dir: Path, paths: list[Path], overwrite: bool, *, hint: str = "--overwrite replaces"
) -> None:
    """A command never replaces a file it did not write: an output name that exists (a file,
    a folder, a link) is refused, unless `overwrite`."""
    existing = [Path(p).name for p in paths if Path(p).exists() or Path(p).is_symlink()]
    if existing and not overwrite:
        raise OutputError(f"{out_dir}: {existing[0]} already exists ({hint})")


def prepare_output(out_dir: Path | str, shards: list[Shard], overwrite: bool) -> None:
    if is_url(out_dir):
        _prepare_url_output(str(out_dir), shards, overwrite)
        return
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create output folder ({exc.strerror})") from None
    if not out_dir.is_dir():
        raise OutputError(f"{out_dir}: not a folder")
    refuse_existing(
        out_dir,
        [s.path for s in shards],
        overwrite,
        hint="--overwrite replaces, --resume keeps complete files",
    )
    probe = out_dir / ".smarla-write-test"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"{out_dir}: folder is not writable ({exc.strerror})") from None


def _prepare_url_output(url: str, shards: list[Shard], overwrite: bool) -> None:
    import pyarrow.fs as pafs

    fs, base = filesystem(url)
    try:
        fs.create_dir(base, recursive=True)
        existing = [
            s.upload_to
            for s in shards
            if fs.get_file_info(filesystem(s.upload_to)[1]).type != pafs.FileType.NotFound
        ]
    except OSError as exc:
        raise OutputError(f"{url}: cannot reach it ({exc})") from None
    if existing and not overwrite:
        raise OutputError(f"{existing[0]} already exists (use --overwrite)")


def record_episode(
    log: LogWriter,
    env,
    case: CaseStudy,
    agent: QAgent,
    *,
    seed: int,
    start: Start | None = None,
    per_step_scene: bool = False,
) -> EpisodeSummary:
    """One greedy episode into an open log (episode id = seed); per_step_scene: draw the
    case's `scene(env)` at every step (a `scene_of_states` is the writer's to draw)."""
    log.begin_episode(episode_id=seed, seed=seed, reset=start_json(start))
    for item in greedy_episode(env, case, agent, seed, with_scene=per_step_scene, start=start):
        if isinstance(item, EpisodeSummary):
            log.end_episode(item.unsafe, item.termination, item.episode_return, item.final_state)
            return item
        if item.scene is not None:
            log.write_scene(item.t, item.scene)
        log.write_step(item.t, item.state, item.action, item.q_values, reward=item.reward)
    raise AssertionError("greedy_episode ends with its summary")


def record_shard(
    case: CaseStudy,
    agent: QAgent,
    shard: Shard,
    on_episode: Callable[[EpisodeSummary], None] | None = None,
) -> Path:
    env = case.make_env()
    case = case.resolved(env)
    check_agent_fits(case, agent, env)
    per_step_scene = shard.with_scene and case.scene_per_step is not None
    of_states = case.scene_of_states if shard.with_scene else None
    static = case.static_scene() if shard.with_scene and case.static_scene is not None else None
    try:
        metadata = recording_metadata(case, agent, shard.start_ns)
        if shard.upload_to:
            shard.path.parent.mkdir(parents=True, exist_ok=True)
        with LogWriter(
            shard.path,
            metadata,
            static,
            per_step_scene,
            scene_of_states=of_states,
            foxglove=shard.logs_foxglove,
        ) as log:
            for i in range(shard.n_episodes):
                seed = shard.first_seed + i
                start = shard.starts[i] if shard.starts is not None else None
                summary = record_episode(
                    log, env, case, agent, seed=seed, start=start, per_step_scene=per_step_scene
                )
                (on_episode or ignore)(summary)
    except OSError as exc:
        raise OutputError(
            f"{shard.path}: write failed ({exc.strerror or exc}); finished "
            "episodes in it stay readable"
        ) from None
    except ValueError as exc:  # non-finite Q-values and other agent faults
        raise RecordingError(
            f"{shard.path}: {exc}; finished episodes in it stay readable"
        ) from None
    finally:
        env.close()
    if shard.upload_to:
        upload(shard.path, shard.upload_to)
        shard.path.unlink()
        with contextlib.suppress(OSError):  # the staging folder, once its last shard is up
            shard.path.parent.rmdir()
        return shard.upload_to
    return shard.path


def _rebuilt(case_ref: CaseStudy | str, agent_ref: QAgent | str) -> tuple[CaseStudy, QAgent]:
    """A worker's case and agent from what worker_refs sent; one torch thread per worker."""
    import torch

    torch.set_num_threads(1)
    case = get_case(case_ref) if isinstance(case_ref, str) else case_ref
    agent = load_agent(agent_ref) if isinstance(agent_ref, str) else agent_ref
    return case, agent


def _record_shard_task(refs: tuple, shard: Shard) -> tuple[Path | str, list[bool]]:
    """A shard as a backend task: the file, and the unsafe flags of its episodes that could
    not be told to the caller as they finished (backends.notify; on Ray, all of them, turned
    into progress when the task is done). A retried task rewrites its file from the start,
    so an attempt killed mid-way leaves no episode twice."""
    from smarla_logs.io.backends import notify

    case, agent = _rebuilt(*refs)
    untold: list[bool] = []

    def finished(summary) -> None:
        if not notify(summary.unsafe):
            untold.append(summary.unsafe)

    return record_shard(case, agent, shard, on_episode=finished), untold


def worker_refs(case: CaseStudy, agent: QAgent, agent_path: str | None):
    """What a spawned worker is sent to rebuild the case and the agent: their import paths
    (or file) where known, else the objects themselves if they pickle; else a reason why
    recording must stay in one process."""
    case_ref: CaseStudy | str = case.spec or case
    agent_ref = agent_path or getattr(agent, "spec", "") or agent
    for what, ref in (("case", case_ref), ("agent", agent_ref)):
        if isinstance(ref, str):
            continue
        if getattr(ref, "model", None) is not None:
            return None, None, f"the {what} was given loaded, not as a file: pass its path"
        try:
            pickle.dumps(ref)
        except Exception as exc:
            return (
                None,
                None,
                (
                    f"the {what} cannot be sent to worker processes ({type(exc).__name__}: {exc}); "
                    "define it at module level in an importable module"
                ),
            )
    return case_ref, agent_ref, None


def record(
    case: CaseStudy | str,
    agent: QAgent | str | Path,
    n_episodes: int,
    seed: int,
    *,
    out_dir: str | Path,
    shard_size: int = 500,
    jobs: int = 1,
    overwrite: bool = False,
    on_episode: Callable[[bool], None] | None = None,
    starts: list[Start] | None = None,
    on_warning: Callable[[str], None] | None = None,
    scenes: bool = True,
    foxglove: bool = True,
    backend: str | None = None,
    address: str | None = None,
    resume: bool = False,
    on_note: Callable[[str], None] | None = None,
    trust_agent: bool = False,
    start_time: str | int | None = None,
) -> list[Path | str]:
    """Records `n_episodes` greedy episodes; returns the files written. `agent`: a QAgent, an
    SB3 zip or `module:function`. `starts`: one start per episode (reset options and/or a
    state). scenes=False leaves the case's scene out (it costs time per step and most of a
    log's size; the monitor never reads it), and with it the channels for Foxglove;
    foxglove=False leaves those out alone (the scene kept for `smarla viz`). Parallel jobs
    need a case and agent a worker can rebuild (see worker_refs); when they cannot be,
    recording runs in one process and `on_warning` says why. backend="ray" runs the shards as
    Ray tasks (on the cluster at `address`, or a local instance of `jobs` CPUs); `out_dir` may
    be a URL. resume=True keeps the files an earlier run of this same recording left complete
    (resume.py), records the rest, and reports the kept episodes to `on_episode` too and the
    kept files to `on_note`.
    trust_agent lets stable-baselines3 unpickle a zip that cannot be read as data (workers are
    then sent the loaded network, never the file). start_time: the recording's wall-clock
    start, which its logs' times count from (ns, or text: seconds since 1970 or ISO 8601);
    None: SOURCE_DATE_EPOCH if set, else now (clock.py); a resumed run keeps its kept files'."""
    start_ns = recording_start_ns(start_time)  # before anything loads: a bad one fails fast
    case = get_case(case) if isinstance(case, str) else case
    if n_episodes < 1:
        raise RecordingError("--episodes must be at least 1")
    if starts is not None and len(starts) < n_episodes:
        raise RecordingError(f"{len(starts)} start states for {n_episodes} episodes")
    if resume and (is_url(out_dir) or starts is not None):
        raise RecordingError(
            "--resume needs a local --out folder and no --start-states (a log does not say "
            "which start an episode used, so kept files could not be checked)"
        )
    out_dir = out_dir if is_url(out_dir) else Path(out_dir)
    agent_path = str(agent) if isinstance(agent, str | Path) else None
    loaded = load_agent(agent, trust=trust_agent) if agent_path is not None else agent
    if trust_agent:
        agent_path = None
    env = case.make_env()
    try:  # fail before any file or worker exists
        resolved = case.resolved(env)
        check_agent_fits(resolved, loaded, env)
    finally:
        env.close()
    shards = plan_shards(
        case, n_episodes, seed, out_dir, shard_size=shard_size, starts=starts, scenes=scenes,
        foxglove=foxglove, start_ns=start_ns,
    )  # fmt: skip
    kept, kept_start = _complete_shards(resolved, loaded, shards) if resume else ({}, None)
    if kept_start is not None:  # the rest of a resumed recording keeps its start
        shards = [replace(shard, start_ns=kept_start) for shard in shards]
    todo = [shard for index, shard in enumerate(shards) if index not in kept]
    prepare_output(out_dir, todo, overwrite or resume)
    if kept and on_note:
        episodes = sum(len(flags) for flags in kept.values())
        on_note(f"kept {len(kept)} complete file(s) of an earlier run ({episodes} episodes)")
    if on_episode:
        for flags in kept.values():
            for unsafe in flags:
                on_episode(bool(unsafe))
    if todo:
        _record_shards(
            case,
            loaded,
            agent_path,
            todo,
            jobs=jobs,
            on_episode=on_episode,
            on_warning=on_warning,
            backend=backend,
            address=address,
        )
    return [shard.upload_to or shard.path for shard in shards]


def _complete_shards(
    case: CaseStudy, agent: QAgent, shards: list[Shard]
) -> tuple[dict, int | None]:
    """(shard index -> unsafe flags, for the shards whose files can be kept as they are; the
    start those files were timed from, None when none is kept). Kept files must share one
    start: those of another recording's start are recorded again."""
    expected = recording_metadata(case, agent)
    has_scene = case.scene_per_step is not None or case.scene_of_states is not None
    kept, start = {}, None
    for index, shard in enumerate(shards):
        found = complete_shard(shard, expected, shard.with_scene and has_scene, start)
        if found is not None:
            kept[index], start = found
    return kept, start


def _record_shards(
    case, loaded, agent_path, shards, *, jobs, on_episode, on_warning, backend, address
):
    """Records the shards here, or as tasks of a backend (local processes, Ray)."""
    from smarla_logs.io.backends import make_backend

    jobs = max(1, min(jobs, len(shards)))
    elsewhere = backend not in (None, "processes") or jobs > 1
    if elsewhere:
        case_ref, agent_ref, reason = worker_refs(case, loaded, agent_path)
        if reason is not None and backend not in (None, "processes"):
            raise RecordingError(f"cannot record on {backend}: {reason}")
        if reason is not None:
            (on_warning or ignore)(f"recording in one process: {reason}")
            elsewhere = False
    if not elsewhere:
        for shard in shards:
            record_shard(
                case,
                loaded,
                shard,
                on_episode=(lambda s: on_episode(s.unsafe)) if on_episode else None,
            )
        return

    def told_at_the_end(result) -> None:
        for unsafe in result[1]:
            on_episode(unsafe)

    runner = make_backend(backend, jobs, address)
    try:
        runner.map(
            _record_shard_task,
            shards,
            on_result=told_at_the_end if on_episode else None,
            shared=(case_ref, agent_ref),
            on_notice=on_episode,
        )
    finally:
        runner.close()
