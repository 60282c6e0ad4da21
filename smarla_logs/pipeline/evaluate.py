"""evaluate: a monitor measured on test logs, its report (tables, plots, index.md, index.html,
summary.json) written once, with the comparison of monitors in it when training logs are
given."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..monitors import DEFAULT_FALSE_ALARM_RATE, Monitor
from .compare import compare
from .inputs import Logs, as_corpus, as_monitor


@dataclass
class EvaluationResult:
    summary: dict  # what out/summary.json holds
    index: Path  # out/index.md, the report
    comparison: dict | None = None  # compare()'s result, when training logs were given

    @property
    def page(self) -> Path:
        """out/index.html: the interactive report (every test episode's curve)."""
        return self.index.with_name("index.html")


def evaluate(
    monitor: Monitor | str | Path,
    logs: Logs,
    out: str | Path,
    *,
    threshold: float | None = None,
    lag: bool = False,
    train: Logs | None = None,
    seeds: Sequence[int] | None = None,
    on_fit: Callable[[str, int], None] | None = None,
    monitor_file: str | Path | None = None,
) -> EvaluationResult:
    """The evaluation of a monitor on test logs into `out` (tables, plots, index.md,
    index.html, summary.json). threshold=None: alarms by the monitor's own rule; a number: the
    paper's fixed rule. With `train` (the monitor's training logs): the comparison of monitors
    at the monitor's budget and level too, its section in index.md and summary.json (seeds as
    compare's). monitor_file: the monitor's path for the commands index.html gives (default:
    `monitor` when it is a path)."""
    from ..evaluation.report import evaluate as evaluated
    from ..evaluation.report import write_evaluation

    if monitor_file is None and isinstance(monitor, str | Path):
        monitor_file = monitor
    monitor = as_monitor(monitor)
    corpus = as_corpus(logs, allow_mixed_agents=True)
    train_corpus = None
    if train is not None:
        train_corpus = as_corpus(train)
        monitor.check_fits(train_corpus)
    out = Path(out)
    evaluation = evaluated(monitor, corpus, threshold=threshold, lag=lag)
    comparison = None
    if train_corpus is not None:
        comparison = compare(
            train_corpus,
            corpus,
            out,
            d=monitor.info.d if monitor.n_states else None,
            features=monitor.comparison_features,
            seeds=seeds,
            false_alarm_rate=monitor.rule.false_alarm_rate or DEFAULT_FALSE_ALARM_RATE,
            on_fit=on_fit,
        )
    summary = write_evaluation(evaluation, out, monitor_file=monitor_file, comparison=comparison)
    return EvaluationResult(summary, out / "index.md", comparison)
