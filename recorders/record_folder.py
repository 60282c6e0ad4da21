"""What `smarla record --out FOLDER` may add to: a folder that already holds another
recording's logs is refused unless `--append` says to add to them, and episodes whose seeds
the logs there already hold are refused always (episode ids are seeds: the same seed is the
same episode, recorded twice, e.g. test logs that re-record the training episodes).

Appended logs are one corpus with the logs there, so a log of another case, safety rule or
agent is refused too (the verbs that fit or judge would refuse the folder; a recording must not
make one they refuse).

This recording's own file names are left to the recorder (--overwrite replaces them, --resume
keeps the complete ones); a URL --out is not listed here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from smarla_logs.base.errors import CorpusError, RecordingError
from smarla_logs.io.storage import is_url

APPEND_OPTION = "--append"


def logs_there(out_dir: Path, own: set[str]) -> list[Path]:
    """The .mcap files of `out_dir` that are not this recording's own names (`own`)."""
    if not out_dir.is_dir():
        return []
    return sorted(path for path in out_dir.glob("*.mcap") if path.name not in own)


@dataclass(frozen=True)
class Recording:
    """What this recording's logs will say they are (their metadata's case, safety rule and
    agent); agent_sha256 "" where it is not known before the agent loads."""

    case: str
    safety_rule: str
    agent_name: str = ""
    agent_sha256: str = ""


def episode_ids(path: Path) -> list[int]:
    """The complete episodes' ids of a log (read through the column cache)."""
    return [int(i) for i in _read(path)[1].episode_id]


def _read(path: Path):
    from smarla_logs.corpus import read_columns

    return read_columns(path)


def check_same_recording(path: Path, recording: Recording) -> None:
    """Refuses (a RecordingError, one line naming both) appending `recording` to the log at
    `path` when its case, safety rule or agent differs."""
    from smarla_logs.corpus import check_same_rule

    meta = _read(path)[0]
    if meta.case != recording.case:
        raise RecordingError(
            f"{path}: a log of case {meta.case!r}, this recording's is {recording.case!r}; "
            "record another case into another folder"
        )
    try:
        check_same_rule(path, meta.safety_rule, "this recording", recording.safety_rule)
    except CorpusError as exc:
        raise RecordingError(f"{exc}; record into another folder") from None
    if recording.agent_sha256 and meta.agent_sha256 != recording.agent_sha256:
        raise RecordingError(
            f"{path}: recorded with agent {meta.agent_name} ({meta.agent_sha256[:12]}), this "
            f"recording with {recording.agent_name} ({recording.agent_sha256[:12]}); a monitor "
            "is specific to one agent: record into another folder"
        )


def check_record_folder(
    out_dir: str | Path,
    own: list[str],
    seed: int,
    n_episodes: int,
    *,
    append: bool,
    recording: Recording | None = None,
) -> str | None:
    """Refuses (a RecordingError) an --out holding other logs without `append`, one whose
    logs hold any of seeds seed..seed+n_episodes-1, or (given `recording`) one whose logs are
    of another case, safety rule or agent; returns what to say when it appends."""
    if is_url(out_dir):
        return None
    out_dir = Path(out_dir)
    others = logs_there(out_dir, set(own))
    if not others:
        return None
    if not append:
        raise RecordingError(
            f"{out_dir}: already holds {len(others)} log file(s) of another recording (e.g. "
            f"{others[0].name}); record into a new folder, or pass {APPEND_OPTION} to add "
            "these episodes to them"
        )
    last = seed + n_episodes - 1
    held = {path: episode_ids(path) for path in others}
    taken = {path: [i for i in ids if seed <= i <= last] for path, ids in held.items()}
    taken = {path: ids for path, ids in taken.items() if ids}
    if taken:
        path, ids = next(iter(taken.items()))
        highest = max(i for ids in held.values() for i in ids)
        raise RecordingError(
            f"{path}: already holds episode(s) {min(ids)}..{max(ids)}, seeds this recording "
            f"(--seed {seed}, {n_episodes} episodes) would record again, the same episodes; "
            f"give --seed {highest + 1} or above"
        )
    if recording is not None:
        for path in others:
            check_same_recording(path, recording)
    return (
        f"appending to {out_dir}: it holds {len(others)} other log file(s); seeds "
        f"{seed}..{last} are new there"
    )
