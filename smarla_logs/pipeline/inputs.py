"""Logs and monitors as the verbs open them: paths or a corpus, a file or a monitor."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ..corpus import Corpus, load_corpus
from ..errors import CorpusError
from ..monitors import Monitor, is_monitor_file, load_monitor

Logs = Sequence[str | Path] | Corpus
Warn = Callable[[str], None]


def as_corpus(logs: Logs, allow_mixed_agents: bool = False) -> Corpus:
    if isinstance(logs, Corpus):
        return logs
    return load_corpus(list(logs), allow_mixed_agents=allow_mixed_agents)


def as_monitor(monitor: Monitor | str | Path) -> Monitor:
    """A monitor (of any model) or the path of its file."""
    return load_monitor(monitor) if isinstance(monitor, str | Path) else monitor


def read_logs(logs: Sequence[str | Path], *, check: bool = False) -> list[tuple]:
    """(path, metadata, columns, recovery report) per log file under `logs`; check=True reads
    each file itself (the cache would answer for what the file was)."""
    from ..corpus import expand_paths, read_columns

    files = expand_paths(logs)
    if not files:
        raise CorpusError("no .mcap logs found in the given paths")
    return [(str(path), *read_columns(path, use_cache=not check)) for path in files]


def split_monitor_files(paths: Sequence[str | Path]) -> tuple[list[str], list[str]]:
    """(monitor files, the rest: logs) of `paths`: a monitor file is an .npz archive."""
    monitors = [str(path) for path in paths if is_monitor_file(path)]
    return monitors, [str(path) for path in paths if str(path) not in monitors]
