"""check: does a monitor still hold on new logs (false alarms against its budget, drift)."""

from __future__ import annotations

from pathlib import Path

from ..monitors import Monitor
from .inputs import Logs, as_corpus, as_monitor


def check(monitor: Monitor | str | Path, logs: Logs):
    """Does `monitor` still hold on `logs`: their safe episodes' false alarms against the
    budget and the rule's calibration, whether the model still separates, what changed
    against the training corpus, and a verdict ("holds", "recalibrate", "retrain"). Returns
    a DriftCheck (`to_dict()` for JSON)."""
    from ..monitors import check_drift

    return check_drift(as_monitor(monitor), as_corpus(logs, allow_mixed_agents=True))
