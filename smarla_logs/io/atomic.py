"""Atomic file writes and output-folder locks.

A file is written under a temporary name in its folder, fsynced and renamed into place: a
reader sees the old file or the new one, never half of one, and a failed write (a full disk,
a crash) leaves the old file and no temporary behind; a killed writer's temporary
(`.NAME.tmpPID.SUFFIX`, its PID gone) is removed by the next write to that name. A folder a
command writes into is locked for the command's lifetime, so a second run into it is refused
with a clear message instead of interleaving files.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

from ..base.errors import OutputError, WriteError
from ..base.words import Named, Worded

LOCK_NAME = ".smarla.lock"
_held_locks: dict[Path, int] = {}  # folder -> descriptor, held until the process exits
# folder -> the folders its lock_output_folder made (it and missing parents, deepest first)
_made_folders: dict[Path, list[Path]] = {}


@contextlib.contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary path beside `path` (same suffix, so writers that infer the format from it
    still do); on success it is synced and renamed onto `path`, on failure removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_dead_temporaries(path)
    temporary = temporary_of(path)
    try:
        yield temporary
        _sync(temporary, strict=True)  # a full disk may only say so here
        os.replace(temporary, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            temporary.unlink(missing_ok=True)
        if isinstance(exc, OSError):  # a full disk, a read-only folder: the user's path named
            raise write_failed(path, exc) from None
        raise
    _sync(path.parent, strict=False)


def temporary_of(path: Path) -> Path:
    """This process's temporary name for `path`: `.NAME.tmpPID.SUFFIX` beside it (the same
    suffix, for writers that infer the format from it)."""
    return path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")


def remove_dead_temporaries(path: Path) -> list[Path]:
    """The temporaries of `path` that killed writers left (temporary_of's names, and those of
    a temporary's own writer: `..NAME.tmpPID.tmpPID.SUFFIX`), removed where every PID in the
    name is gone; a live process's are kept. Returns those removed."""
    pattern = re.compile(
        r"(\.+)" + re.escape(path.stem) + r"((?:\.tmp\d+)+)" + re.escape(path.suffix) + r"\Z"
    )
    removed = []
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return removed
    for entry in entries:
        found = pattern.match(entry.name)
        if found is None or len(found[1]) != found[2].count(".tmp"):
            continue
        if any(_alive(int(pid)) for pid in re.findall(r"\d+", found[2])):
            continue
        with contextlib.suppress(OSError):
            os.unlink(entry.path)
            removed.append(Path(entry.path))
    return removed


def _alive(pid: int) -> bool:
    """Whether process `pid` is there (another user's counts: it cannot be signalled)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def write_failed(path: Path, exc: OSError) -> WriteError:
    """One line naming the output (not a temporary, not the library file a copy read) and
    why: "OUT/index.html: cannot be written (No space left on device)"."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    return WriteError(f"{path}: cannot be written ({reason})", exc)


def save_with(path: Path, save: Callable[[Path], object]) -> None:
    """`save(temporary_path)` by any writer that takes a path, then into place atomically."""
    with replacing(path) as temporary:
        save(temporary)


def atomic_write(path: Path, write: Callable[[BinaryIO], object]) -> None:
    with replacing(path) as temporary, open(temporary, "wb") as stream:
        write(stream)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda stream: stream.write(text.encode()))


def locks_held() -> set[Path]:
    return set(_held_locks)


def release_locks(kept: set[Path] = frozenset()) -> None:
    """After a failed command: the lock files this process holds but those in `kept` (taken
    by earlier commands in the same process), removed and released (the folders, and what
    else they hold, stay), so a failure leaves no lock behind."""
    for folder, descriptor in list(_held_locks.items()):
        if folder in kept:
            continue
        with contextlib.suppress(OSError):
            (folder / LOCK_NAME).unlink(missing_ok=True)
            os.close(descriptor)
        del _held_locks[folder]
        _made_folders.pop(folder, None)


def lock_output_folder(folder: Path) -> None:
    """Takes the folder's lock for the rest of the process, or refuses: another smarla run
    is writing there. The lock is an flock, so a killed run releases it with its process."""
    folder = Path(folder).resolve()
    if folder in _held_locks:
        return
    made = [path for path in [folder, *folder.parents] if not path.exists()]
    folder.mkdir(parents=True, exist_ok=True)
    descriptor = take_flock(
        folder / LOCK_NAME,
        Worded(
            f"{folder}: another smarla run is writing into this folder; wait for it to finish "
            "or give another ",
            Named("out"),
        ),
    )
    _held_locks[folder] = descriptor
    _made_folders[folder] = made


def take_flock(path: Path, refusal: str) -> int:  # refusal: text, or a Worded one
    """The descriptor of `path` (made if missing) with an exclusive flock on it, or an
    OutputError(refusal) where another process holds it (the kernel releases a dead one's)."""
    descriptor = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(descriptor)
        raise OutputError(refusal) from None
    return descriptor


def folders_made() -> set[Path]:
    """The output folders this process has made so far (lock_output_folder)."""
    return set(_made_folders)


def remove_folders_left_empty(kept: set[Path] = frozenset()) -> list[Path]:
    """After a failed command: every output folder this process made (lock_output_folder),
    but those in `kept` (made by earlier commands in the same process), that holds nothing
    but its lock and empty folders is removed, with the parents made for it, and its lock
    released, so a failure leaves no folder behind it. A folder with any file in it stays as
    it is (nothing written is deleted). Returns the folders removed."""
    removed = []
    for folder, made in list(_made_folders.items()):
        if folder in kept or not made or not _holds_only_its_lock(folder):
            continue
        (folder / LOCK_NAME).unlink(missing_ok=True)
        os.close(_held_locks.pop(folder))
        del _made_folders[folder]
        for root, _, _ in os.walk(folder, topdown=False):  # its empty subfolders, then it
            Path(root).rmdir()
        for parent in made[1:]:  # deepest first; one another run filled in stays
            try:
                parent.rmdir()
            except OSError:
                break
        removed.append(folder)
    return removed


def _holds_only_its_lock(folder: Path) -> bool:
    for root, _, files in os.walk(folder):
        if any(Path(root) != folder or name != LOCK_NAME for name in files):
            return False
    return True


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
