"""train-agent: an SB3 DQN trained by a case's recipe (recorders.training, the record extra)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..base.errors import RecordingError
from ..io.atomic import atomic_write_text
from .record import case


@dataclass
class TrainedAgent:
    study: object  # the case (its recipe says the band the checkpoint was screened against)
    report: object  # recorders.training.TrainingReport
    report_file: Path  # the report as JSON, beside the agent zip


def train_agent(
    case_name: str,
    out: str | Path,
    *,
    steps: int | None = None,
    seed: int | None = None,
    on_screen: Callable[[object], None] | None = None,
    overwrite: bool = False,
) -> TrainedAgent:
    """An SB3 DQN trained by the case's recipe (`steps` overrides its budget), keeping the
    checkpoint whose greedy unsafe rate fits the band; the zip at `out`, its report beside
    (either there already: refused before the training, unless overwrite)."""
    import dataclasses

    from recorders.training import train_agent as train

    from ..base import jsonout  # numpy and pandas: for the report, after the training
    from ..io.staged_outputs import check_file_output, output_file

    study, out = case(case_name), Path(out)
    if study.recipe is None:
        raise RecordingError(
            f"case {study.name!r} has no training recipe; train its agent yourself"
        )
    report_file = out.with_suffix(".json")
    for path in (out, report_file):
        check_file_output(path, overwrite=overwrite)
    # The zip's lock held while it trains: a second run into it is refused, not raced.
    with output_file(out, overwrite=overwrite) as temporary:
        total = steps or study.recipe.total_steps
        report = train(study, total, temporary, seed=seed, on_screen=on_screen)
        with output_file(report_file, overwrite=overwrite) as report_temporary:
            atomic_write_text(report_temporary, jsonout.dumps(dataclasses.asdict(report)))
    return TrainedAgent(study, report, report_file)
