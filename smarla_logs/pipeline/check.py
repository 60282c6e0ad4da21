"""check: does a monitor still hold on new logs (false alarms against its budget, drift)."""

from __future__ import annotations

from pathlib import Path

from ..monitors import Monitor
from .inputs import Logs, as_corpus, monitor_for, seen_episodes


def check(monitor: Monitor | str | Path, logs: Logs, *, allow_training_episodes: bool = False):
    """Does `monitor` still hold on `logs`: their safe episodes' false alarms against the
    budget and the rule's calibration, whether the model still separates, what changed
    against the training corpus, and a verdict ("holds", "recalibrate", "retrain"). Returns
    a DriftCheck (`to_dict()` for JSON; `smarla check` exits 0, 4 or 5 by the verdict).
    Episodes the monitor was fitted or calibrated on are refused (a TrainingEpisodesError)
    unless allow_training_episodes: then its training_episodes counts them."""
    from dataclasses import replace

    from ..monitors import check_drift

    monitor = monitor_for(monitor, logs, "check")
    corpus = as_corpus(logs, allow_mixed_agents=True)
    seen = seen_episodes(monitor, corpus, allow_training_episodes, "check")
    checked = check_drift(monitor, corpus)
    return replace(checked, training_episodes=seen.to_dict(), seen_note=seen.note())
