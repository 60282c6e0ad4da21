"""Atomic file writes and output-folder locks.

A file is written under a temporary name in its folder, fsynced and renamed into place: a
reader sees the old file or the new one, never half of one, and a failed write (a full disk,
a crash) leaves the old file and no temporary behind. A folder a command writes into is
locked for the command's lifetime, so a second run into it is refused with a clear message
instead of interleaving files.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

from .errors import SmarlaError

LOCK_NAME = ".smarla.lock"
_held_locks: dict[Path, int] = {}  # folder -> descriptor, held until the process exits


@contextlib.contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary path beside `path` (same suffix, so writers that infer the format from it
    still do); on success it is synced and renamed onto `path`, on failure removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield temporary
        _sync(temporary, strict=True)  # a full disk may only say so here
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            temporary.unlink(missing_ok=True)
        raise
    _sync(path.parent, strict=False)


def save_with(path: Path, save: Callable[[Path], object]) -> None:
    """`save(temporary_path)` by any writer that takes a path, then into place atomically."""
    with replacing(path) as temporary:
        save(temporary)


def atomic_write(path: Path, write: Callable[[BinaryIO], object]) -> None:
    with replacing(path) as temporary, open(temporary, "wb") as stream:
        write(stream)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda stream: stream.write(text.encode()))


def lock_output_folder(folder: Path) -> None:
    """Takes the folder's lock for the rest of the process, or refuses: another smarla run
    is writing there. The lock is an flock, so a killed run releases it with its process."""
    folder = Path(folder).resolve()
    if folder in _held_locks:
        return
    folder.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(descriptor)
        raise SmarlaError(
            f"{folder}: another smarla run is writing into this folder; wait for it to "
            "finish or give another --out"
        ) from None
    _held_locks[folder] = descriptor


def _sync(path: Path, strict: bool) -> None:
    """fsync a file, or a folder (a rename survives a power cut only once its folder is
    synced; some filesystems refuse that, hence not strict)."""
    try:
        descriptor = os.open(path, os.O_RDONLY)
        try:
            os.fsync(descriptor)
        finally:
            os.close(descriptor)
    except OSError:
        if strict:
            raise
