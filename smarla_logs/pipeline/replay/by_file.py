"""Replay by file: one task per log, each writing its own risk partition.

What `smarla replay` does on a backend. Episodes are independent under a monitor, so a log
replayed alone gives the rows it gives inside the whole corpus; the decisions come back to the
caller, which checks what spans files (duplicate episode ids, mixed agents) and sums up.
`out` may be a folder or a URL; the partitions are written by the tasks themselves, so on a
cluster `out` must be reachable from every node (a shared folder or a URL).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from ...base.errors import CorpusError
from ...corpus import check_same_rule, combine, expand_paths, read_columns
from ...io.output_files import location, write_output
from ...logformat import LostEpisode

if TYPE_CHECKING:
    from ...monitors import SeenEpisodes

RISK_FOLDER = "risk"


@dataclass
class FileReplay:
    """What one task sends back (the risk rows stay in their partition)."""

    decisions: pd.DataFrame
    partition: str
    steps: int
    unseen_steps: int
    agent_sha256: str
    lost: list[tuple[str, LostEpisode]] = field(default_factory=list)
    # Its episodes the monitor was fitted or calibrated on, by content: found by the task,
    # which has the log's columns in memory, so the caller never reads a log to find them.
    seen: SeenEpisodes | None = None
    safety_rule: str = ""  # its log's: logs of two rules are refused together
    reports: list = field(default_factory=list)  # its log's recovery report: what it lost


def partition_name(index: int, log: str | Path) -> str:
    stem = Path(str(log).rstrip("/").rsplit("/", 1)[-1]).stem
    return f"{index:05d}-{stem}.parquet"


def _replay_file_task(monitor, item: tuple) -> FileReplay:
    from ...monitors import seen_by
    from .frames import replay_corpus

    index, log, out, threshold, lag, alarm_on_unseen, rule = item
    corpus = combine([log], [read_columns(log)], allow_mixed_agents=True)
    monitor.check_fits(corpus)
    seen = seen_by(monitor.info, corpus)
    risk, decisions, unseen = replay_corpus(
        monitor, corpus, seen=seen, threshold=threshold, lag=lag,
        alarm_on_unseen=alarm_on_unseen, rule=rule,
    )  # fmt: skip
    buffer = io.BytesIO()
    risk.to_parquet(buffer, index=False)
    name = f"{RISK_FOLDER}/{partition_name(index, log)}"
    write_output(out, name, buffer.getvalue())
    return FileReplay(
        decisions, name, corpus.n_steps, unseen, corpus.metadata[0].agent_sha256, corpus.lost(),
        seen, safety_rule=corpus.metadata[0].safety_rule, reports=corpus.reports,
    )  # fmt: skip


def replay_files(
    monitor,
    logs,
    out: str | Path,
    backend,
    *,
    threshold=0.5,
    lag=False,
    alarm_on_unseen=False,
    rule=None,
):
    """Per-file replay of `logs` (paths, folders or URLs) on `backend`: risk/ partitions under
    `out`, a folder of this run alone (the verb, __init__.py, stages it, or empties a URL: no
    earlier run's partition can be there); decisions.csv is the verb's. Returns (decisions,
    parts) in file order."""
    files = [str(f) for f in expand_paths(logs)]
    if not files:
        raise CorpusError("no .mcap logs found in the given paths")
    items = [(i, f, str(out), threshold, lag, alarm_on_unseen, rule) for i, f in enumerate(files)]
    parts = backend.map(_replay_file_task, items, shared=monitor)
    seen: dict[int, str] = {}
    for log, part in zip(files, parts, strict=True):
        check_same_rule(log, part.safety_rule, files[0], parts[0].safety_rule)
        for eid in part.decisions["episode_id"].tolist():
            if eid in seen:
                raise CorpusError(f"{log}: episode {eid} also appears in {seen[eid]}")
            seen[eid] = log
    return pd.concat([part.decisions for part in parts], ignore_index=True), parts


def read_risk(out: str | Path) -> pd.DataFrame:
    """The risk partitions under `out`, in file order, as one frame."""
    import pyarrow.dataset as ds

    fs, path = location(out, RISK_FOLDER)
    dataset = ds.dataset(path, filesystem=fs, format="parquet")
    pieces = sorted(dataset.files)
    return pd.concat(
        [ds.dataset(p, filesystem=fs, format="parquet").to_table().to_pandas() for p in pieces],
        ignore_index=True,
    )
