"""A monitor's risk and decisions over a corpus, as replay writes them: the risk per step
(risk.parquet, or one partition per log) and the first alarms per episode (decisions.csv).
Replay's own tables; the flags and first alarms they hold are scoring's, their counts the
monitors' decisions (rule/decisions.py)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ...corpus import Corpus
from ...monitors import CRITERIA, AlarmRule, Monitor, RiskCurves
from ...scoring import Applies, alarm_flags, first_alarm_steps, rule_flags

if TYPE_CHECKING:
    from ...monitors import SeenEpisodes


def decision_flags(
    curves: RiskCurves,
    rule: AlarmRule,
    threshold: float,
    alarm_on_unseen: bool,
    *,
    criteria: tuple[str, ...] = CRITERIA,
) -> dict[str, np.ndarray]:
    """Column name -> per-step flags: `alarm` (the monitor's rule), `alarm_CRITERION` (the
    paper's fixed T, for each of `criteria`)."""
    flags = {"alarm": rule_flags(curves, rule, alarm_on_unseen)}
    for criterion in criteria:
        flags[f"alarm_{criterion}"] = alarm_flags(curves, criterion, threshold, alarm_on_unseen)
    return flags


def risk_frame(
    curves: RiskCurves,
    corpus: Corpus,
    rule: AlarmRule,
    *,
    applies: Applies,
    flags: dict[str, np.ndarray],
) -> pd.DataFrame:
    """One row per step; `alarm` is the monitor's rule, `alarm_CRITERION` the paper's fixed
    threshold T on each criterion (SMARLA's); columns that do not apply are left out
    (`flags`: decision_flags' result for applies.criteria)."""
    columns = {
        "episode_id": corpus.episode_id[curves.episode_index],
        "t": curves.t,
        "p": curves.p,
    }
    if applies.bounds:
        columns |= {"sigma": curves.sigma, "low": curves.low, "up": curves.up}
    columns["score"] = curves.value(rule.statistic)
    if applies.unseen:
        columns["unseen"] = curves.unseen
    columns["unsafe"] = corpus.unsafe[curves.episode_index]
    frame = pd.DataFrame(columns)
    for name, values in flags.items():
        frame[name] = values
    return frame


def decision_frame(corpus: Corpus, flags: dict[str, np.ndarray]) -> pd.DataFrame:
    """One row per episode: the first alarm step (sticky) of each of `flags` (decision_flags'
    result: the rule and each criterion)."""
    frame = pd.DataFrame(
        {
            "episode_id": corpus.episode_id,
            "length": corpus.lengths,
            "unsafe": corpus.unsafe,
            "termination": corpus.termination,
            "file": [corpus.files[i] for i in corpus.file_index],
        }
    )
    for name, values in flags.items():
        first = first_alarm_steps(corpus, values)
        frame[name] = pd.array(np.where(first >= 0, first, None), dtype="Int64")
    return frame


def replay_frames(
    monitor: Monitor,
    corpus: Corpus,
    *,
    seen: SeenEpisodes | None = None,
    threshold: float = 0.5,
    lag: bool = False,
    alarm_on_unseen: bool = False,
    rule: AlarmRule | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(risk per step, decisions per episode) by `rule` (default: the monitor's own) and, for
    SMARLA, the paper's fixed threshold T on each criterion; the decisions' training_episode
    marks `seen` (monitors.seen_by of this corpus: the episodes the monitor was fitted or
    calibrated on; replay finds them once, before, to refuse them; None: found here)."""
    from ...monitors import seen_by

    seen = seen if seen is not None else seen_by(monitor.info, corpus)
    curves = monitor.risk_curves(corpus, lag=lag)
    rule = rule or monitor.rule
    applies = Applies.of(monitor)
    # The flags once for both tables.
    flags = decision_flags(curves, rule, threshold, alarm_on_unseen, criteria=applies.criteria)
    return (
        risk_frame(curves, corpus, rule, applies=applies, flags=flags),
        seen.mark(decision_frame(corpus, flags)),
    )


def unseen_steps(monitor: Monitor, corpus: Corpus, risk: pd.DataFrame, *, lag: bool) -> int:
    """Steps in abstract states the monitor never saw, from replay's risk table (its states
    transformed once): each episode's running count at its last step. Lagged, step t counts
    steps 0..t-1, so only each last step's own state is looked up."""
    if not monitor.has_unseen:
        return 0
    last = corpus.offsets[1:][corpus.lengths > 0] - 1
    unseen = int(risk["unseen"].to_numpy()[last].sum())
    if lag:
        unseen += int(monitor.unseen_states(corpus.q_values[last]).sum())
    return unseen


def replay_corpus(
    monitor: Monitor, corpus: Corpus, *, seen: SeenEpisodes, lag: bool = False, **decide
) -> tuple[pd.DataFrame, pd.DataFrame, int]:
    """(risk, decisions, unseen steps) of one corpus: what a replay in one process computes
    of its logs and a task of a replay by file of its log (`decide`: replay_frames')."""
    risk, decisions = replay_frames(monitor, corpus, seen=seen, lag=lag, **decide)
    return risk, decisions, unseen_steps(monitor, corpus, risk, lag=lag)
