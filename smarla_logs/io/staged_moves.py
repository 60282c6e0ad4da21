"""A staged folder moved into the place of an output, and what a killed move left put right
(staged_outputs' commits, and its recovery).

Beside the output (a folder a rename can move): a plain rename where the output is missing or
empty, else an atomic exchange (renameat2 RENAME_EXCHANGE), the earlier folder then removed;
where the kernel or the filesystem has no exchange (NFS, SMB, FUSE), the earlier folder is
moved aside (`.NAME.smarla-PID.partial.old`) and the new one moved in. A kill between those two
renames leaves nothing under the name and the earlier folder aside: the next run moves it
back, and removes a moved-aside folder only where a whole output (a manifest) is under the
name.

In place (a mount point, or a folder whose parent this user cannot write): the staged entries
(`OUT/.smarla-PID.partial`) are moved in one by one, the manifest the commit point. Before it,
the names of the earlier entries not in the new set are noted in
`OUT/.smarla-PID.partial.old`; then the new manifest replaces the earlier one; then each new
entry is moved in (an earlier one of its name moved aside first), the earlier entries noted go
last, and the staging and what was moved aside are removed. A kill before the manifest leaves
the earlier output as it was (the next run removes the staging); after it, the next run
finishes the move (recover).

`step(name)` marks the moments where a kill leaves the most to recover (tests/test_kills.py
stops a run at each and kills it there).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import json
import os
import shutil
from pathlib import Path

from .output_refusals import MANIFEST, STAGING_ENDS, STAGING_INFIX, held_entries, read_manifest

PARTIAL = ".partial"  # a staging folder: .NAME.smarla-PID.partial beside, in place without NAME
MOVED_ASIDE = ".partial.old"  # the earlier output moved aside; in place: the entries going
_GOING = ".smarla-replaced.json"  # in place: the earlier entries not in the new set, by name


def step(name: str) -> None:
    """A named moment of a commit, where a kill leaves the most to recover (tests/test_kills.py
    stops a run at each and kills it there); nothing happens here."""


def beside(out: Path, suffix: str) -> Path:
    name = out.resolve().name if out.name in ("", ".", "..") else out.name
    return out.resolve().parent / f".{name}{suffix}"


def left_by_a_run(out: Path) -> bool:
    return bool(_beside_entries(out) or _inside_entries(out))


def _beside_entries(out: Path) -> list[Path]:
    """The staging and moved-aside folders of runs into `out`, beside it."""
    prefix = beside(out, STAGING_INFIX)
    try:
        entries = list(prefix.parent.iterdir())
    except OSError:
        return []
    return sorted(
        p for p in entries if p.name.startswith(prefix.name) and p.name.endswith(STAGING_ENDS)
    )


def _inside_entries(out: Path) -> list[Path]:
    """The staging folders (and their moved-aside entries) of runs staged inside `out`."""
    if not out.is_dir() or out.is_symlink():
        return []
    try:
        entries = list(out.iterdir())
    except OSError:
        return []
    return sorted(
        p for p in entries if p.name.startswith(STAGING_INFIX) and p.name.endswith(STAGING_ENDS)
    )


def recover(out: Path) -> None:
    """What killed runs left, put right (the caller holds the output's lock, so no live run
    owns any of it, whatever the PIDs in the names). Beside: a staging folder is removed;
    an earlier output moved aside (the kill fell between the two renames of a commit without
    exchange) is moved back where nothing is under the output's name, and removed only
    where a whole output (a manifest) is there. Inside (a folder staged in place): a commit
    past its manifest is finished, any other staging removed."""
    aside = [p for p in _beside_entries(out) if p.name.endswith(MOVED_ASIDE)]
    for path in _beside_entries(out):
        if path not in aside:
            shutil.rmtree(path, ignore_errors=True)
    if aside:
        if not os.path.lexists(out) or (out.is_dir() and not held_entries(out)):
            kept = max(aside, key=_finished)  # there is one: a later run moves it back first
            empty(out)  # a folder made since, holding nothing: a rename replaces it
            os.rename(kept, out)
            aside.remove(kept)
        if read_manifest(out) is not None:  # a whole output under the name: these are older
            for path in aside:
                shutil.rmtree(path, ignore_errors=True)
    for staging in _inside_entries(out):
        if not staging.name.endswith(PARTIAL) or not staging.is_dir():
            continue
        if _committed_inside(staging):
            _finish_inside(staging, out)
        else:
            shutil.rmtree(staging, ignore_errors=True)
            shutil.rmtree(_going_of(staging), ignore_errors=True)
    for path in _inside_entries(out):  # what a finished commit had yet to remove
        shutil.rmtree(path, ignore_errors=True)


def _finished(folder: Path) -> tuple[str, float]:
    """When an output folder was finished (its manifest), for the latest of several."""
    manifest = read_manifest(folder) or {}
    finished = manifest.get("finished")
    try:
        mtime = folder.stat().st_mtime
    except OSError:
        mtime = 0.0
    return (finished if isinstance(finished, str) else "", mtime)


def abandon(staging: Path, out: Path, inside: bool) -> None:
    """A failed or interrupted run's staging removed; in place, a commit past its manifest
    is finished instead (or left for the next run to finish)."""
    if inside and _committed_inside(staging):
        with contextlib.suppress(OSError):
            _finish_inside(staging, out)
        return
    shutil.rmtree(staging, ignore_errors=True)
    if inside:
        shutil.rmtree(_going_of(staging), ignore_errors=True)


def commit(staging: Path, out: Path) -> None:
    """`staging` moved to `out`: a plain rename where `out` is missing or empty, else an
    atomic exchange (renameat2), the earlier folder then removed; where the kernel or the
    filesystem has no exchange, the earlier folder is moved aside first."""
    if out.is_dir():
        shutil.copymode(out, staging)  # the user's permissions on their folder stay
    if not held_entries(out):
        empty(out)  # what it holds is an old lock or staging folder: a rename needs it empty
        os.rename(staging, out)
        return
    replace_folder(staging, out)


def replace_folder(new: Path, out: Path) -> None:
    """The folder `new` in the place of the folder `out`, the earlier one removed: an atomic
    exchange where the kernel has one (renameat2), else `out` moved aside (NEW.old) before
    `new` is moved in, and moved back where that fails; a kill between the two leaves the
    earlier folder moved aside, for the next run to move back."""
    if _exchange(new, out):
        step("exchanged")
        shutil.rmtree(new, ignore_errors=True)  # now the earlier folder
        return
    old = new.with_name(new.name + ".old")
    os.rename(out, old)
    step("moved aside")
    try:
        os.rename(new, out)
    except BaseException:
        with contextlib.suppress(OSError):
            os.rename(old, out)
        raise
    step("moved in")
    shutil.rmtree(old, ignore_errors=True)


def empty(out: Path) -> None:
    """Everything under `out` removed, `out` kept."""
    if out.is_dir():
        for entry in out.iterdir():
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)


def _going_of(staging: Path) -> Path:
    return staging.with_name(staging.name + ".old")


def _committed_inside(staging: Path) -> bool:
    """Whether an in-place commit of `staging` is past its commit point: the entries going
    were noted (after its manifest was written), and its manifest has left it for the
    output's."""
    return (_going_of(staging) / _GOING).is_file() and not (staging / MANIFEST).exists()


def commit_inside(staging: Path, out: Path) -> None:
    """`staging` (inside `out`) moved into `out` entry by entry, the manifest the commit
    point (see the module): what `out` held beyond the new entries was this tool's earlier
    output or nothing (the refusals said so), and goes last."""
    going = _going_of(staging)
    going.mkdir()
    new = {entry.name for entry in staging.iterdir()}
    earlier = [name for name in held_entries(out) if name not in new and name != MANIFEST]
    _write_synced(going / _GOING, json.dumps(earlier).encode())
    step("noted")
    os.replace(staging / MANIFEST, out / MANIFEST)  # the commit point
    step("manifest in")
    _finish_inside(staging, out)


def _finish_inside(staging: Path, out: Path) -> None:
    """The rest of an in-place commit past its manifest (after a kill too): each entry left
    in `staging` moved in, an earlier one of its name moved aside first; then the earlier
    entries noted as going; then the staging and what was moved aside removed."""
    going = _going_of(staging)
    for entry in sorted(staging.iterdir()):
        _move_aside(out / entry.name, going)
        os.rename(entry, out / entry.name)
        step("entry in")
    try:
        names = json.loads((going / _GOING).read_text())
    except (OSError, ValueError):
        names = []
    for name in names if isinstance(names, list) else []:
        if isinstance(name, str) and name and "/" not in name and name not in (".", ".."):
            _move_aside(out / name, going)
    step("entries in")
    staging.rmdir()
    shutil.rmtree(going, ignore_errors=True)


def _move_aside(path: Path, going: Path) -> None:
    if os.path.lexists(path):
        target = going / path.name
        if os.path.lexists(target):  # an earlier try's, killed: this one is later
            _remove(target)
        os.rename(path, target)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as stream:
        stream.write(data)
        stream.flush()
        os.fsync(stream.fileno())


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swaps two paths atomically (Linux renameat2); False where that is not available."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError, TypeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]  # fmt: skip
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(code, os.strerror(code), str(b))
