"""Outputs whole and alone: what a command writes appears all at once, in a folder (or file)
of its own, or not at all.

A folder output is written into a staging folder beside it (`.NAME.smarla-PID.partial`) and
moved into place when the command succeeds: no earlier run's file survives beside this run's,
a failed run leaves nothing under the user's name, and a killed one only a hidden staging
folder, which the next run into that name removes. An output folder that holds this tool's
own earlier output (every file in it one its manifest lists) is refused unless the caller
says overwrite, and then it is replaced whole (swapped atomically where the kernel can); one
that holds any other file, is the working or the home folder, or holds an input of the
command (however a URL, a link or a mount spells either) is refused even with overwrite,
and nothing in it deleted (output_refusals). A lock beside the output (an flock, released
by the kernel when a run dies) refuses a second concurrent writer, so two runs into one
name cannot both report success. Each folder gets a manifest (`.smarla-output.json`: the
command and every file it wrote).

A SIGKILL at any moment leaves the earlier output under its name or the new one whole, and the
next run into that name (its check, then again under the lock) recovers what the killed one
left: a staging folder is removed; where the filesystem has no atomic exchange (NFS, SMB,
FUSE), the earlier folder is moved aside (`.NAME.smarla-PID.partial.old`) before the new one
is moved in, and a kill between the two renames leaves it there, which the next run moves back
(never deletes) when nothing is under the output's name.

An output that is a mount point, or whose parent is not writable, is staged inside itself
(`OUT/.smarla-PID.partial`, the same refusals) and moved in file by file, the manifest the
commit point: the staged files complete, the earlier ones' names noted in
`OUT/.smarla-PID.partial.old`, the new manifest replaces the old one, then each new entry is
moved in (an earlier one of its name moved aside first) and the earlier entries not in the new
set go last. A kill before the manifest leaves the earlier output as it was (the next run
removes the staging); after it, the next run finishes the move. A URL output (replay's) cannot
be staged: the same refusals (a file:// URL as the folder it names, a store's listing and
manifest through its filesystem), emptied with overwrite, a failed run's files removed, and
its manifest written last.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import json
import os
import shutil
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from ..base.errors import OutputError, WriteError
from . import output_refusals, storage
from .atomic import remove_dead_temporaries, take_flock, temporary_of, write_failed
from .output_refusals import (
    LOCK_SUFFIX,
    MANIFEST,
    STAGING_ENDS,
    STAGING_INFIX,
    held_entries,
    read_manifest,
)

PARTIAL = ".partial"  # a staging folder: .NAME.smarla-PID.partial beside, in place without NAME
MOVED_ASIDE = ".partial.old"  # the earlier output moved aside; in place: the entries going
_GOING = ".smarla-replaced.json"  # in place: the earlier entries not in the new set, by name


def _step(name: str) -> None:
    """A named moment of a commit, where a kill leaves the most to recover (tests/test_kills.py
    stops a run at each and kills it there); nothing happens here."""


def check_output_folder(
    out: str | Path, *, overwrite: bool, option: str = "--out", inputs: Sequence = ()
) -> None:
    """output_refusals.check_output_folder, once what a killed run left at `out` is recovered
    (recover_killed): a folder a kill left half moved is judged as the output it really is."""
    if not storage.is_url(out):
        recover_killed(Path(out))
    output_refusals.check_output_folder(out, overwrite=overwrite, option=option, inputs=inputs)


@dataclass(frozen=True)
class Output:
    """Where a command writes (`folder`, a staging folder until it succeeds) and the user's
    name for it (`final`); `shown(path)` is a path under `folder` by its final name, for
    what a command prints or puts in its pages."""

    final: Path | str
    folder: Path | str

    def shown(self, path: str | Path) -> Path:
        if isinstance(self.folder, str):  # a URL: written in place
            return Path(path)
        return Path(self.final) / Path(path).relative_to(self.folder)


@contextlib.contextmanager
def output_folder(
    out: str | Path,
    *,
    verb: str,
    overwrite: bool = False,
    option: str = "--out",
    inputs: Sequence = (),
) -> Iterator[Output]:
    """The folder `verb` writes into, whole and alone (see the module): refused as
    check_output_folder says, locked against another run, staged, moved into place with its
    manifest when the block ends without error, removed when it raises."""
    if storage.is_url(out):
        with _url_output(
            str(out), verb=verb, overwrite=overwrite, option=option, inputs=inputs
        ) as output:
            yield output
        return
    shown, out = Path(out), Path(out)
    if out.is_symlink():  # the folder it names is replaced, the user's link kept
        out = out.resolve()
    check_output_folder(shown, overwrite=overwrite, option=option, inputs=inputs)
    inside = _staged_inside(out)
    with _locked(_lock_of(out, inside), shown, option):
        try:
            _recover(out)  # a run killed since the check; this run holds the lock now
        except OSError as exc:
            raise _cannot_write(shown, exc) from None
        # Again under the lock: a run that held it may have just moved its folder in.
        output_refusals.check_output_folder(
            shown, overwrite=overwrite, option=option, inputs=inputs
        )
        name = f"{STAGING_INFIX}{os.getpid()}{PARTIAL}"
        staging = out / name if inside else _beside(out, name)
        try:
            staging.mkdir(parents=True)
        except OSError as exc:
            raise _cannot_write(shown, exc) from None
        try:
            yield Output(shown, staging)
            # Again before the move: the user may have put a file there while this run wrote.
            output_refusals.check_output_folder(
                shown, overwrite=overwrite, option=option, inputs=inputs
            )
            write_manifest(staging, verb)
            _step("staged")
            try:
                (_commit_inside if inside else _commit)(staging, out)
            except OSError as exc:
                raise _cannot_write(shown, exc) from None
        except BaseException as exc:
            _abandon(staging, out, inside)
            said = _said_of(exc, staging, shown)
            if said is not None:
                raise said from None
            raise


@contextlib.contextmanager
def output_file(
    out: str | Path, *, overwrite: bool = False, option: str = "--out"
) -> Iterator[Path]:
    """A temporary path beside the file `out` (same suffix) to write, moved onto `out` when
    the block ends without error: refused when `out` exists (without overwrite) or another
    run writes it; never replaces a file that appeared meanwhile unless overwrite."""
    out = Path(out)
    check_file_output(out, overwrite=overwrite, option=option)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _cannot_write(out, exc) from None
    with _locked(_beside(out, LOCK_SUFFIX), out, option):
        check_file_output(out, overwrite=overwrite, option=option)
        remove_dead_temporaries(out)  # a killed run's, full-size
        temporary = temporary_of(out)
        try:
            yield temporary
            _step("file written")
            if overwrite:
                os.replace(temporary, out)
            else:
                _move_if_absent(temporary, out, option)
        except OSError as exc:
            raise _cannot_write(out, exc) from None
        finally:
            with contextlib.suppress(OSError):
                temporary.unlink(missing_ok=True)


@contextlib.contextmanager
def resumable_folder(
    out: str | Path,
    *,
    verb: str,
    overwrite: bool = False,
    option: str = "--out",
    results: Sequence[str] = (),
    earlier: Callable[[Path], bool] | None = None,
) -> Iterator[Path]:
    """A folder a long command fills stage by stage and resumes after a kill (reproduce's
    cache), so it is not staged: its own earlier folder (the manifest names `verb`, or
    `earlier(out)` says so of a folder older than manifests) is resumed, any other that
    holds anything refused as check_output_folder says (another command's output taken
    with overwrite, then emptied; any other file refused even so); locked for the block; the
    `results` (names of the files that say the run finished) removed until the block ends,
    so a run that stops short leaves no result; the manifest rewritten at the end."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder; give a folder for {option}")
    with _locked(_beside(out, LOCK_SUFFIX), out, option):
        if held_entries(out) and not _resumable(out, verb, earlier):
            output_refusals.check_output_folder(out, overwrite=overwrite, option=option)
            _empty(out)  # overwrite: the folder emptied, kept
        try:
            out.mkdir(parents=True, exist_ok=True)
            for name in [*results, MANIFEST]:
                (out / name).unlink(missing_ok=True)
            (out / MANIFEST).write_bytes(_manifest(verb, [], finished=False))
        except OSError as exc:
            raise _cannot_write(out, exc) from None
        yield out
        write_manifest(out, verb)


def _resumable(out: Path, verb: str, earlier: Callable[[Path], bool] | None) -> bool:
    manifest = read_manifest(out)
    if manifest is not None:
        return manifest.get("written_by") == f"smarla {verb}"
    return earlier is not None and earlier(out)


def write_manifest(folder: Path, verb: str) -> None:
    """folder/.smarla-output.json: the command and every file under `folder` (the files a
    run wrote), and when."""
    files = [str(path.relative_to(folder)) for path in Path(folder).rglob("*") if path.is_file()]
    (Path(folder) / MANIFEST).write_bytes(_manifest(verb, files))


def _manifest(verb: str, files: list[str], *, finished: bool = True) -> bytes:
    from .. import __version__

    document = {
        "written_by": f"smarla {verb}",
        "smarla_version": __version__,
        "finished": datetime.now(UTC).isoformat(timespec="seconds") if finished else None,
        "files": sorted(name for name in files if name != MANIFEST),
    }
    return (json.dumps(document, indent=1) + "\n").encode()


def _beside(out: Path, suffix: str) -> Path:
    name = out.resolve().name if out.name in ("", ".", "..") else out.name
    return out.resolve().parent / f".{name}{suffix}"


def _staged_inside(out: Path) -> bool:
    """Whether `out` must be staged inside itself: a mount point (a rename cannot move it),
    or an existing folder whose parent this user cannot write."""
    if not out.is_dir():
        return False
    return os.path.ismount(out) or not os.access(out.resolve().parent, os.W_OK)


@contextlib.contextmanager
def _locked(path: Path, out: Path, option: str) -> Iterator[None]:
    """An flock on `path` held for the block, or an OutputError: another run holds it. The
    lock file is removed when released; a run that found it replaced by then locks again."""
    refusal = (
        f"{out}: another smarla run is writing it; wait for it to finish or give another {option}"
    )
    for _ in range(8):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            descriptor = take_flock(path, refusal)
        except OSError as exc:
            raise _cannot_write(out, exc) from None
        if _same_file(descriptor, path):
            break
        os.close(descriptor)  # its holder removed it as we opened it: lock the new one
    else:
        raise OutputError(f"{out}: its lock {path} keeps changing; is another run looping?")
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            path.unlink()
        os.close(descriptor)


def _same_file(descriptor: int, path: Path) -> bool:
    try:
        return os.stat(path).st_ino == os.fstat(descriptor).st_ino
    except OSError:
        return False


def _lock_of(out: Path, inside: bool) -> Path:
    return out / LOCK_SUFFIX if inside else _beside(out, LOCK_SUFFIX)


def recover_killed(out: Path) -> None:
    """What a killed run left at `out` (beside it, or inside a folder staged in place) put
    right, under the output's lock (_recover); nothing where there is nothing of the kind,
    or where a live run holds the lock (what is there is its own)."""
    out = out.resolve() if out.is_symlink() else out
    if not _left_by_a_run(out):
        return
    try:
        with _locked(_lock_of(out, _staged_inside(out)), out, "--out"):
            _recover(out)
    except OutputError:  # held: a live run's
        return
    except OSError as exc:
        raise _cannot_write(out, exc) from None


def _left_by_a_run(out: Path) -> bool:
    return bool(_beside_entries(out) or _inside_entries(out))


def _beside_entries(out: Path) -> list[Path]:
    """The staging and moved-aside folders of runs into `out`, beside it."""
    prefix = _beside(out, STAGING_INFIX)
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


def _recover(out: Path) -> None:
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
            _empty(out)  # a folder made since, holding nothing: a rename replaces it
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


def _abandon(staging: Path, out: Path, inside: bool) -> None:
    """A failed or interrupted run's staging removed; in place, a commit past its manifest
    is finished instead (or left for the next run to finish)."""
    if inside and _committed_inside(staging):
        with contextlib.suppress(OSError):
            _finish_inside(staging, out)
        return
    shutil.rmtree(staging, ignore_errors=True)
    if inside:
        shutil.rmtree(_going_of(staging), ignore_errors=True)


def _commit(staging: Path, out: Path) -> None:
    """`staging` moved to `out`: a plain rename where `out` is missing or empty, else an
    atomic exchange (renameat2), the earlier folder then removed; where the kernel or the
    filesystem has no exchange, the earlier folder is moved aside first."""
    if out.is_dir():
        shutil.copymode(out, staging)  # the user's permissions on their folder stay
    if not held_entries(out):
        _empty(out)  # what it holds is an old lock or staging folder: a rename needs it empty
        os.rename(staging, out)
        return
    replace_folder(staging, out)


def replace_folder(new: Path, out: Path) -> None:
    """The folder `new` in the place of the folder `out`, the earlier one removed: an atomic
    exchange where the kernel has one (renameat2), else `out` moved aside (NEW.old) before
    `new` is moved in, and moved back where that fails; a kill between the two leaves the
    earlier folder moved aside, for the next run to move back."""
    if _exchange(new, out):
        _step("exchanged")
        shutil.rmtree(new, ignore_errors=True)  # now the earlier folder
        return
    old = new.with_name(new.name + ".old")
    os.rename(out, old)
    _step("moved aside")
    try:
        os.rename(new, out)
    except BaseException:
        with contextlib.suppress(OSError):
            os.rename(old, out)
        raise
    _step("moved in")
    shutil.rmtree(old, ignore_errors=True)


def locked(out: str | Path, option: str = "--out"):
    """The lock beside `out` held for a `with` block (another run holding it: an
    OutputError naming `out` and `option`)."""
    return _locked(_beside(Path(out), LOCK_SUFFIX), Path(out), option)


def _empty(out: Path) -> None:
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


def _commit_inside(staging: Path, out: Path) -> None:
    """`staging` (inside `out`) moved into `out` entry by entry, the manifest the commit
    point (see the module): what `out` held beyond the new entries was this tool's earlier
    output or nothing (the refusals said so), and goes last."""
    going = _going_of(staging)
    going.mkdir()
    new = {entry.name for entry in staging.iterdir()}
    earlier = [name for name in held_entries(out) if name not in new and name != MANIFEST]
    _write_synced(going / _GOING, json.dumps(earlier).encode())
    _step("noted")
    os.replace(staging / MANIFEST, out / MANIFEST)  # the commit point
    _step("manifest in")
    _finish_inside(staging, out)


def _finish_inside(staging: Path, out: Path) -> None:
    """The rest of an in-place commit past its manifest (after a kill too): each entry left
    in `staging` moved in, an earlier one of its name moved aside first; then the earlier
    entries noted as going; then the staging and what was moved aside removed."""
    going = _going_of(staging)
    for entry in sorted(staging.iterdir()):
        _move_aside(out / entry.name, going)
        os.rename(entry, out / entry.name)
        _step("entry in")
    try:
        names = json.loads((going / _GOING).read_text())
    except (OSError, ValueError):
        names = []
    for name in names if isinstance(names, list) else []:
        if isinstance(name, str) and name and "/" not in name and name not in (".", ".."):
            _move_aside(out / name, going)
    _step("entries in")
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


def check_file_output(out: str | Path, *, overwrite: bool, option: str = "--out") -> None:
    """A file output's refusals, before any work: a folder there, or a file (unless
    overwrite)."""
    out = Path(out)
    if out.is_dir():
        raise OutputError(f"{out}: is a folder; give a file name for {option}")
    if out.exists() and not overwrite:
        raise OutputError(f"{out}: exists; give --overwrite to replace it, or another {option}")


def _move_if_absent(temporary: Path, out: Path, option: str) -> None:
    """`temporary` onto `out` only where nothing is there yet (a hard link fails on an
    existing name; a filesystem without links gets a check and a rename)."""
    try:
        os.link(temporary, out)
    except FileExistsError:
        raise OutputError(
            f"{out}: appeared while this run wrote it; give --overwrite to replace it, or "
            f"another {option}"
        ) from None
    except OSError:
        if out.exists():
            raise
        os.rename(temporary, out)
        return
    temporary.unlink()


def _said_of(exc: BaseException, staging: Path, shown: Path) -> OutputError | None:
    """A write error about a file under `staging` said of the user's path (`shown`): the
    user never named the staging folder. None for any other error."""
    if not isinstance(exc, OutputError | OSError):
        return None
    inner = str(staging)
    if inner in str(exc):
        message = str(exc).replace(inner, str(shown))
        if isinstance(exc, OSError):
            return WriteError(message, exc)
        return OutputError(message) if type(exc) is OutputError else None
    if not isinstance(exc, OSError) or isinstance(exc, WriteError):
        return None
    filename = getattr(exc, "filename", None)
    if filename is None:  # a writer that named no file: the output is what failed
        return _cannot_write(shown, exc)
    if inner in str(filename):
        return _cannot_write(str(filename).replace(inner, str(shown)), exc)
    return None


def _cannot_write(out: Path | str, exc: OSError) -> OutputError:
    return write_failed(Path(out), exc)


@contextlib.contextmanager
def _url_output(
    out: str, *, verb: str, overwrite: bool, option: str, inputs: Sequence = ()
) -> Iterator[Output]:
    """A URL output: refused as check_output_folder says (a file:// one as the folder it
    names), emptied where it holds an earlier output and overwrite, written in place, its
    manifest last (a store has no rename of a folder); a failed run's files removed (a
    killed run's stay, without a manifest: the next run is refused, as for any files this
    tool did not write)."""
    import pyarrow.fs as pafs

    from .output_files import write_output

    check_output_folder(out, overwrite=overwrite, option=option, inputs=inputs)
    fs, base = storage.filesystem(out)
    try:
        held = fs.get_file_info(pafs.FileSelector(base, allow_not_found=True))
        if held:  # an earlier output of this tool's alone, and overwrite: the check says
            fs.delete_dir_contents(base, missing_dir_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot be read ({exc})") from None
    try:
        yield Output(out, out)
    except BaseException:  # what is there is this run's alone (it began empty): none of it stays
        with contextlib.suppress(OSError):
            fs.delete_dir_contents(base, missing_dir_ok=True)
        raise
    names = [
        info.path[len(base.rstrip("/")) + 1 :]
        for info in fs.get_file_info(pafs.FileSelector(base, recursive=True))
        if info.type == pafs.FileType.File
    ]
    write_output(out, MANIFEST, _manifest(verb, names))
