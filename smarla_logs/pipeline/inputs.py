"""Logs and monitors as the verbs open them: paths or a corpus, a file or a monitor."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ..base.errors import CorpusError
from ..corpus import Corpus, load_corpus
from ..monitors import Monitor, is_monitor_file, load_monitor

Logs = Sequence[str | Path] | Corpus
Warn = Callable[[str], None]


def as_corpus(
    logs: Logs,
    allow_mixed_agents: bool = False,
    *,
    max_steps: int | None = None,
    seed: int = 0,
) -> Corpus:
    """The logs as a corpus; with `max_steps`, an episode-stratified sample of them where
    they hold more steps (read without the rest: corpus.load_corpus)."""
    if isinstance(logs, Corpus):
        return logs.within(max_steps, seed)
    return load_corpus(
        list(logs), allow_mixed_agents=allow_mixed_agents, max_steps=max_steps, seed=seed
    )


def as_monitor(monitor: Monitor | str | Path) -> Monitor:
    """A monitor (of any model) or the path of its file."""
    return load_monitor(monitor) if isinstance(monitor, str | Path) else monitor


def monitor_for(monitor: Monitor | str | Path, logs: Logs, verb: str) -> Monitor:
    """as_monitor, after refusing a monitor and logs given in each other's places."""
    from .preflight import check_monitor_first

    if isinstance(monitor, str | Path) and not isinstance(logs, Corpus):
        check_monitor_first(monitor, list(logs), verb=verb)
    return as_monitor(monitor)


def open_monitor(monitor: str | Path, logs: Sequence[str | Path], *, verb: str) -> Monitor:
    """The monitor file a command is given before its LOGS (swapped arguments refused)."""
    return monitor_for(monitor, logs, verb)


def seen_episodes(monitor: Monitor, corpus: Corpus, allow: bool, verb: str):
    """The episodes of `corpus` the monitor was fitted or calibrated on (by content), or
    their refusal as test results unless `allow` (monitors.seen_episodes)."""
    from ..monitors import refuse_seen, seen_by

    return refuse_seen(seen_by(monitor.info, corpus), allow, verb=verb)


def seen_in_training(train: Corpus, test: Corpus, allow: bool, verb: str = "the comparison"):
    """The test episodes that are episodes of `train` (a fit on it sees them), refused unless
    `allow`."""
    from ..monitors import refuse_seen, seen_in

    return refuse_seen(seen_in(train, test), allow, verb=verb)


def input_paths(logs: Logs, *more) -> list[str]:
    """The paths a verb reads (its logs, and a monitor given by path): what an --overwrite
    of its output must not delete."""
    paths = [] if isinstance(logs, Corpus) else [str(path) for path in logs]
    return paths + [str(path) for path in more if isinstance(path, str | Path)]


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
