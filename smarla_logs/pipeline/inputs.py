"""Logs and monitors as the verbs open them: paths or a corpus, a file or a monitor."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ..base.errors import CorpusError
from ..base.words import Named, Worded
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


def seen_in_training(train: Corpus, test: Corpus, allow: bool, *, names=("train", "logs")):
    """The test episodes that are episodes of `train` (a fit on it sees them), refused unless
    `allow`: a TrainingEpisodesError saying that the training logs given hold the test
    episodes (never that the monitor saw them: it may not have). `names`: the caller's names
    of the two, its parameters (shown as options by the CLI) or a case's folders."""
    import numpy as np

    from ..monitors import ALLOW, TrainingEpisodesError, seen_in

    seen = seen_in(train, test)
    if not seen.count or allow:
        return seen
    same = seen.count == seen.total or seen_in(test, train).count == train.n_episodes
    first = int(np.flatnonzero(seen.mask)[0])
    found = f"(by content; episode {seen.ids[first]} is the first)"
    if not all(name.isidentifier() for name in names):  # a case's train/ and test/ folders
        train_dir, test_dir = names
        allowing = [] if same else ["; or pass ", ALLOW, " to report them, marked"]
        raise TrainingEpisodesError(
            Worded(
                f"{test_dir}: {seen.count} of its {seen.total} episodes are episodes of "
                f"{train_dir} {found}: a case's test logs are episodes apart from its training "
                "logs",
                *allowing,
            )
        )
    train_name, test_name = Named(names[0]), Named(names[1])
    files = sorted({train.files[i] for i in train.file_index})
    given = files[0] + (f" (and {len(files) - 1} more)" if len(files) > 1 else "")
    if same:
        raise TrainingEpisodesError(
            Worded(
                train_name,
                f" {given}: these are the test episodes given as ",
                test_name,
                f" ({seen.count} of its {seen.total} episodes); ",
                train_name,
                " takes the training logs, apart from the test logs",
            )
        )
    raise TrainingEpisodesError(
        Worded(
            f"{seen.files[first]}: {seen.count} of the {seen.total} episodes of ",
            test_name,
            " are also in ",
            train_name,
            f" {given} {found}: fitting on them and judging on "
            "them is no test; give test logs apart from the training logs, or pass ",
            ALLOW,
            " to report them, marked",
        )
    )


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
