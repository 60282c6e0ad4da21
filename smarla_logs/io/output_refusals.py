"""Which folder an output may take, before any work: the refusals of staged_outputs.

An output folder is this tool's own where every file in it (hidden ones, those in sub-folders)
is one its manifest (`.smarla-output.json`) lists: only such a folder may be replaced, and only
with overwrite. One holding any other file is refused even with overwrite, naming the files,
and never with advice that would delete them; so is the working folder, one above it, the home
folder, and a folder holding one of the command's inputs, compared after file:// URLs, links
and mount points are resolved (a folder is the same folder by its device and inode however it
is reached). A store's URL (s3://, gs://...) is judged by its listing and manifest.

Each refusal names the output's setting by its api name (`option`: `out`, viz's `pictures`)
and overwrite, as Named parts (base/words.py): the api's words `overwrite=True`, the command's
`--overwrite`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path

from ..base.errors import OutputError
from ..base.words import Named, Worded
from . import storage

MANIFEST = ".smarla-output.json"
LOCK_SUFFIX = ".smarla.lock"  # beside: .NAME.smarla.lock; inside: OUT/.smarla.lock
STAGING_INFIX = ".smarla-"  # beside: .NAME.smarla-PID.partial; inside: OUT/.smarla-PID.partial
STAGING_ENDS = (".partial", ".old")


def check_output_folder(
    out: str | Path, *, overwrite: bool, option: str = "out", inputs: Sequence = ()
) -> None:
    """The refusals of an output folder (or URL: a file:// one as the folder it names), before
    any work: a file where a folder goes; with or without overwrite, a folder that holds
    anything and is the working folder, one above it or the home folder, or holds one of
    this command's `inputs` (compared after URLs, links and mount points are resolved, a
    folder's logs each), or holds any file its manifest does not list (the user's: named,
    never deleted); without overwrite, this tool's own earlier output too."""
    folder = storage.local_path(str(out)) if storage.is_url(out) else Path(out)
    if folder is None:
        _check_store(str(out), overwrite=overwrite, option=option, inputs=inputs)
        return
    if folder.exists() and not folder.is_dir():
        raise not_a_folder(out, option)
    held = held_entries(folder)
    if not held:
        return
    if _working_or_home(folder):
        raise OutputError(Worded(f"{out}: is the working folder, one above it or the home folder",
                                 _deletes(overwrite, " whole"), ": give a folder of its own for ",
                                 Named(option)))  # fmt: skip
    given = _input_inside(folder, inputs)
    if given is not None:
        raise _holds_input(out, given, overwrite, option)
    manifest = read_manifest(folder)
    _refuse_foreign(out, *_foreign(folder, manifest), option=option)
    if not overwrite:
        raise _earlier_output(out, _earlier(manifest, held), option)


def _deletes(overwrite: bool, how: str = "") -> Worded | str:
    """What overwrite would do to a folder it may not replace, where it was given."""
    return Worded("; ", Named("overwrite", True), f" would delete it{how}") if overwrite else ""


def not_a_folder(out, option: str) -> OutputError:
    """An output folder's name taken by something else (a file)."""
    return OutputError(
        Worded(f"{out}: exists and is not a folder; give a folder for ", Named(option))
    )


def _holds_input(out, given: str, overwrite: bool, option: str) -> OutputError:
    return OutputError(Worded(f"{out}: holds {given}, an input of this command",
                              _deletes(overwrite), ": give another ", Named(option)))  # fmt: skip


def _earlier_output(out, held: str, option: str) -> OutputError:
    return OutputError(Worded(f"{out}: {held}; give ", Named("overwrite", True),
                              " to replace it, or another ", Named(option)))  # fmt: skip


def _refuse_foreign(out, foreign: list[str], capped: bool, *, option: str) -> None:
    """The refusal of a folder holding files this tool did not write (`foreign`, the first
    of them where `capped`): named, and never an option that would delete them."""
    if not foreign:
        return
    more = len(foreign) - 3
    shown = ", ".join(foreign[:3])
    if more > 0 or capped:
        shown += f" and {'at least ' if capped else ''}{max(more, 0)} more"
    raise OutputError(Worded(f"{out}: holds files smarla did not write ({shown}); move them or "
                             "choose another ", Named(option)))  # fmt: skip


def _earlier(manifest: dict | None, held: list[str]) -> str:
    """What a folder holds that overwrite may replace: an earlier output, or empty folders."""
    if manifest is not None:
        return f"holds the results of an earlier `{manifest.get('written_by', 'smarla')}`"
    return f"holds empty folders ({', '.join(held[:3])}{' and more' if len(held) > 3 else ''})"


_FOREIGN_CAP = 1000  # the files a refusal counts before it stops looking


def _foreign(folder: Path, manifest: dict | None) -> tuple[list[str], bool]:
    """(the entries under `folder` that `manifest` does not list, sorted; whether there may be
    more): files, links, anything but a folder, hidden ones included; a folder counts by what
    it holds, one that cannot be listed as itself. Not counted: the manifest (a valid one) and
    staged_outputs' lock and staging folders at the top."""
    listed = _listed(manifest)
    found: list[str] = []

    def unlistable(exc: OSError) -> None:
        found.append(Path(exc.filename).relative_to(folder).as_posix() + "/")

    for depth, (root, folders, files) in enumerate(os.walk(folder, onerror=unlistable)):
        names = files + [name for name in folders if os.path.islink(os.path.join(root, name))]
        if depth == 0:  # os.walk gives the top first
            folders[:] = [name for name in folders if not own_entry(name)]
            names = [name for name in names if not own_entry(name)]
        folders.sort()  # the first found, where there are too many to count, the first by name
        names.sort()
        for name in names:
            relative = Path(root, name).relative_to(folder).as_posix()
            if relative not in listed:
                found.append(relative)
                if len(found) >= _FOREIGN_CAP:
                    return sorted(found), True
    return sorted(found), False


def _listed(manifest: dict | None) -> set[str]:
    """The files a manifest says its run wrote (none for no manifest, or a malformed one)."""
    files = (manifest or {}).get("files")
    if not isinstance(files, list):
        return set()
    return {name for name in files if isinstance(name, str)} | {MANIFEST}


def _key(path: Path | str) -> tuple[int, int] | None:
    """What identifies a folder however it is reached (a link, a bind mount): device, inode."""
    try:
        stat = os.stat(path)
    except (OSError, ValueError):
        return None
    return stat.st_dev, stat.st_ino


def _working_or_home(folder: Path) -> bool:
    """Whether `folder` is the working folder, one above it or the home folder."""
    key = _key(folder)
    try:
        here = Path(os.path.realpath(Path.cwd()))
        home = [Path.home()]
    except (OSError, RuntimeError):  # no working folder left, no home
        here, home = None, []
    return key is not None and any(
        _key(path) == key for path in [*([here, *here.parents] if here else []), *home]
    )


_LOGS_OF_A_FOLDER = ("*.mcap", "*/*.mcap", "*/*/*.mcap")  # LOGS, and analyse's CASE/train


def _input_inside(folder: Path, inputs: Sequence) -> str | None:
    """The first of `inputs` (a file, a folder and each log in it, a file:// URL) that is
    `folder` or under it once links and mount points are resolved (it is the same folder
    as one the input's real path passes through), as it was given; None where none is."""
    key = _key(folder)
    if key is None:
        return None
    passed: set[Path] = set()  # folders on some input's real path that are not `folder`
    for shown, path in _input_files(inputs):
        real = Path(os.path.realpath(path))
        for above in (real, *real.parents):
            if above in passed:
                break  # it and the folders above it were looked at
            if _key(above) == key:
                return shown if real == Path(os.path.abspath(path)) else f"{shown} ({real})"
            passed.add(above)
    return None


def _input_files(inputs: Sequence) -> Iterator[tuple[str, Path]]:
    """(as given, local path) of each input that is there: a file:// URL as the path it names
    (another URL is not here), a folder and the logs in it (two levels down: analyse's)."""
    for given in inputs:
        if not isinstance(given, str | Path):
            continue
        local = storage.local_path(given) if storage.is_url(given) else Path(given)
        if local is None or not os.path.lexists(local):
            continue
        yield str(given), local
        if local.is_dir():
            for pattern in _LOGS_OF_A_FOLDER:
                for path in sorted(local.glob(pattern)):
                    name = path.relative_to(local).as_posix()
                    shown = str(given).rstrip("/") + "/" + name if storage.is_url(given) else None
                    yield shown or str(Path(given) / name), path


def _check_store(url: str, *, overwrite: bool, option: str, inputs: Sequence) -> None:
    """check_output_folder for a URL of a store (s3://, gs://...): the same refusals, its
    listing and manifest read through its filesystem."""
    import pyarrow.fs as pafs

    fs, base = storage.filesystem(url)
    try:
        if fs.get_file_info(base).type == pafs.FileType.File:
            raise not_a_folder(url, option)
        held = fs.get_file_info(pafs.FileSelector(base, recursive=True, allow_not_found=True))
    except OSError as exc:
        raise OutputError(f"{url}: cannot be read ({exc})") from None
    if not held:
        return
    given = _url_inside(url, inputs)
    if given is not None:
        raise _holds_input(url, given, overwrite, option)
    manifest = _store_manifest(fs, base)
    listed = _listed(manifest)
    files = [info.path[len(base.rstrip("/")) + 1 :] for info in held
             if info.type != pafs.FileType.Directory]  # fmt: skip
    foreign = sorted(name for name in files if name not in listed)
    _refuse_foreign(url, foreign, False, option=option)
    if not overwrite:
        names = sorted(info.base_name for info in held)
        raise _earlier_output(url, _earlier(manifest, names), option)


def _store_manifest(fs, base: str) -> dict | None:
    from ..base.bounded_json import loads

    try:
        with fs.open_input_stream(base.rstrip("/") + "/" + MANIFEST) as stream:
            document = loads(stream.read(16 << 20).decode(), max_bytes=16 << 20)
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return document if isinstance(document, dict) else None


def _url_inside(url: str, inputs: Sequence) -> str | None:
    """The first of `inputs` that is a URL at or under `url` (the same scheme and host)."""
    from posixpath import normpath
    from urllib.parse import urlsplit

    def parts(text: str) -> tuple[str, str, str]:
        split = urlsplit(text)
        return split.scheme.lower(), split.netloc, normpath("/" + split.path.lstrip("/"))

    scheme, host, path = parts(url)
    for given in inputs:
        if isinstance(given, str) and storage.is_url(given):
            their_scheme, their_host, their_path = parts(given)
            under = their_path == path or their_path.startswith(path.rstrip("/") + "/")
            if (their_scheme, their_host) == (scheme, host) and under:
                return given
    return None


def read_manifest(folder: Path) -> dict | None:
    """The folder's manifest, or None where it has none (or an unreadable one)."""
    from ..base.bounded_json import loads

    try:
        document = loads((Path(folder) / MANIFEST).read_text(), max_bytes=16 << 20)
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return document if isinstance(document, dict) else None


def held_entries(out: Path) -> list[str]:
    """What `out` holds, but staged_outputs' own lock and staging folders."""
    if not out.is_dir():
        return []
    return sorted(entry.name for entry in out.iterdir() if not own_entry(entry.name))


def own_entry(name: str) -> bool:
    """A lock or a staging folder of staged_outputs', inside an output."""
    staging = name.startswith(STAGING_INFIX) and name.endswith(STAGING_ENDS)
    return staging or name == LOCK_SUFFIX
