"""annotate: another agent's Q-values for logged runs. The verb lives in recorders.annotate
(the record extra: it loads the agent); this is its door in the pipeline, the one way smarla_logs
reaches it, imported when the verb runs, so that the api names it on an install without the
extra."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path


def annotate(
    logs: Sequence[str | Path],
    agent: str | Path,
    out: str | Path,
    *,
    overwrite: bool = False,
    trust_agent: bool = False,
    on_start: Callable[[int], None] | None = None,
    on_file: Callable[[object], None] | None = None,
) -> list:
    """An agent's Q-values for every logged observation, as new logs in `out` (the originals
    untouched); one recorders.annotate.AnnotatedFile per log. See recorders.annotate."""
    from recorders.annotate import annotate as run

    return run(
        logs, agent, Path(out), overwrite=overwrite, trust_agent=trust_agent,
        on_start=on_start, on_file=on_file,
    )  # fmt: skip
