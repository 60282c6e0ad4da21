"""Corpus: many logs as one set of columns (concatenated steps + episode offsets), cached.

Reading MCAP costs protobuf decoding per step; re-reads come from a columnar .npz cache keyed by
the log's path, size and modification time, so an edited or re-recorded log is read afresh.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from ..base import bounded_json
from ..base.errors import CorpusError, LogFormatError
from ..base.imports import import_from_the_top
from ..io import backends, storage
from ..io.backends import InProcess
from ..logformat import EpisodeColumns, FileReport, LostEpisode, RecordingMetadata, read_log
from ..logformat.metadata import MAX_RECORD_BYTES
from .damage import refuse_damaged
from .sampling import CorpusSample, stratified_episodes

__all__ = [
    "Corpus",
    "CorpusSample",
    "check_same_recording",
    "check_same_rule",
    "combine",
    "episode_steps",
    "episodes_of_steps",
    "expand_paths",
    "load_corpus",
    "local_copy",
    "offsets_of",
    "read_columns",
    "stratified_episodes",
]

CACHE_VERSION = "4"  # 3: the episodes' reset column; 4: the report's gaps (loss_uncounted)
_COLUMN_NAMES = tuple(f.name for f in fields(EpisodeColumns))
# A corpus's columns: one row per step, or one per episode (`offsets` and `file_index` aside).
STEP_COLUMNS = ("states", "actions", "q_values", "rewards")
EPISODE_COLUMNS = (
    "episode_id",
    "seed",
    "unsafe",
    "termination",
    "episode_return",
    "final_state",
    "reset",
)
TEXT_COLUMNS = ("termination", "reset")  # str, whatever string dtype a file's columns hold


@dataclass
class Corpus:
    """Episodes from one or more logs of one case and action count."""

    states: np.ndarray
    actions: np.ndarray
    q_values: np.ndarray
    rewards: np.ndarray
    offsets: np.ndarray
    episode_id: np.ndarray
    seed: np.ndarray
    unsafe: np.ndarray
    termination: np.ndarray
    episode_return: np.ndarray
    final_state: np.ndarray
    reset: np.ndarray  # (episodes,) str: how each started beyond its seed (JSON; "" for none)
    file_index: np.ndarray  # (episodes,) which of `files` each episode came from
    files: list[str] = field(default_factory=list)
    metadata: list[RecordingMetadata] = field(default_factory=list)
    reports: list[FileReport] = field(default_factory=list)
    # Where the logs held more steps than a budget: what this sample of them was drawn from
    # (sampling.py); None: every episode of the logs. A subset keeps it.
    sample: CorpusSample | None = None

    # -- shape ----------------------------------------------------------------------------
    @property
    def n_episodes(self) -> int:
        return len(self.episode_id)

    @property
    def n_steps(self) -> int:
        return int(self.offsets[-1])

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    @property
    def case(self) -> str:
        return self.metadata[0].case

    @property
    def n_actions(self) -> int:
        return self.metadata[0].n_actions

    @property
    def step_episode(self) -> np.ndarray:
        """Episode index of every step."""
        return episodes_of_steps(self.offsets)

    def episode_slice(self, i: int) -> slice:
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def split(self, share: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """Episode indices (kept, set aside): `share` of the episodes set aside, safe and
        unsafe in proportion. The one split of the project (scikit-learn's train_test_split):
        with the same seed, every monitor and the comparison split alike."""
        import_from_the_top("sklearn")  # a fit's first use of it, deep in a command's stack
        from sklearn.model_selection import train_test_split

        return train_test_split(
            np.arange(self.n_episodes), test_size=share, stratify=self.unsafe, random_state=seed
        )

    def subset(self, episodes: Sequence[int] | np.ndarray) -> Corpus:
        """A corpus of the given episode indices (in that order)."""
        episodes = np.asarray(episodes, dtype=np.int64)
        lengths = self.lengths[episodes]
        steps = episode_steps(self.offsets, episodes)
        return Corpus(
            **{name: getattr(self, name)[steps] for name in STEP_COLUMNS},
            offsets=offsets_of(lengths),
            **{name: getattr(self, name)[episodes] for name in (*EPISODE_COLUMNS, "file_index")},
            files=self.files,
            metadata=self.metadata,
            reports=self.reports,
            sample=self.sample,
        )

    def within(self, max_steps: int | None, seed: int = 0) -> Corpus:
        """This corpus, or where it holds more than `max_steps` steps an episode-stratified
        sample of it that does not (its `sample` says of what)."""
        if max_steps is None or self.n_steps <= max_steps:
            return self
        chosen = stratified_episodes(self.unsafe, self.lengths, max_steps, seed)
        sampled = self.subset(chosen)
        sampled.sample = _sample_record(
            max_steps, seed, sampled, unsafe=self.unsafe, lengths=self.lengths
        )
        return sampled

    def fingerprint(self) -> str:
        """sha256 over the Q-values, offsets, ids and labels: what a monitor was trained on."""
        digest = hashlib.sha256()
        for array in (self.q_values, self.offsets, self.episode_id, self.unsafe):
            digest.update(np.ascontiguousarray(array).tobytes())
        return digest.hexdigest()

    def lost(self) -> list[tuple[str, LostEpisode]]:
        return [(report.path, lost) for report in self.reports for lost in report.lost]

    def damage_warnings(self) -> list[str]:
        """One line per damaged file it was read from (damage.py): what every verb says."""
        from .damage import damage_warnings

        return damage_warnings(self.reports)


def offsets_of(lengths: np.ndarray) -> np.ndarray:
    """The offsets (int64, episodes + 1) of episodes of these lengths, one after another."""
    return np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)


def episodes_of_steps(offsets: np.ndarray) -> np.ndarray:
    """The episode index of every step of episodes at these `offsets`."""
    return np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))


def episode_steps(offsets: np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """The step indices of these episodes (of a corpus with these `offsets`), in their
    order: each episode's start repeated over its length, plus the step within it."""
    episodes = np.asarray(episodes, dtype=np.int64)
    starts, lengths = offsets[:-1][episodes], np.diff(offsets)[episodes]
    within = np.arange(lengths.sum(), dtype=np.int64) - np.repeat(
        np.cumsum(lengths) - lengths, lengths
    )
    return np.repeat(starts, lengths).astype(np.int64) + within


# -- cache ---------------------------------------------------------------------------------
def cache_dir() -> Path:
    base = os.environ.get("SMARLA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "smarla-logs"
    )
    return Path(base) / "columns"


def _cache_path(path: Path) -> Path:
    key = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:32]
    return cache_dir() / f"{key}.npz"


def _stamp(path: Path) -> str:
    """What the cached columns stand for. The content digest catches a file changed in place
    with its size and mtime kept (hashing runs at disk speed, far below decoding)."""
    stat = path.stat()
    with open(path, "rb") as stream:
        digest = hashlib.file_digest(stream, "sha256").hexdigest()
    return json.dumps([CACHE_VERSION, str(path.resolve()), stat.st_size, stat.st_mtime_ns, digest])


def _load_cached(
    path: Path, stamp: str
) -> tuple[RecordingMetadata, EpisodeColumns, FileReport] | None:
    cached = _cache_path(path)
    try:
        with np.load(cached, allow_pickle=False) as data:
            if str(data["stamp"]) != stamp:
                return None
            columns = EpisodeColumns(**{name: data[name] for name in _COLUMN_NAMES})
            record = bounded_json.loads(str(data["metadata"]), max_bytes=MAX_RECORD_BYTES << 1)
            metadata = RecordingMetadata.from_record(record, str(path))
            report_dict = bounded_json.loads(str(data["report"]), max_bytes=MAX_RECORD_BYTES)
    except (OSError, KeyError, ValueError, LogFormatError):
        return None
    report = FileReport(
        str(path),
        footer_found=report_dict["footer_found"],
        problems=report_dict["problems"],
        lost=[LostEpisode(**lost) for lost in report_dict["lost"]],
        episodes=report_dict["episodes"],
        steps=report_dict["steps"],
        unverified_chunks=report_dict["unverified_chunks"],
        counted=report_dict["counted"],
        gaps=report_dict["gaps"],
    )
    return metadata, columns, report


def _store_cached(
    path: Path,
    stamp: str,
    metadata: RecordingMetadata,
    columns: EpisodeColumns,
    *,
    report: FileReport,
) -> None:
    cached = _cache_path(path)
    temporary = cached.with_suffix(f".tmp{os.getpid()}.npz")
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        np.savez(
            temporary,
            stamp=np.array(stamp),
            metadata=np.array(json.dumps(metadata.to_record())),
            report=np.array(json.dumps(report.to_dict())),
            **{name: getattr(columns, name) for name in _COLUMN_NAMES},
        )
        os.replace(temporary, cached)  # atomic: a concurrent reader never sees half a file
    except OSError:  # the cache is an optimisation; a read-only home must not break reading
        with contextlib.suppress(OSError):
            temporary.unlink(missing_ok=True)  # a full disk must not leave half a file behind


def read_columns(
    path: str | Path, use_cache: bool = True
) -> tuple[RecordingMetadata, EpisodeColumns, FileReport]:
    if storage.is_url(path):
        return _read_url(str(path), use_cache)
    path = Path(path)
    if not (use_cache and path.is_file()):
        return read_log(path)
    stamp = _stamp(path)  # hashes the file: once per read, for the lookup and the store
    hit = _load_cached(path, stamp)
    if hit is not None:
        return hit
    result = read_log(path)
    metadata, columns, report = result
    _store_cached(path, stamp, metadata, columns, report=report)
    return result


# -- assembling ----------------------------------------------------------------------------
def local_copy(path: str | Path) -> str | Path:
    """A path as is; a URL's file fetched into the cache (once per URL, size and mtime)."""
    return (
        storage.fetch(str(path), cache_dir().parent / "fetched") if storage.is_url(path) else path
    )


def _read_url(url: str, use_cache: bool):
    """A log by URL: fetched into the cache, read there; errors and reports name the URL."""
    local = local_copy(url)
    try:
        metadata, columns, report = read_columns(local, use_cache)
    except LogFormatError as exc:
        raise LogFormatError(str(exc).replace(str(local), url)) from None
    report.path = url
    return metadata, columns, report


def expand_paths(paths: Iterable[str | Path]) -> list[Path | str]:
    """Files as given; folders contribute their *.mcap files (sorted); URLs stay URLs."""
    found: list[Path | str] = []
    for raw in paths:
        if storage.is_url(raw):
            found.extend(storage.list_logs(str(raw)))
            continue
        path = Path(raw)
        if path.is_dir():
            found.extend(sorted(path.glob("*.mcap")))
        elif path.exists():
            found.append(path)
        else:
            raise LogFormatError(f"{path}: no such file or folder")
    return found


def load_corpus(
    paths: Iterable[str | Path],
    use_cache: bool = True,
    allow_mixed_agents: bool = False,
    backend=None,
    *,
    max_steps: int | None = None,
    seed: int = 0,
) -> Corpus:
    """The logs under `paths` as one corpus; with a backend, each file is read by a task of its
    own (the backend opened around this call, by default). With `max_steps`, logs holding
    more steps are read as an episode-stratified sample that holds at most that many
    (`Corpus.within`; its `sample` says of what): a first pass learns each file's episodes
    (their lengths and labels, nothing else reaches the caller), a second keeps the sampled
    episodes of each file in the task that reads it, so only the sample's steps are ever
    gathered (on Ray, where the logs are; from the column cache the first pass filled)."""
    files = expand_paths(paths)
    if not files:
        raise CorpusError("no .mcap logs found in the given paths")
    backend = backend or backends.current()
    if max_steps is None:
        parts = backend.map(_read_task, [(path, use_cache) for path in files])
        refuse_damaged([report for _, _, report in parts])  # under --strict: before any work
        return combine(files, parts, allow_mixed_agents)
    whole = None  # in this process, the files read while they fit in the budget
    if backend.name == InProcess.name:
        tables, whole = _tables_keeping(files, use_cache, max_steps)
    else:
        tables = backend.map(_table_task, [(path, use_cache) for path in files])
    refuse_damaged([report for _, _, report in tables])
    _check_parts(files, tables, allow_mixed_agents)
    lengths = np.concatenate([np.diff(table.offsets) for _, table, _ in tables])
    unsafe = np.concatenate([table.unsafe for _, table, _ in tables])
    chosen = stratified_episodes(unsafe, lengths, max_steps, seed)
    if len(chosen) == len(lengths):  # within the budget: every episode
        if whole is None:
            whole = backend.map(_read_task, [(path, use_cache) for path in files])
        return combine(files, whole, allow_mixed_agents)
    starts = np.cumsum([0] + [len(table.unsafe) for _, table, _ in tables])
    items, kept = [], []
    for i, path in enumerate(files):
        inside = chosen[(chosen >= starts[i]) & (chosen < starts[i + 1])] - starts[i]
        if len(inside):
            items.append((path, use_cache, inside))
            kept.append(path)
    corpus = combine(kept, backend.map(_selected_task, items), allow_mixed_agents)
    corpus.reports = [report for _, _, report in tables]  # what was lost in every file
    corpus.sample = _sample_record(max_steps, seed, corpus, unsafe=unsafe, lengths=lengths)
    return corpus


def _sample_record(max_steps: int, seed: int, sampled: Corpus, *, unsafe, lengths) -> CorpusSample:
    return CorpusSample(
        max_steps=int(max_steps),
        seed=int(seed),
        episodes=sampled.n_episodes,
        steps=sampled.n_steps,
        unsafe=int(sampled.unsafe.sum()),
        of_episodes=len(lengths),
        of_steps=int(np.sum(lengths)),
        of_unsafe=int(np.sum(unsafe)),
    )


def _read_task(item: tuple[Path | str, bool]):
    return read_columns(*item)


def rule_text(rule: str, limit: int = 120) -> str:
    """A safety rule as one line names it: quoted (a newline escaped), long ones clipped."""
    return repr(rule if len(rule) <= limit else rule[: limit - 3] + "...")


def check_same_rule(path, rule: str, other_path, other_rule: str) -> None:
    """Refuses (a CorpusError naming both rules and a file of each) logs labelled by different
    safety rules (metadata `safety_rule`): their `unsafe` labels mean different things, so no
    monitor is fitted, or judged, on the two at once (mixed cases and agents are refused
    alike)."""
    if rule != other_rule:
        raise CorpusError(
            f"{path}: labelled by the safety rule {rule_text(rule)}, {other_path} by "
            f"{rule_text(other_rule)}; a monitor is fitted and judged on one rule's labels"
        )


def check_same_recording(corpus: Corpus, other: Corpus) -> None:
    """Two corpora one verb reads together (training and test logs) share their safety rule
    (check_same_rule); their case and actions are check_corpus_fits's."""
    if corpus.metadata and other.metadata:
        check_same_rule(
            other.files[0], other.metadata[0].safety_rule,
            corpus.files[0], corpus.metadata[0].safety_rule,
        )  # fmt: skip


@dataclass
class _EpisodeTable:
    """What a budget's first pass learns of a file: its episodes, not their steps."""

    offsets: np.ndarray
    episode_id: np.ndarray
    unsafe: np.ndarray


def _table_task(item: tuple[Path | str, bool]):
    metadata, columns, report = read_columns(*item)
    return metadata, _table_of(columns), report


def _tables_keeping(files: list, use_cache: bool, max_steps: int):
    """(each file's episode table, every file's columns or None): the first pass in this
    process, which keeps the columns it read while they fit in `max_steps` (logs within the
    budget are then not read twice) and drops them once they do not."""
    tables, parts, steps = [], [], 0
    for path in files:
        metadata, columns, report = read_columns(path, use_cache)
        tables.append((metadata, _table_of(columns), report))
        steps += int(columns.offsets[-1])
        if parts is not None and steps <= max_steps:
            parts.append((metadata, columns, report))
        else:
            parts = None
    return tables, parts


def _table_of(columns: EpisodeColumns) -> _EpisodeTable:
    return _EpisodeTable(columns.offsets, columns.episode_id, columns.unsafe)


def _selected_task(item: tuple[Path | str, bool, np.ndarray]):
    """A file's columns of only these episodes (its indices, sorted)."""
    path, use_cache, episodes = item
    metadata, columns, report = read_columns(path, use_cache)
    return metadata, _episodes_of(columns, episodes), report


def _episodes_of(columns: EpisodeColumns, episodes: np.ndarray) -> EpisodeColumns:
    offsets = columns.offsets
    lengths = np.diff(offsets)[episodes]
    steps = episode_steps(offsets, episodes)
    per_step = {name: getattr(columns, name)[steps] for name in STEP_COLUMNS}
    per_episode = {name: getattr(columns, name)[episodes] for name in EPISODE_COLUMNS}
    return EpisodeColumns(**per_step, **per_episode, offsets=offsets_of(lengths))


def _check_parts(files: list, parts, allow_mixed_agents: bool = False) -> None:
    """The files' parts are of one case, action count and state size, one agent (unless
    allowed), and no episode id twice."""
    first_meta = parts[0][0]
    seen: dict[int, str] = {}
    for path, (meta, columns, _) in zip(files, parts, strict=True):
        if meta.case != first_meta.case:
            raise CorpusError(
                f"{path}: case {meta.case!r} differs from {first_meta.case!r} in {files[0]}"
            )
        if meta.n_actions != first_meta.n_actions or meta.state_dim != first_meta.state_dim:
            raise CorpusError(f"{path}: action count or state size differs from {files[0]}")
        check_same_rule(path, meta.safety_rule, files[0], first_meta.safety_rule)
        if meta.agent_sha256 != first_meta.agent_sha256 and not allow_mixed_agents:
            raise CorpusError(
                f"{path}: recorded with agent {meta.agent_name} "
                f"({meta.agent_sha256[:12]}), {files[0]} with "
                f"{first_meta.agent_name} ({first_meta.agent_sha256[:12]}); "
                "a monitor is specific to one agent"
            )
        for eid in columns.episode_id.tolist():
            if eid in seen:
                raise CorpusError(f"{path}: episode {eid} also appears in {seen[eid]}")
            seen[eid] = str(path)


def combine(files: list[Path], parts, allow_mixed_agents: bool = False) -> Corpus:
    _check_parts(files, parts, allow_mixed_agents)
    columns_list = [columns for _, columns, _ in parts]
    lengths = np.concatenate([np.diff(c.offsets) for c in columns_list])

    def joined(name: str) -> np.ndarray:
        arrays = [getattr(c, name) for c in columns_list]
        return np.concatenate([a.astype(str) for a in arrays] if name in TEXT_COLUMNS else arrays)

    return Corpus(
        **{name: joined(name) for name in STEP_COLUMNS},
        offsets=offsets_of(lengths),
        **{name: joined(name) for name in EPISODE_COLUMNS},
        file_index=np.concatenate(
            [np.full(len(c.episode_id), i, dtype=np.int32) for i, c in enumerate(columns_list)]
        ),
        files=[str(f) for f in files],
        metadata=[meta for meta, _, _ in parts],
        reports=[report for _, _, report in parts],
    )
