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
next run into that name (its check, then again under the lock) puts right what the killed one
left (staged_moves: the commits, and their recovery): a staging folder removed, an earlier
folder moved aside by a filesystem without an atomic exchange moved back (never deleted), a
move in place past its manifest finished.

An output that is a mount point, or whose parent is not writable, is staged inside itself
(`OUT/.smarla-PID.partial`, the same refusals) and moved in entry by entry, the manifest the
commit point (staged_moves). A URL output (replay's) cannot
be staged: the same refusals (a file:// URL as the folder it names, a store's listing and
manifest through its filesystem), emptied with overwrite, a failed run's files removed, and
its manifest written last.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from ..base.errors import OutputError, WriteError
from ..base.words import Named, Worded, replaced
from . import output_refusals, staged_moves, storage
from .atomic import remove_dead_temporaries, take_flock, temporary_of, write_failed
from .output_refusals import LOCK_SUFFIX, MANIFEST, STAGING_INFIX, held_entries, read_manifest
from .staged_moves import beside
from .staged_moves import replace_folder as replace_folder  # export minari's, from its old home


def check_output_folder(
    out: str | Path, *, overwrite: bool, option: str = "out", inputs: Sequence = ()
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
    # What the run warns of (a damaged input, ...): the verb adds them, its manifest lists them.
    warnings: list[str] = field(default_factory=list)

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
    option: str = "out",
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
            staged_moves.recover(out)  # a run killed since the check; this run holds the lock now
        except OSError as exc:
            raise _cannot_write(shown, exc) from None
        # Again under the lock: a run that held it may have just moved its folder in.
        output_refusals.check_output_folder(
            shown, overwrite=overwrite, option=option, inputs=inputs
        )
        name = f"{STAGING_INFIX}{os.getpid()}{staged_moves.PARTIAL}"
        staging = out / name if inside else beside(out, name)
        try:
            staging.mkdir(parents=True)
        except OSError as exc:
            raise _cannot_write(shown, exc) from None
        try:
            yield (output := Output(shown, staging))
            # Again before the move: the user may have put a file there while this run wrote.
            output_refusals.check_output_folder(
                shown, overwrite=overwrite, option=option, inputs=inputs
            )
            write_manifest(staging, verb, output.warnings)
            staged_moves.step("staged")
            try:
                (staged_moves.commit_inside if inside else staged_moves.commit)(staging, out)
            except OSError as exc:
                raise _cannot_write(shown, exc) from None
        except BaseException as exc:
            staged_moves.abandon(staging, out, inside)
            said = _said_of(exc, staging, shown)
            if said is not None:
                raise said from None
            raise


@contextlib.contextmanager
def output_file(out: str | Path, *, overwrite: bool = False, option: str = "out") -> Iterator[Path]:
    """A temporary path beside the file `out` (same suffix) to write, moved onto `out` when
    the block ends without error: refused when `out` exists (without overwrite) or another
    run writes it; never replaces a file that appeared meanwhile unless overwrite."""
    out = Path(out)
    check_file_output(out, overwrite=overwrite, option=option)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _cannot_write(out, exc) from None
    with _locked(beside(out, LOCK_SUFFIX), out, option):
        check_file_output(out, overwrite=overwrite, option=option)
        remove_dead_temporaries(out)  # a killed run's, full-size
        temporary = temporary_of(out)
        try:
            yield temporary
            staged_moves.step("file written")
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
    option: str = "out",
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
        raise output_refusals.not_a_folder(out, option)
    with _locked(beside(out, LOCK_SUFFIX), out, option):
        if held_entries(out) and not _resumable(out, verb, earlier):
            output_refusals.check_output_folder(out, overwrite=overwrite, option=option)
            staged_moves.empty(out)  # overwrite: the folder emptied, kept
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


def write_manifest(folder: Path, verb: str, warnings: Sequence[str] = ()) -> None:
    """folder/.smarla-output.json: the command and every file under `folder` (the files a
    run wrote), when, and what the run warned of."""
    files = [str(path.relative_to(folder)) for path in Path(folder).rglob("*") if path.is_file()]
    (Path(folder) / MANIFEST).write_bytes(_manifest(verb, files, warnings=warnings))


def _manifest(
    verb: str, files: list[str], *, finished: bool = True, warnings: Sequence[str] = ()
) -> bytes:
    from .. import __version__

    document = {
        "written_by": f"smarla {verb}",
        "smarla_version": __version__,
        "finished": datetime.now(UTC).isoformat(timespec="seconds") if finished else None,
        "files": sorted(name for name in files if name != MANIFEST),
        "warnings": list(warnings),
    }
    return (json.dumps(document, indent=1) + "\n").encode()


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
    refusal = Worded(
        f"{out}: another smarla run is writing it; wait for it to finish or give another ",
        Named(option),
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
    return out / LOCK_SUFFIX if inside else beside(out, LOCK_SUFFIX)


def recover_killed(out: Path) -> None:
    """What a killed run left at `out` (beside it, or inside a folder staged in place) put
    right, under the output's lock (staged_moves.recover); nothing where there is nothing of
    the kind, or where a live run holds the lock (what is there is its own)."""
    out = out.resolve() if out.is_symlink() else out
    if not staged_moves.left_by_a_run(out):
        return
    try:
        with _locked(_lock_of(out, _staged_inside(out)), out, "out"):
            staged_moves.recover(out)
    except OutputError:  # held: a live run's
        return
    except OSError as exc:
        raise _cannot_write(out, exc) from None


def locked(out: str | Path, option: str = "out"):
    """The lock beside `out` held for a `with` block (another run holding it: an
    OutputError naming `out` and `option`)."""
    return _locked(beside(Path(out), LOCK_SUFFIX), Path(out), option)


def check_file_output(out: str | Path, *, overwrite: bool, option: str = "out") -> None:
    """A file output's refusals, before any work: a folder there, or a file (unless
    overwrite)."""
    out = Path(out)
    if out.is_dir():
        raise OutputError(Worded(f"{out}: is a folder; give a file name for ", Named(option)))
    if out.exists() and not overwrite:
        raise _exists(out, "exists", option)


def _exists(out: Path, what: str, option: str) -> OutputError:
    return OutputError(Worded(f"{out}: {what}; give ", Named("overwrite", True),
                              " to replace it, or another ", Named(option)))  # fmt: skip


def _move_if_absent(temporary: Path, out: Path, option: str) -> None:
    """`temporary` onto `out` only where nothing is there yet (a hard link fails on an
    existing name; a filesystem without links gets a check and a rename)."""
    try:
        os.link(temporary, out)
    except FileExistsError:
        raise _exists(out, "appeared while this run wrote it", option) from None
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
        message = replaced(exc.args[0] if exc.args else str(exc), inner, str(shown))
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
        yield (output := Output(out, out))
    except BaseException:  # what is there is this run's alone (it began empty): none of it stays
        with contextlib.suppress(OSError):
            fs.delete_dir_contents(base, missing_dir_ok=True)
        raise
    names = [
        info.path[len(base.rstrip("/")) + 1 :]
        for info in fs.get_file_info(pafs.FileSelector(base, recursive=True))
        if info.type == pafs.FileType.File
    ]
    write_output(out, MANIFEST, _manifest(verb, names, warnings=output.warnings))
