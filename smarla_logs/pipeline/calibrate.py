"""calibrate: a new alarm rule for a monitor from new logs, the model kept."""

from __future__ import annotations

from pathlib import Path

from ..monitors import Monitor
from .fit import check_monitor_output, save_monitor
from .inputs import Logs, as_corpus, monitor_for


def calibrate(
    monitor: Monitor | str | Path,
    logs: Logs,
    out: str | Path | None = None,
    *,
    false_alarm_rate: float | None = None,
    confidence: float | None | str = "keep",
    overwrite: bool = False,
):
    """A new alarm rule for `monitor` from every episode of `logs` (their safe episodes set the
    threshold, their unsafe ones give its recall), the model kept; saved to `out` when given.
    false_alarm_rate None: the monitor's own budget; confidence "keep": its own (None: the
    marginal rule). Returns a Recalibration (the new monitor, the rule it replaced, the
    record the file keeps, warnings, notes such as another agent's logs). A file at `out`
    already is refused unless overwrite."""
    from ..monitors import recalibrate

    if out is not None:
        check_monitor_output(out, overwrite=overwrite)
    monitor = monitor_for(monitor, logs, "calibrate")
    corpus = as_corpus(logs)
    recalibrated = recalibrate(
        monitor,
        corpus,
        false_alarm_rate=false_alarm_rate,
        confidence=confidence,
    )
    recalibrated.warnings[:0] = corpus.damage_warnings()  # what its logs could not give
    if out is not None:
        save_monitor(recalibrated.monitor, out, overwrite=overwrite)
    return recalibrated
