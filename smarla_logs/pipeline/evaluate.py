"""evaluate: a monitor measured on test logs, its report (tables, plots, index.md, index.html,
summary.json) written once, with the comparison of monitors in it when training logs are
given."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..corpus import check_same_recording
from ..monitors import DEFAULT_FALSE_ALARM_RATE, Monitor
from .compare import compare_into
from .inputs import Logs, as_corpus, input_paths, monitor_for, seen_episodes, seen_in_training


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
    allow_training_episodes: bool = False,
    overwrite: bool = False,
) -> EvaluationResult:
    """The evaluation of a monitor on test logs into `out` (tables, plots, index.md,
    index.html, summary.json). threshold=None: alarms by the monitor's own rule; a number: the
    paper's fixed rule. With `train` (the monitor's training logs): the comparison of monitors
    at the monitor's budget and level too, its section in index.md and summary.json (seeds as
    compare's). monitor_file: the monitor's path for the commands index.html gives (default:
    `monitor` when it is a path). Episodes the monitor was fitted or calibrated on, and with
    `train` episodes of those logs, are refused (a TrainingEpisodesError) unless
    allow_training_episodes: then summary.json's training_episodes counts them, and a warning
    in every output. `out` holding anything is refused unless it is an earlier output and
    overwrite (then replaced whole); the report appears whole when it is done
    (staged_outputs)."""
    from ..evaluation.report import evaluate as evaluated
    from ..evaluation.report import write_evaluation
    from ..io.staged_outputs import check_output_folder, output_folder

    if monitor_file is None and isinstance(monitor, str | Path):
        monitor_file = monitor
    inputs = input_paths(logs, monitor, monitor_file) + (input_paths(train) if train else [])
    check_output_folder(out, overwrite=overwrite, inputs=inputs)
    monitor = monitor_for(monitor, logs, "evaluate")
    corpus = as_corpus(logs, allow_mixed_agents=True)
    train_corpus = None
    if train is not None:
        train_corpus = as_corpus(train)
        monitor.check_fits(train_corpus)
        check_same_recording(train_corpus, corpus)
    seen = seen_episodes(monitor, corpus, allow_training_episodes, "evaluate")
    if train_corpus is not None:
        seen_in_training(train_corpus, corpus, allow_training_episodes)
    with output_folder(out, verb="evaluate", overwrite=overwrite, inputs=inputs) as output:
        evaluation = evaluated(monitor, corpus, threshold=threshold, lag=lag).with_seen(seen)
        comparison = None
        if train_corpus is not None:
            comparison = compare_into(
                output.folder,
                train_corpus,
                corpus,
                d=monitor.info.d if monitor.n_states else None,
                features=monitor.comparison_features,
                seeds=seeds,
                false_alarm_rate=monitor.rule.false_alarm_rate or DEFAULT_FALSE_ALARM_RATE,
                on_fit=on_fit,
                allow_training_episodes=allow_training_episodes,
            )
        if train_corpus is not None:  # its training logs' damage, said as the test logs' is
            evaluation.warnings = [*evaluation.warnings, *train_corpus.damage_warnings()]
        summary = write_evaluation(
            evaluation, output.folder, monitor_file=monitor_file, comparison=comparison
        )
        output.warnings.extend(summary["warnings"])
    return EvaluationResult(summary, Path(out) / "index.md", comparison)
