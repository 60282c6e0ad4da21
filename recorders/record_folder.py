"""What `smarla record --out FOLDER` may add to: a folder that already holds another
recording's logs is refused unless `--append` says to add to them, and episodes whose seeds
the logs there already hold are refused always (episode ids are seeds: the same seed is the
same episode, recorded twice, e.g. test logs that re-record the training episodes).

This recording's own file names are left to the recorder (--overwrite replaces them, --resume
keeps the complete ones); a URL --out is not listed here.
"""

from __future__ import annotations

from pathlib import Path

from smarla_logs.base.errors import RecordingError
from smarla_logs.io.storage import is_url

APPEND_OPTION = "--append"


def logs_there(out_dir: Path, own: set[str]) -> list[Path]:
    """The .mcap files of `out_dir` that are not this recording's own names (`own`)."""
    if not out_dir.is_dir():
        return []
    return sorted(path for path in out_dir.glob("*.mcap") if path.name not in own)


def episode_ids(path: Path) -> list[int]:
    """The complete episodes' ids of a log (read through the column cache)."""
    from smarla_logs.corpus import read_columns

    _, columns, _ = read_columns(path)
    return [int(i) for i in columns.episode_id]


def check_record_folder(
    out_dir: str | Path, own: list[str], seed: int, n_episodes: int, *, append: bool
) -> str | None:
    """Refuses (a RecordingError) an --out holding other logs without `append`, or one whose
    logs hold any of seeds seed..seed+n_episodes-1; returns what to say when it appends."""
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
    return (
        f"appending to {out_dir}: it holds {len(others)} other log file(s); seeds "
        f"{seed}..{last} are new there"
    )
