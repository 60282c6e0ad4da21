"""The sha256 of log files, for a monitor file's record of the logs it came from."""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path


def file_digest(path: str | Path) -> str | None:
    """The sha256 of a local file (None for a URL: read remotely, not hashed here); computed
    once per file version in this process (a level search records the same logs many times)."""
    local = Path(path)
    if not local.is_file():
        return None
    stat = local.stat()
    return _digest(str(local.resolve()), stat.st_size, stat.st_mtime_ns)


@lru_cache(maxsize=4096)
def _digest(path: str, _size: int, _mtime_ns: int) -> str:
    with open(path, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()


def file_records(files: list[str], *, names_only: bool = False) -> list[dict]:
    """[{"file", "sha256"}] of each log file; names_only: the file's name, not its path (a
    monitor file's record then does not depend on where its logs lay)."""
    return [
        {"file": Path(path).name if names_only else str(path), "sha256": file_digest(path)}
        for path in files
    ]
