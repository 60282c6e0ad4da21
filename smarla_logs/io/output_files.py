"""The one writer of replay's files (risk.parquet, risk.csv, decisions.csv, risk/ partitions):
under an output folder or a URL, each file whole or not at all, and one error where one cannot
be written. Replay in one process and each task of a replay by file write through it."""

from __future__ import annotations

from pathlib import Path

from ..base.errors import OutputError
from . import storage
from .atomic import atomic_write


def write_output(out: str | Path, name: str, data: bytes) -> None:
    """`name` (a path relative to `out`) under `out`; a folder's file goes through
    atomic.replacing (temporary beside, synced, renamed), a URL's is written beside and moved."""
    try:
        if storage.is_url(out):
            _write_url(str(out), name, data)
        else:
            atomic_write(Path(out) / name, lambda stream: stream.write(data))
    except OSError as exc:
        raise OutputError(f"{out}: cannot write results ({name}: {exc.strerror or exc})") from None


def _write_url(out: str, name: str, data: bytes) -> None:
    fs, base = storage.filesystem(out)
    path = base.rstrip("/") + "/" + name
    temporary = path + ".partial"
    fs.create_dir(path.rsplit("/", 1)[0], recursive=True)
    with fs.open_output_stream(temporary) as stream:
        stream.write(data)
    fs.move(temporary, path)


def location(out: str | Path, name: str) -> tuple[object, str]:
    """(pyarrow filesystem, path) of `name` under `out`, a folder or a URL (for reading back)."""
    import pyarrow.fs as pafs

    if storage.is_url(out):
        fs, base = storage.filesystem(str(out))
        return fs, base.rstrip("/") + "/" + name
    return pafs.LocalFileSystem(), str(Path(out) / name)
