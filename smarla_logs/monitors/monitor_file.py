"""The monitor file: an .npz archive of plain arrays and a JSON header, written atomically and
read with nothing trusted before it is checked.

Reading, in order: each member's declared size against MAX_MONITOR_BYTES, each array's npy
header against its member (a shape cannot ask for more memory than the file holds), then the
arrays with allow_pickle=False, the header's types, the checksum (sha256 over header and
arrays), and, when SMARLA_MONITOR_KEY is set, an HMAC-SHA256 signature made with that key: a
file edited and re-checksummed by someone without the key is refused. The arrays themselves are
validated by the classes that use them (forest.py, boosting.py), so no file can crash, hang or
quietly disarm the process.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import tokenize
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..base import bounded_json
from ..base.errors import MonitorError
from ..io.atomic import atomic_write

MONITOR_FORMAT = "smarla-monitor/1"
MAX_MONITOR_BYTES = 1 << 30  # uncompressed, all members; the paper-size monitors are < 64 MiB
KEY_VARIABLE = "SMARLA_MONITOR_KEY"
# Header fields renamed since they were first written (old -> new), so that a file's names are
# the API's and the CLI's; files written before still load under the new names.
RENAMED = {"n_trees": "trees"}

# What a damaged archive can raise inside numpy's and zipfile's readers.
_ARCHIVE_DAMAGE = (
    OSError,
    ValueError,
    EOFError,
    KeyError,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,
    RuntimeError,
    SyntaxError,
    tokenize.TokenError,
    MemoryError,
    RecursionError,
    UnicodeDecodeError,
)


def library_versions() -> dict[str, str]:
    import sklearn

    from .. import __version__

    return {"smarla_logs": __version__, "sklearn": sklearn.__version__, "numpy": np.__version__}


def write_monitor(path: str | Path, header: dict, arrays: dict[str, np.ndarray]) -> None:
    """Writes the archive under a temporary name and renames it into place: a failed write
    (a full disk) leaves the previous file as it was."""
    from .seen_episodes import marked

    header = dict(marked(header), versions=library_versions())
    checksum = checksum_of(header, arrays)
    header["checksum"] = checksum
    key = os.environ.get(KEY_VARIABLE)
    if key:
        header["signature"] = _signature(key, checksum)
    text = np.array(json.dumps(header, sort_keys=True))
    atomic_write(Path(path), lambda stream: np.savez_compressed(stream, header=text, **arrays))


def read_monitor_file(
    path: Path, before_loading: Callable[[dict, dict[str, tuple]], None] | None = None
) -> tuple[dict, dict[str, np.ndarray]]:
    """(header without checksum and signature, arrays), or MonitorError naming the problem.
    `before_loading(header, shapes)` may refuse the file from its header and the arrays'
    shapes (by name, from their npy headers) before any array is read: a ValueError,
    TypeError or KeyError it raises is a malformed file."""
    if not path.is_file():
        raise MonitorError(f"{path}: no such monitor file")
    if not zipfile.is_zipfile(path):
        raise MonitorError(f"{path}: not a smarla monitor file (not an .npz archive)")
    try:
        shapes = _check_sizes(path)
        # allow_pickle=False: an object array (the only way npz can carry code) is refused.
        with np.load(path, allow_pickle=False) as data:
            header = bounded_json.loads(str(data["header"]), max_bytes=MAX_MONITOR_BYTES)
            _check_header(path, header)
            if before_loading is not None:
                try:
                    shapes = {k: v for k, v in shapes.items() if k != "header"}
                    before_loading(current_names(header), shapes)
                except (ValueError, TypeError, KeyError) as exc:
                    raise MonitorError(f"{path}: malformed monitor file ({exc})") from None
            arrays = {name: data[name] for name in data.files}
        arrays.pop("header")
    except MonitorError:
        raise
    except _ARCHIVE_DAMAGE as exc:
        raise MonitorError(f"{path}: not a smarla monitor file ({_describe(exc)})") from None
    expected = header.pop("checksum", None)
    signature = header.pop("signature", None)
    if not isinstance(expected, str) or checksum_of(header, arrays) != expected:
        raise MonitorError(f"{path}: checksum mismatch: the monitor file was modified")
    key = os.environ.get(KEY_VARIABLE)
    if key and not (
        isinstance(signature, str) and hmac.compare_digest(signature, _signature(key, expected))
    ):
        raise MonitorError(
            f"{path}: not signed with the key in {KEY_VARIABLE} (forged, or written without "
            "it); refused"
        )
    if not isinstance(header.get("info"), dict) or not isinstance(header.get("n_features"), int):
        raise MonitorError(f"{path}: malformed monitor file (header lacks info or n_features)")
    from .seen_episodes import check_record

    try:
        check_record(header)  # the training-episode guard's record: never empty or dropped
        return current_names(header), arrays
    except ValueError as exc:
        raise MonitorError(f"{path}: malformed monitor file ({exc})") from None


def current_names(header: dict) -> dict:
    """The header (a copy) with its info and params records under today's names (RENAMED):
    every reader, a plug-in's from_file too, sees one vocabulary whenever its file was written."""
    header = dict(header)
    for part in ("info", "params"):
        record = header.get(part)
        if not isinstance(record, dict) or not set(record) & set(RENAMED):
            continue
        record = dict(record)
        for old, new in RENAMED.items():
            if old in record:
                if new in record:
                    raise ValueError(f"its {part} holds both {old!r} and {new!r}")
                record[new] = record.pop(old)
        header[part] = record
    return header


def _check_header(path: Path, header) -> None:
    if not isinstance(header, dict):
        raise MonitorError(f"{path}: malformed monitor file (the header is not an object)")
    if header.get("format") != MONITOR_FORMAT:
        raise MonitorError(f"{path}: unknown monitor format {header.get('format')!r}")


def version_note(header: dict) -> str:
    """Which libraries wrote the file against which read it, for errors about its layout."""
    written = header.get("versions") or {}
    here = library_versions()
    return (
        f"written with scikit-learn {written.get('sklearn', '?')} / numpy "
        f"{written.get('numpy', '?')}, read with {here['sklearn']} / {here['numpy']}; "
        "retrain the monitor with this installation"
    )


def checksum_of(header: dict, arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256(json.dumps(header, sort_keys=True).encode())
    for name in sorted(arrays):
        array = arrays[name]
        # Structured arrays (tree nodes) are hashed field by field: their padding bytes are
        # not data and need not survive a save/load round trip.
        for part in [array[name_] for name_ in array.dtype.names] if array.dtype.names else [array]:
            part = np.ascontiguousarray(part)
            digest.update(name.encode())
            digest.update(part.dtype.str.encode())
            digest.update(str(part.shape).encode())
            digest.update(part.tobytes())
    return digest.hexdigest()


def _signature(key: str, checksum: str) -> str:
    return hmac.new(key.encode(), checksum.encode(), hashlib.sha256).hexdigest()


def _check_sizes(path: Path) -> dict[str, tuple]:
    """Refuses an archive whose members declare more than MAX_MONITOR_BYTES, or an array whose
    npy header asks for more bytes than its member holds, before anything is decompressed.
    Returns each array's shape by name."""
    with zipfile.ZipFile(path) as archive:
        members = archive.infolist()
        total = sum(member.file_size for member in members)
        if total > MAX_MONITOR_BYTES:
            raise MonitorError(
                f"{path}: the archive declares {total} bytes, over the "
                f"{MAX_MONITOR_BYTES >> 20} MiB a monitor may take; refused"
            )
        shapes = {}
        for member in members:
            with archive.open(member) as stream:
                version = np.lib.format.read_magic(stream)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(stream)
                elif version == (2, 0):
                    shape, _, dtype = np.lib.format.read_array_header_2_0(stream)
                else:  # numpy writes 1.0 for every array a monitor holds
                    raise MonitorError(f"{path}: array {member.filename} has npy version {version}")
            needed = int(np.prod(shape, dtype=object)) * dtype.itemsize
            if needed > member.file_size:
                raise MonitorError(
                    f"{path}: array {member.filename} claims shape {shape}, more than its "
                    f"{member.file_size} bytes; refused"
                )
            shapes[member.filename.removesuffix(".npy")] = tuple(shape)
    return shapes


def _describe(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


__all__ = ["MONITOR_FORMAT", "read_monitor_file", "version_note", "write_monitor"]


class LayoutError(ValueError):
    """Tree arrays stored in another library version's layout."""
