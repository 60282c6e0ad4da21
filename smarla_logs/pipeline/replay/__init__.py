"""replay: risk per step and decisions per episode, in one process or by file (one task per
log, by_file.py); which of the two, the refusals of either, the files it writes (all through
io.output_files.write_output) and its result (replay_result, once for both) are decided here
and nowhere else. Its rooms: frames.py (the risk and decisions frames of a corpus), by_file.py,
overlay.py (risk.mcap and the Foxglove layout)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from ...base.errors import SettingsError
from ...base.words import Named, Worded
from ...corpus import Corpus
from ...io.output_files import write_output
from ...monitors import PAPER_THRESHOLD, AlarmRule, Monitor, check_corpus_fits
from ..inputs import Logs, as_corpus, input_paths, monitor_for, seen_episodes

if TYPE_CHECKING:
    from ...monitors import SeenEpisodes


@dataclass
class ReplayResult:
    """What a replay gives, in memory or partitioned to a folder alike."""

    decisions: pd.DataFrame  # one row per episode, in corpus (file) order
    summary: pd.DataFrame  # one row per criterion
    steps: int
    warnings: list[str] = field(default_factory=list)
    risk: pd.DataFrame | None = None  # one row per step; None when partitioned to files
    partitions: list[str] = field(default_factory=list)  # risk/NNNNN-LOG.parquet under `out`
    lost: list = field(default_factory=list)  # (file, LostEpisode) of incomplete episodes
    threshold: float = PAPER_THRESHOLD  # the fixed T of the alarm_CRITERION columns
    # Episodes the monitor was fitted or calibrated on (allowed, and marked in decisions'
    # training_episode column); None: its file cannot tell.
    training_episodes: int | None = 0


def replays_by_file(out: str | Path | None, logs: Logs | None = None) -> bool:
    """Whether a replay of `logs` into `out` runs partitioned, one task per log: when `out` is
    a URL or a backend other than this process is open around it (never for a corpus already
    in memory, nor without `out`). The one place that chooses."""
    from ...io import backends, storage

    if out is None or isinstance(logs, Corpus):
        return False
    return storage.is_url(out) or backends.current().name != "in-process"


def check_replay(
    out: str | Path | None, *, csv: bool, by_file: bool, overlay: bool = False
) -> None:
    """replay's refusals, before any log is read."""
    for given, name, setting in ((csv, "risk.csv", "csv"), (overlay, "risk.mcap", "overlay")):
        if given and (out is None or by_file):
            raise SettingsError(
                Worded(
                    f"{name} comes from a replay in one process into a local folder; by file (",
                    Named("backend"),
                    ", ",
                    Named("jobs"),
                    " or a URL) the risk is risk/ in Parquet",
                ),
                setting=setting,
            )


def fixed_rule(monitor: Monitor, threshold: float | None) -> AlarmRule | None:
    """The paper's fixed rule at `threshold` in place of the monitor's (None: its own): on
    the upper bound for SMARLA, on P for a model without bounds."""
    if threshold is None:
        return None
    return AlarmRule.fixed(threshold, monitor.fixed_statistic)


def replay_warnings(other_agent: bool, unseen_share: float) -> list[str]:
    """What a replay warns of: logs of another agent, most steps in unseen abstract states."""
    warnings = []
    if other_agent:
        warnings.append(
            "these logs were recorded with another agent than the monitor's training logs"
        )
    if unseen_share > 0.5:
        warnings.append(
            f"{unseen_share:.0%} of the steps are in abstract states the monitor never "
            "saw in training (another agent's logs, or a d too fine for this corpus?); "
            "their risk comes from the states it knows, or the empty prefix"
        )
    return warnings


def replay(
    monitor: Monitor | str | Path,
    logs: Logs,
    out: str | Path | None = None,
    *,
    threshold: float = PAPER_THRESHOLD,
    lag: bool = False,
    alarm_on_unseen: bool = False,
    partitioned: bool | None = None,
    backend=None,
    rule: AlarmRule | None = None,
    csv: bool = False,
    allow_training_episodes: bool = False,
    overlay: bool = False,
    overwrite: bool = False,
) -> ReplayResult:
    """Risk per step and decisions per episode; written to `out` (risk.parquet, decisions.csv,
    and with csv the risk as risk.csv too) when given. `alarm` is by `rule` (default: the
    monitor's own); SMARLA's monitors also get the paper's fixed threshold on each criterion
    (alarm_upper...).
    partitioned: one task per log on `backend` (see smarla_logs.io.backends; the one opened
    around the call by default), each writing out/risk/NNNNN-LOG.parquet with the same
    columns, the steps never all in memory; `out` is then needed and may be a URL (s3://,
    gs://, file://...). partitioned=None: by file when replays_by_file(out, logs) says so.
    Episodes the monitor was fitted or calibrated on (by content) are refused as test logs
    (a TrainingEpisodesError) unless allow_training_episodes: then decisions' column
    training_episode marks them and a warning counts them. overlay: also risk.mcap, the risk
    on the logs' own times, and foxglove-layout.json (overlay.py), in one process only.
    `out` holding anything is refused unless it is an earlier output and overwrite (then
    replaced whole); its files appear together when the replay succeeds (staged_outputs)."""
    from ...io.staged_outputs import output_folder

    if partitioned is None:
        partitioned = replays_by_file(out, logs)
    check_replay(out, csv=csv, by_file=partitioned, overlay=overlay)
    if partitioned and (out is None or isinstance(logs, Corpus)):
        raise SettingsError("a partitioned replay needs log paths and an output folder")
    keywords = dict(
        threshold=threshold, lag=lag, alarm_on_unseen=alarm_on_unseen, rule=rule, csv=csv,
        allow_training_episodes=allow_training_episodes, overlay=overlay,
    )  # fmt: skip
    if out is None:
        return _replay(monitor, logs, None, partitioned=partitioned, backend=backend, **keywords)
    inputs = input_paths(logs, monitor)
    with output_folder(out, verb="replay", overwrite=overwrite, inputs=inputs) as output:
        replayed = _replay(
            monitor, logs, output.folder, partitioned=partitioned, backend=backend, **keywords
        )
        output.warnings.extend(replayed.warnings)  # in its manifest too
        return replayed


def _replay(monitor, logs, out, *, partitioned, backend, threshold, lag, alarm_on_unseen, rule,
            csv, allow_training_episodes, overlay) -> ReplayResult:  # fmt: skip
    """replay() into `out` (a staging folder, a URL, or None: in memory only): the replay in
    one process or by file, then its result, built in one place (replay_result)."""
    monitor = monitor_for(monitor, logs, "replay")
    # What decides each step's alarm, the same in one process and by file.
    decide = {"threshold": threshold, "lag": lag, "alarm_on_unseen": alarm_on_unseen}
    decide["rule"] = rule or monitor.rule
    if partitioned:
        replayed = _replay_by_file(
            monitor, logs, out, backend, decide=decide, allow=allow_training_episodes
        )
    else:
        replayed = _replay_here(
            monitor, logs, out, decide=decide, allow=allow_training_episodes, csv=csv,
            overlay=overlay,
        )  # fmt: skip
    return replay_result(replayed, out, threshold=threshold, rule=decide["rule"])


@dataclass
class Replayed:
    """What a replay computed, in one process or by file, before its result is built."""

    decisions: pd.DataFrame  # one row per episode, in corpus (file) order
    seen: SeenEpisodes  # of every log, refused unless allowed
    steps: int
    unseen_steps: int  # steps in abstract states the monitor never saw
    other_agent: bool  # some log was recorded with another agent than the monitor's
    lost: list  # (file, LostEpisode) of incomplete episodes
    risk: pd.DataFrame | None = None  # in one process
    partitions: list[str] = field(default_factory=list)  # by file
    warnings: list[str] = field(default_factory=list)  # the overlay's
    damage: list[str] = field(default_factory=list)  # a line per damaged log (corpus.damage)


def replay_result(replayed: Replayed, out, *, threshold: float, rule) -> ReplayResult:
    """The one place a ReplayResult is built, for a replay in one process and by file alike:
    decisions.csv written (when `out`), the summary of the decisions, the warnings."""
    from ...scoring import confusion_summary

    if out is not None:
        write_output(out, "decisions.csv", replayed.decisions.to_csv(index=False).encode())
    seen = replayed.seen
    warnings = replayed.damage + replay_warnings(
        replayed.other_agent, replayed.unseen_steps / max(1, replayed.steps)
    )
    warnings += ([seen.note()] if seen.note() else []) + replayed.warnings
    return ReplayResult(
        replayed.decisions,
        confusion_summary(replayed.decisions, threshold, rule=rule),
        replayed.steps,
        warnings,
        replayed.risk,
        replayed.partitions,
        replayed.lost,
        threshold=threshold,
        training_episodes=seen.count_or_none(),
    )


def _replay_here(monitor, logs, out, *, decide: dict, allow: bool, csv: bool, overlay: bool
                 ) -> Replayed:  # fmt: skip
    """replay() in one process: the corpus read, its training episodes refused (unless
    `allow`) before any risk is computed; risk.parquet (risk.csv, the overlay) into `out`."""
    from .frames import replay_corpus

    corpus = as_corpus(logs, allow_mixed_agents=True)
    check_corpus_fits(corpus, monitor.info.case, monitor.info.n_actions)
    seen = seen_episodes(monitor, corpus, allow, "replay")
    risk, decisions, unseen = replay_corpus(monitor, corpus, seen=seen, **decide)
    warnings = []
    if out is not None:
        write_output(out, "risk.parquet", risk.to_parquet(index=False))
        if csv:
            write_output(out, "risk.csv", risk.to_csv(index=False).encode())
        if overlay:
            warnings = _write_overlay(out, monitor, corpus, risk, decide["rule"])
    other_agent = corpus.metadata[0].agent_sha256 != monitor.info.agent_sha256
    return Replayed(
        decisions, seen, corpus.n_steps, unseen, other_agent, corpus.lost(), risk=risk,
        warnings=warnings, damage=corpus.damage_warnings(),
    )  # fmt: skip


def _write_overlay(out, monitor, corpus: Corpus, risk: pd.DataFrame, rule) -> list[str]:
    """risk.mcap and foxglove-layout.json into `out` (overlay.py); returns its warnings."""
    import json

    from ...evaluation.describe import monitor_text
    from .overlay import overlay_files

    about = {"monitor": monitor_text(monitor), "rule": rule.describe()}
    files, warnings = overlay_files(
        corpus, risk, rule, about=about | {"logs": json.dumps(corpus.files)}
    )
    for name, data in files.items():
        write_output(out, name, data)
    return warnings


def _replay_by_file(monitor, logs, out, backend, *, decide: dict, allow: bool) -> Replayed:
    """replay() partitioned, one task per log; `decide` as replay()'s. Each task finds its
    log's episodes the monitor has seen (each log is read once, by its task), so a refusal
    comes after the tasks ran: their risk/ partitions are written (into the staging folder a
    failed run discards; under a URL, removed with the failed run's files), decisions.csv is
    not."""
    from ...corpus.damage import damage_warnings, refuse_damaged
    from ...io import backends
    from ...monitors import join_seen, refuse_seen
    from .by_file import replay_files

    decisions, parts = replay_files(monitor, logs, out, backend or backends.current(), **decide)
    reports = [report for part in parts for report in part.reports]
    refuse_damaged(reports)  # under --strict
    seen = refuse_seen(join_seen([part.seen for part in parts]), allow, verb="replay")
    return Replayed(
        decisions,
        seen,
        sum(part.steps for part in parts),
        sum(part.unseen_steps for part in parts),
        any(part.agent_sha256 != monitor.info.agent_sha256 for part in parts),
        [lost for part in parts for lost in part.lost],
        partitions=[part.partition for part in parts],
        damage=damage_warnings(reports),
    )
