"""Logs and results by URL: s3://, gs://, hdfs://, file:// (pyarrow's filesystems), and any
other scheme fsspec knows when it is installed. Plain paths stay plain paths.

A remote log is fetched once into the local cache (named by its URL, size and mtime) and read
from there: the reader maps files into memory and walks them record by record, which object
stores do not serve well. Results are written locally and copied up whole.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

from ..base.errors import LogFormatError, OutputError, SmarlaError

_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


def is_url(text: str | Path) -> bool:
    return isinstance(text, str) and bool(_SCHEME.match(text))


def filesystem(url: str):
    """(pyarrow FileSystem, path inside it) for a URL."""
    import pyarrow.fs as pafs

    try:
        return pafs.FileSystem.from_uri(url)
    except ValueError:  # pyarrow's ArrowInvalid: a scheme it does not know
        pass
    except OSError as exc:
        raise SmarlaError(f"{url}: cannot reach it ({exc})") from None
    try:
        import fsspec
    except ImportError:
        raise SmarlaError(
            f"{url}: pyarrow does not know this URL scheme, and fsspec (which may) is not installed"
        ) from None
    try:
        fs, path = fsspec.core.url_to_fs(url)
    except (ValueError, ImportError) as exc:
        raise SmarlaError(f"{url}: unsupported URL ({exc})") from None
    return pafs.PyFileSystem(pafs.FSSpecHandler(fs)), path


def local_path(url: str) -> Path | None:
    """The local path a file:// (or local://) URL names, where its filesystem writes it; None
    for any other URL (no other scheme's filesystem is opened: that may reach a network)."""
    import pyarrow.fs as pafs

    if url.split("://", 1)[0].lower() not in ("file", "local"):
        return None
    try:
        fs, path = filesystem(url)
    except SmarlaError:
        return None
    inner = getattr(getattr(fs, "handler", None), "fs", None)  # fsspec's, for file://HOST/...
    if isinstance(fs, pafs.LocalFileSystem) or "file" in _protocols(inner):
        return Path(path)
    return None


def _protocols(fs) -> tuple:
    protocol = getattr(fs, "protocol", ())
    return (protocol,) if isinstance(protocol, str) else tuple(protocol)


def _join(url: str, name: str) -> str:
    return url.rstrip("/") + "/" + name


def list_logs(url: str) -> list[str]:
    """The URL itself if it names a file, its *.mcap files (sorted) if a folder."""
    import pyarrow.fs as pafs

    fs, path = filesystem(url)
    info = fs.get_file_info(path)
    if info.type == pafs.FileType.File:
        return [url]
    if info.type != pafs.FileType.Directory:
        raise LogFormatError(f"{url}: no such file or folder")
    entries = fs.get_file_info(pafs.FileSelector(path, recursive=False))
    names = sorted(
        e.base_name for e in entries if e.type == pafs.FileType.File and e.path.endswith(".mcap")
    )
    return [_join(url, name) for name in names]


def fetch(url: str, cache: Path) -> Path:
    """A local copy of the file at `url` (file:// URLs are read in place)."""
    import pyarrow.fs as pafs

    fs, path = filesystem(url)
    if isinstance(fs, pafs.LocalFileSystem):
        return Path(path)
    info = fs.get_file_info(path)
    if info.type != pafs.FileType.File:
        raise LogFormatError(f"{url}: no such file")
    stamp = f"{url}|{info.size}|{info.mtime_ns}"
    local = cache / f"{hashlib.sha256(stamp.encode()).hexdigest()[:32]}.mcap"
    if local.is_file() and local.stat().st_size == info.size:
        return local
    cache.mkdir(parents=True, exist_ok=True)
    partial = local.with_suffix(f".part{os.getpid()}")
    try:
        with fs.open_input_stream(path) as source, open(partial, "wb") as target:
            while block := source.read(1 << 22):
                target.write(block)
        os.replace(partial, local)
    except OSError as exc:
        partial.unlink(missing_ok=True)
        raise LogFormatError(f"{url}: cannot fetch it ({exc})") from None
    return local


def upload(local: Path, url: str) -> None:
    """Copies a local file or folder to `url` (replacing what is there under the same names)."""
    import pyarrow.fs as pafs

    fs, path = filesystem(url)
    try:
        if local.is_dir():
            fs.create_dir(path, recursive=True)
            pafs.copy_files(str(local), path, destination_filesystem=fs)
        else:
            parent = path.rsplit("/", 1)[0]
            if parent and parent != path:
                fs.create_dir(parent, recursive=True)
            pafs.copy_files(str(local), path, destination_filesystem=fs)
    except OSError as exc:
        raise OutputError(f"{url}: cannot write it ({exc})") from None
