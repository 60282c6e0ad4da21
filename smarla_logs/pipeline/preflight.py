"""Checks made before any work starts, so that a mistake costs nothing: an output whose name
says it is another kind of file, an output that is a folder where a file goes, and a monitor
and its logs given in each other's places. Each refusal names the setting (`option`: its api
name, `out`, `screenshot`; the command's option: base/words.py) and the way out."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..base.errors import OutputError, SettingsError
from ..base.words import Named, Worded

# What each suffix names, for the message (a file of one of these is never a monitor file).
KINDS = {
    ".npz": "a monitor file",
    ".rrd": "a Rerun recording",
    ".png": "a picture",
    ".mcap": "a log",
    ".csv": "a table",
    ".parquet": "a table",
    ".json": "a JSON document",
    ".html": "a page",
    ".md": "a Markdown page",
    ".zip": "an agent",
}


def check_output_file(
    out: str | Path, suffix: str, *, option: str = "out", strict: bool = True, api_name=None
) -> Path:
    """`out` as a file of `suffix` to (re)write: not a folder, its folder makeable, and its
    suffix `suffix` (strict) or at least none that names another kind of file. `api_name`:
    the api's keyword where it is not `option` (VizResult.screenshot's `png`)."""
    out = Path(out)
    named = Named(option, api_words=api_name)
    if out.is_dir():
        raise OutputError(Worded(f"{out}: is a folder; give a file name for ", named))
    given = out.suffix.lower()
    if given != suffix and (strict or given in KINDS):
        said = KINDS.get(given, f"a {given or 'suffix-less'} file")
        fixed = str(out.with_suffix(suffix))
        api_fixed = None if api_name is None else f"{api_name}={fixed!r}"
        raise OutputError(Worded(
            f"{out}: ", named, f" names {said}, but this writes {KINDS[suffix]}; give ",
            Named(option, fixed, api_words=api_fixed),
        ))  # fmt: skip
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{out}: {parent} exists and is not a folder")
            break
    return out


def _looks_like_logs(path: Path) -> bool:
    return path.suffix.lower() == ".mcap" or path.is_dir()


def check_monitor_first(monitor: str | Path, logs: Sequence[str | Path], *, verb: str) -> None:
    """A SettingsError when the monitor file and the logs were given in each other's places
    (`smarla replay LOGS MONITOR`): the MONITOR argument names logs and a LOGS argument is a
    monitor file."""
    from ..io.storage import is_url
    from ..monitors import is_monitor_file

    if is_url(monitor) or not _looks_like_logs(Path(monitor)):
        return
    swapped = [
        str(path) for path in logs if not is_url(path) and Path(path).is_file()
        and is_monitor_file(path)
    ]  # fmt: skip
    if swapped:
        raise SettingsError(
            f"{monitor}: logs given as the monitor, and {swapped[0]} (a monitor file) among "
            f"the logs: the arguments are swapped; the monitor comes first: "
            f"smarla {verb} {swapped[0]} {monitor} ..."
        )
