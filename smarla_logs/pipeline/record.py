"""record: greedy episodes of an agent in a case to MCAP logs (recorders/, the record extra,
imported only when one runs); the case and agent it records, and its refusals."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..base.errors import RecordingError, SettingsError
from ..base.words import Named, Worded
from ..logformat.reader import INT64_MAX
from .inputs import Warn

MAX_SEED = INT64_MAX  # an episode's id is its seed, and a log holds int64 ids


def check_record(
    *, seed: int, episodes: int, resume: bool, overwrite: bool, start_time: str | None = None
) -> None:
    """record's refusals, before anything is recorded (the CLI's too, against its option)."""
    from ..logformat.clock import recording_start_ns

    recording_start_ns(start_time)  # a start that does not parse (or SOURCE_DATE_EPOCH's)
    if resume and overwrite:
        raise SettingsError(
            Worded(
                Named("resume", True),
                " keeps complete files, ",
                Named("overwrite", True),
                " replaces them: give one",
            ),
            setting="resume",
        )
    if seed + episodes - 1 > MAX_SEED:
        raise SettingsError(
            f"the last episode's seed {seed + episodes - 1} exceeds {MAX_SEED}, the "
            "largest episode id the logs can hold",
            setting="seed",
        )


def case(spec: str):
    """A registered case (a shipped one or a plug-in's) or package.module:CASE."""
    from recorders.cases import get_case

    return get_case(spec)


def env_case(env: str, unsafe_when: str, *, env_config: str | None = None, name: str | None = None):
    """A case for any gymnasium env id, its safety rule given (`record --env`); env_config is
    gym.make's keyword arguments as JSON."""
    from recorders.generic import generic_case, parse_env_config

    return generic_case(env, unsafe_when, parse_env_config(env_config), name=name)


def shipped_agent(case_name: str) -> Path:
    """The agent shipped with a case; a RecordingError when the case has none."""
    from recorders.agents import shipped_agent as find_shipped

    path = find_shipped(case(case_name).name)
    if path is None:
        raise RecordingError(
            Worded(f"{case_name}: no shipped agent for this case; give ", Named("agent"))
        )
    return path


def record(
    study,
    agent: str | Path,
    episodes: int,
    out: str | Path,
    *,
    seed: int = 0,
    shard_size: int = 500,
    jobs: int = 1,
    overwrite: bool = False,
    resume: bool = False,
    starts: list[dict] | None = None,
    scenes: bool = True,
    foxglove: bool = True,
    backend: str | None = None,
    address: str | None = None,
    trust_agent: bool = False,
    append: bool = False,
    on_episode: Callable[[bool], None] | None = None,
    on_note: Warn | None = None,
    on_warning: Warn | None = None,
    start_time: str | int | None = None,
) -> list[Path | str]:
    """Greedy episodes of `agent` in a case (a name or case()/env_case()) to MCAP logs under
    `out` (a folder or URL); returns the files written. See recorders.recorder.record
    (start_time: the wall-clock start the logs' times count from; foxglove=False: the scene
    without the channels for Foxglove). A folder holding another recording's logs is refused
    unless `append` (said to on_note), and seeds its logs already hold always
    (recorders.record_folder)."""
    check_record(
        seed=seed, episodes=episodes, resume=resume, overwrite=overwrite,
        start_time=start_time if isinstance(start_time, str) else None,
    )  # fmt: skip
    from recorders.agents import agent_identity
    from recorders.record_folder import Recording, check_record_folder
    from recorders.recorder import plan_shards
    from recorders.recorder import record as record_episodes

    study = case(study) if isinstance(study, str) else study
    own = [s.path.name for s in plan_shards(study, episodes, seed, out, shard_size=shard_size)]
    recording = Recording(study.name, study.safety_rule, *agent_identity(agent))
    said = check_record_folder(out, own, seed, episodes, append=append, recording=recording)
    if said is not None and on_note is not None:
        on_note(said)

    return record_episodes(
        study, agent, episodes, seed, out_dir=out, shard_size=shard_size, jobs=jobs,
        overwrite=overwrite, resume=resume, starts=starts, scenes=scenes, foxglove=foxglove,
        backend=backend, address=address, trust_agent=trust_agent, on_episode=on_episode,
        on_note=on_note, on_warning=on_warning, start_time=start_time,
    )  # fmt: skip
