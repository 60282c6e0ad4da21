"""A Minari dataset written whole or not at all: built under a staging root inside the datasets
root (a hidden folder, which Minari's listing skips: the same filesystem even where the root is
a mount point, as a folder beside it need not be), then renamed into place. A full disk, a
read-only folder or a kill during the write leaves no dataset under its id (a 0-episode dataset
there blocked every retry), only a staging folder that the next export removes once its process
is gone.

HDF5 writing into a full disk fails deep in C: a RuntimeError, pages of ignored errors from
h5py's destructors, or a segfault (exit 139). So the free space the dataset needs is checked
first, and the write itself runs in a forked child (isolated(): no import cost, the buffers
shared copy-on-write) whose crash or error becomes one line naming the dataset's folder, and
which dies with its parent (a SIGKILL of the export leaves no writer running on).
"""

from __future__ import annotations

import contextlib
import faulthandler
import json
import os
import shutil
import signal
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

from smarla_logs.base.errors import RecordingError
from smarla_logs.io.backends import die_with_parent
from smarla_logs.io.staged_outputs import replace_folder

STAGING_PREFIX = ".smarla-export-"
_VARIABLE = "MINARI_DATASETS_PATH"
OVERHEAD_BYTES = 1 << 20  # HDF5's own structures and the metadata, beyond the arrays


def datasets_root() -> Path:
    from minari.storage import get_dataset_path

    return Path(get_dataset_path())


@contextlib.contextmanager
def staged(
    dataset_id: str, folder: Path, needed_bytes: int, *, overwrite: bool = False
) -> Iterator[None]:
    """Within it, Minari writes `dataset_id` under a fresh staging root; on leaving it the
    dataset's folder is renamed to `folder` (its final place), or on any failure the staging
    root is removed and the error said in one line naming `folder`."""
    root = datasets_root()  # made if missing (minari's get_dataset_path)
    remove_stale_staging(root, restore_into=root)
    remove_stale_staging(root.parent)  # where earlier versions staged
    _check_space(root, needed_bytes, folder)
    # Inside the root: a rename from beside it crossed devices where the root is a mount
    # point ("Invalid cross-device link" with room to spare).
    staging = root / f"{STAGING_PREFIX}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    before = os.environ.get(_VARIABLE)
    try:
        try:
            staging.mkdir()
            os.environ[_VARIABLE] = str(staging)
            yield
        finally:
            _restore(before)
        _move_into_place(staging, root, dataset_id, folder, overwrite=overwrite)
    except OSError as exc:
        raise RecordingError(f"{folder}: the dataset cannot be written ({_reason(exc)})") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def isolated(work: Callable[[], None], folder: Path, dataset_id: str) -> None:
    """work() in a forked child, its stderr discarded: a ValueError (Minari refusing the
    data) is RecordingError "ID: ..."; a write error or a crash is RecordingError "FOLDER:
    the dataset cannot be written (...)"."""
    reader, writer = os.pipe()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # the child: never returns, never runs the parent's exit handlers
        code = 0
        try:
            die_with_parent(parent)  # a killed export takes its writer (and the lock it shares)
            os.close(reader)
            faulthandler.disable()  # a crash here is reported by the parent, in one line
            quiet = os.open(os.devnull, os.O_WRONLY)
            os.dup2(quiet, 2)
            work()
        except BaseException as exc:
            code = 1
            said = {"refused": isinstance(exc, ValueError), "reason": _reason(exc)}
            with contextlib.suppress(BaseException):
                os.write(writer, json.dumps(said).encode()[:60000])
        os._exit(code)
    os.close(writer)
    try:
        with os.fdopen(reader, "rb") as stream:
            report = stream.read()
        _, status = os.waitpid(pid, 0)
    except BaseException:  # Ctrl-C: the child goes too
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        raise
    if os.WIFSIGNALED(status):
        name = signal.Signals(os.WTERMSIG(status)).name
        raise RecordingError(
            f"{folder}: the dataset cannot be written (the HDF5 writer died of {name}; "
            f"{_space_hint(folder)})"
        )
    if os.WEXITSTATUS(status) != 0:
        said = json.loads(report or b'{"refused": false, "reason": "the writer failed"}')
        if said["refused"]:
            raise RecordingError(f"{dataset_id}: {said['reason']}")
        raise RecordingError(f"{folder}: the dataset cannot be written ({said['reason']})")


def _space_hint(folder: Path) -> str:
    for path in (folder, *folder.parents):
        if path.exists():
            stats = os.statvfs(path)
            return f"{stats.f_bavail * stats.f_frsize / 1e6:.1f} MB free there"
    return "a full disk?"


def _restore(before: str | None) -> None:
    if before is None:
        os.environ.pop(_VARIABLE, None)
    else:
        os.environ[_VARIABLE] = before


def _move_into_place(
    staging: Path, root: Path, dataset_id: str, folder: Path, *, overwrite: bool
) -> None:
    built = staging / dataset_id
    folder.parent.mkdir(parents=True, exist_ok=True)
    namespace = Path(dataset_id).parent
    if str(namespace) != ".":  # the namespace's own record, where the root has none yet
        record = staging / namespace / "namespace_metadata.json"
        target = root / namespace / "namespace_metadata.json"
        if record.is_file() and not target.exists():
            shutil.copyfile(record, target)
    if not folder.exists():
        os.rename(built, folder)
    elif overwrite:
        replace_folder(built, folder)
    else:
        raise RecordingError(f"{dataset_id}: a local Minari dataset of that id exists already")


def _check_space(parent: Path, needed_bytes: int, folder: Path) -> None:
    stats = os.statvfs(parent)
    free = stats.f_bavail * stats.f_frsize
    needed = needed_bytes + OVERHEAD_BYTES
    if free < needed:
        raise RecordingError(
            f"{folder}: the dataset needs about {needed / 1e6:.1f} MB, {parent} has "
            f"{free / 1e6:.1f} MB free (No space left on device)"
        )


def remove_stale_staging(parent: Path, *, restore_into: Path | None = None) -> list[Path]:
    """Staging folders of exports whose process is gone (killed): removed. A dataset such an
    export had moved aside (replace_folder's DATASET.old, where there is no rename-exchange)
    and not yet replaced is first moved back under `restore_into` (the datasets root): a kill
    between the two renames must not lose the earlier dataset."""
    removed = []
    for path in parent.glob(f"{STAGING_PREFIX}*"):
        pid = path.name.removeprefix(STAGING_PREFIX).split("-")[0]
        if pid.isdigit() and not _alive(int(pid)):
            if restore_into is not None:
                _restore_moved_aside(path, restore_into)
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


def _restore_moved_aside(staging: Path, root: Path) -> None:
    """Each DATASET.old under a dead export's `staging` moved back to root/DATASET, where
    nothing took its place."""
    for old in sorted(staging.rglob("*.old")):
        if not old.is_dir():
            continue
        target = root / old.relative_to(staging).with_name(old.name.removesuffix(".old"))
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            os.rename(old, target)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def _reason(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    if isinstance(exc, ValueError):
        return str(exc)
    text = str(exc)
    if "errno = 28" in text:
        return os.strerror(28)
    if "errno = 30" in text:
        return os.strerror(30)
    return text.splitlines()[0][:120] if text else type(exc).__name__
