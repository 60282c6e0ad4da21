"""A new alarm rule for a fitted monitor from new logs, the model kept (`smarla calibrate`).

For a new version of the agent or a changed environment: the model may still rank episodes
well while its threshold belongs to the logs it was calibrated on. The new logs' safe
episodes set the threshold (the same split-conformal rule as a fit, calibration.py), their
unsafe ones give the recall it reports. The guarantee then speaks of episodes from the new
logs' source, and needs episodes the model never saw: a file of the monitor's training logs
is refused by its sha256, and so is any episode of the training corpus by its content (the
file's episode digests, seen_episodes.py: copied, renamed or rewritten logs alike).

The new file records the logs that calibrated it (file digests, agent, counts) and the rule it
replaced, in `info.recalibrations` (oldest first).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace

import numpy as np

from ..base.errors import MonitorError
from ..corpus import Corpus
from .digests import file_records
from .interface import Monitor
from .rule.calibration import (
    DEFAULT_FALSE_ALARM_RATE,
    FIXED,
    AlarmRule,
    check_confidence,
    episodes_needed,
    percent,
)
from .rule.checks import rule_warnings
from .seen_episodes import decode, encode, episode_digests

KEEP = "keep"  # confidence: the monitor's own (marginal stays marginal)


@dataclass
class Recalibration:
    monitor: Monitor  # the same model with the new rule (its record says where it came from)
    previous: AlarmRule
    record: dict  # what was appended to info.recalibrations
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # said, not warned of (another agent)

    @property
    def rule(self) -> AlarmRule:
        return self.monitor.rule


def check_readable(monitor: Monitor, corpus: Corpus) -> None:
    """Logs the monitor can read: episodes of its case, its action count, its observation size
    (where its file records one), finite Q-values; one MonitorError line otherwise."""
    info = monitor.info
    if corpus.n_episodes == 0:
        raise MonitorError(f"{corpus.files[0]}: no complete episodes in these logs")
    monitor.check_fits(corpus)
    state_dim = corpus.metadata[0].state_dim
    if info.state_dim is not None and state_dim != info.state_dim:
        raise MonitorError(
            f"{corpus.files[0]}: observations of size {state_dim}, the monitor's training logs "
            f"had {info.state_dim}: it cannot read these logs"
        )


def check_unseen_by_the_model(info, corpus: Corpus) -> None:
    """Calibration episodes must be ones the model never saw: none of its training log files
    (by sha256), and not its whole fit corpus (by fingerprint, for files written before
    their training files were recorded)."""
    trained = {record["sha256"] for record in info.train_files if record.get("sha256")}
    for record in file_records(corpus.files):
        if record["sha256"] in trained:
            raise MonitorError(
                f"{record['file']}: one of the logs the monitor's model was fitted on; "
                "calibrate on episodes it never saw"
            )
    if corpus.fingerprint() == info.corpus_fingerprint:
        raise MonitorError(
            f"{corpus.files[0]}: these are the logs the monitor's model was fitted on; "
            "calibrate on episodes it never saw"
        )
    if info.episode_digests is not None:  # by content: a copy under another name, a rewrite
        seen = np.isin(episode_digests(corpus), decode(info.episode_digests))
        if seen.any():
            first = int(np.flatnonzero(seen)[0])
            raise MonitorError(
                f"{corpus.files[corpus.file_index[first]]}: {int(seen.sum())} of the "
                f"{corpus.n_episodes} episodes are ones the monitor's model was fitted or "
                "calibrated on (by content, whatever the file is called); calibrate on "
                "episodes it never saw"
            )


def recalibrate(
    monitor: Monitor,
    corpus: Corpus,
    *,
    false_alarm_rate: float | None = None,
    confidence: float | None | str = KEEP,
) -> Recalibration:
    """`monitor` with a rule calibrated on every episode of `corpus` (its safe ones set the
    threshold). false_alarm_rate None: the monitor's own budget (5% for a fixed rule);
    confidence KEEP: the monitor's own (None: the marginal rule; C: with confidence C)."""
    previous = monitor.rule
    rate = false_alarm_rate
    if rate is None:
        rate = previous.false_alarm_rate if previous.kind != FIXED else DEFAULT_FALSE_ALARM_RATE
    if not (isinstance(rate, int | float) and not isinstance(rate, bool) and 0 < rate < 1):
        raise MonitorError(f"false-alarm rate must be in (0, 1), got {rate!r}")
    if confidence == KEEP:
        confidence = previous.confidence
    try:
        check_confidence(confidence)
    except ValueError as exc:
        raise MonitorError(str(exc)) from None
    check_readable(monitor, corpus)
    info = monitor.info
    check_unseen_by_the_model(info, corpus)
    n_safe = int((~corpus.unsafe).sum())
    needed = episodes_needed(rate, confidence)
    if n_safe < needed:
        which = "" if confidence is None else f" at {percent(confidence)} confidence"
        raise MonitorError(
            f"{corpus.files[0]}: {n_safe} safe episodes; a {rate:.1%} false-alarm "
            f"budget{which} needs at least {needed} to calibrate on"
        )
    rule, curves = monitor.rule_calibrated_on(
        corpus, previous.statistic, rate=rate, confidence=confidence
    )
    meta = corpus.metadata[0]
    record = {
        "logs": file_records(corpus.files),
        "agent_sha256": meta.agent_sha256,
        "agent_name": meta.agent_name,
        "corpus_fingerprint": corpus.fingerprint(),
        "episode_digests": encode(episode_digests(corpus)),
        "episodes": corpus.n_episodes,
        "safe": n_safe,
        "unsafe": int(corpus.unsafe.sum()),
        "replaced_rule": previous.to_dict(),
    }
    recalibrated = copy.copy(monitor)
    recalibrated.info = replace(
        info,
        alarm_rule=rule.to_dict(),
        recalibrations=[*info.recalibrations, record],
    )
    recalibrated._with_params(None)  # its settings are now what its file says
    recalibrated.calibration_curves = curves
    notes = []
    if meta.agent_sha256 != info.last_agent_sha256:
        notes.append(
            f"these logs were recorded with agent {meta.agent_name} ({meta.agent_sha256[:12]}), "
            f"the rule they replace was calibrated on agent {info.last_agent_sha256[:12]}: the "
            "new rule is for the new agent (its model was trained on "
            f"{info.agent_sha256[:12]})"
        )
    warnings = rule_warnings(rule, curves, corpus, "calibration episodes")
    return Recalibration(recalibrated, previous, record, warnings, notes)
