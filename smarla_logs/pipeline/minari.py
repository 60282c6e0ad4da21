"""import minari and export minari: Minari datasets both ways. The verbs live in
recorders.minari_io (the record extra); this is their door in the pipeline, the one way
smarla_logs reaches them, imported when one runs, so that the api names them on an install
without the extra."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


def export_minari(logs: Sequence[str | Path], dataset_id: str, *, overwrite: bool = False):
    """A local Minari dataset of the logs' episodes (recorders.minari_io's export: the
    dataset, and the damage of its source logs); a dataset of that id refused unless
    overwrite (then replaced whole)."""
    from recorders.minari_io import export_minari as run

    return run(logs, dataset_id, overwrite=overwrite)


def import_minari(
    dataset_id: str,
    out: str | Path,
    *,
    unsafe_when: str | None = None,
    agent: str | None = None,
    overwrite: bool = False,
    trust_agent: bool = False,
):
    """Our logs from a local Minari dataset (recorders.minari_io.Imported), in `out` whole
    and alone as every verb's folder (staged_outputs.output_folder): written beside it and
    moved in when every log is written; a folder holding anything but an earlier import's
    logs refused, that one replaced whole with overwrite."""
    from dataclasses import replace

    from recorders.minari_io import import_minari as run

    from ..io.staged_outputs import output_folder

    with output_folder(out, verb="import minari", overwrite=overwrite) as output:
        imported = run(
            dataset_id, Path(output.folder), unsafe_when=unsafe_when, agent=agent,
            trust_agent=trust_agent,
        )  # fmt: skip
    return replace(imported, files=[output.shown(path) for path in imported.files])
