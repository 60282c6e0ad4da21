"""train-agent: an SB3 DQN trained by a case's recipe (recorders.training, the record extra)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .. import jsonout
from ..atomic import atomic_write_text
from ..errors import RecordingError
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
) -> TrainedAgent:
    """An SB3 DQN trained by the case's recipe (`steps` overrides its budget), keeping the
    checkpoint whose greedy unsafe rate fits the band; the zip at `out`, its report beside."""
    import dataclasses

    from recorders.training import train_agent as train

    study, out = case(case_name), Path(out)
    if study.recipe is None:
        raise RecordingError(
            f"case {study.name!r} has no training recipe; train its agent yourself"
        )
    report = train(study, steps or study.recipe.total_steps, out, seed=seed, on_screen=on_screen)
    report_file = out.with_suffix(".json")
    atomic_write_text(report_file, jsonout.dumps(dataclasses.asdict(report)))
    return TrainedAgent(study, report, report_file)
