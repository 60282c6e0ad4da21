"""annotate: another agent's Q-values for logged runs. The verb lives in recorders.annotate
(the record extra: it loads the agent); this is its door in the pipeline, the one way smarla_logs
reaches it, imported when the verb runs, so that the api names it on an install without the
extra."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

from ..base.callbacks import ignore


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
    untouched); one recorders.annotate.AnnotatedFile per log. See recorders.annotate. `out`
    is whole and alone as every verb's folder (staged_outputs.output_folder): written beside
    it and moved in when every log is annotated; a folder holding anything but an earlier
    annotate's logs refused, that one replaced whole with overwrite."""
    from recorders.annotate import annotate as run

    from ..io.staged_outputs import output_folder

    told = on_file or ignore
    with output_folder(out, verb="annotate", overwrite=overwrite, inputs=list(logs)) as output:
        done = run(
            logs, agent, Path(output.folder), trust_agent=trust_agent, on_start=on_start,
            on_file=lambda one: told(replace(one, written=output.shown(one.written))),
        )  # fmt: skip
    return [replace(one, written=output.shown(one.written)) for one in done]
