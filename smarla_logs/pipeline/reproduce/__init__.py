"""reproduce: the paper's pipeline per case (stages.py's cached stages, beside this module), with
the recording side (recorders/, the record extra) handed to it, and its results pages."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ...base import jsonout
from ...base.callbacks import ignore
from ...base.errors import RecordingError, SettingsError
from ...io.atomic import atomic_write_text

if TYPE_CHECKING:  # reproduce (and its stages) load only when a reproduce runs
    from .stages import Reproduced


def check_reproduce(cases: Sequence[str] | None, scale: str) -> list[str]:
    """reproduce's refusals, before anything runs (the CLI's too); the cases' names (default:
    the paper's three), each a paper case in any case of letters, with or without dashes."""
    from ...evaluation.paper import CASES, SCALES

    names = [c.lower().replace("-", "") for c in (cases or CASES)]
    unknown = [c for c, name in zip(cases or CASES, names, strict=True) if name not in CASES]
    if unknown:
        raise SettingsError(
            f"{unknown[0]!r} is not one of the paper's cases ({', '.join(CASES)})",
            setting="cases",
        )
    if scale not in SCALES:
        raise SettingsError(f"scale {scale!r}: one of {', '.join(SCALES)}", setting="scale")
    return names


def reproduce(
    out: str | Path,
    cases: Sequence[str] | None = None,
    scale: str = "paper",
    train_agents: bool = False,
    *,
    jobs: int = 2,
    docs: str | Path | None = None,
    log: Callable[[str], None] | None = None,
    on_progress: Callable[[str, int, int], None] | None = None,
    overwrite: bool = False,
) -> Reproduced:
    """The paper's pipeline per case (recording, level search, fit, evaluate, the calibrated
    monitor and the comparison), each stage cached in `out`; writes out/results.md and .json
    (and `docs`, with the results-discussion.md beside it appended). on_progress(description,
    done, total) follows recordings and trainings. Returns a reproduce.Reproduced: the files,
    each case's results, `.to_dict()` their headline numbers. `out` is a cache a later
    reproduce into it resumes; a folder holding anything else is refused unless it is
    another command's output and overwrite (then emptied first), and results.md/.json are
    there only once a run finishes."""
    from ...io.staged_outputs import resumable_folder

    names = check_reproduce(cases, scale)  # before the recording side loads

    out, log, progress = Path(out), log or ignore, on_progress or ignore
    with resumable_folder(out, verb="reproduce", overwrite=overwrite, results=RESULTS,
                          earlier=stages_cached) as out:  # fmt: skip
        return _reproduce(out, names, scale, train_agents, jobs=jobs, docs=docs, log=log,
                          progress=progress)  # fmt: skip


RESULTS = ("results.md", "results.json")


def stages_cached(out: Path) -> bool:
    """Whether `out` is a reproduce cache of a version before manifests (CASE/.stages/)."""
    return any((case / ".stages").is_dir() for case in out.iterdir() if case.is_dir())


def _reproduce(out: Path, names, scale, train_agents, *, jobs, docs, log, progress):
    from recorders.agents import shipped_agent
    from recorders.cases import get_case
    from recorders.recorder import record as record_episodes
    from recorders.training import train_agent as train_recipe

    from ...evaluation.paper import COMPARISON_SEEDS, DEFAULT_VARIANTS, SCALES, VARIANTS
    from ...evaluation.results_doc import render
    from .stages import Reproduced, StageRunner, reproduce_case

    runner = StageRunner(out, log)
    started = time.perf_counter()
    results = {}
    for name in names:
        study = get_case(name)

        def record(case_name, agent_path, n, seed, *, out_dir):
            folder = out_dir
            done = [0]
            description = f"recording {case_name} {folder.name}"

            def on_episode(_unsafe: bool) -> None:
                done[0] += 1
                progress(description, done[0], n)

            # Resumed, in files of 100 episodes: a run killed during a long recording (a case
            # at the paper's scale can take hours on 2 cores) keeps what it had finished.
            files = record_episodes(
                case_name, agent_path, n, seed, out_dir=folder, shard_size=100, jobs=jobs,
                resume=True, on_episode=on_episode,
                on_note=lambda line: log(f"{description}: {line}"),
            )  # fmt: skip
            for stale in set(folder.glob("*.mcap")) - set(files):  # of another size or layout
                stale.unlink()

        def train_fresh(target, study=study):
            total = study.recipe.total_steps
            report = train_recipe(
                study,
                None,
                target,
                on_screen=lambda screen: progress(f"training {study.name}", screen.steps, total),
            )
            return {
                "chosen_steps": report.chosen.steps,
                "unsafe_rate": report.chosen.unsafe_rate,
                "in_band": report.in_band,
                "total_steps": total,
            }

        agent = shipped_agent(name)
        if agent is None:
            raise RecordingError(f"{name}: no shipped agent for this case")
        results[name] = reproduce_case(
            name,
            runner,
            SCALES[scale][name],
            agent,
            record=record,
            train_agent=train_fresh if train_agents else None,
            jobs=jobs,
            variants=list(VARIANTS.get(name, DEFAULT_VARIANTS)),
            comparison_seeds=COMPARISON_SEEDS[scale],
        )
    total = time.perf_counter() - started
    command = (
        "smarla reproduce"
        + "".join(f" --case {c}" for c in names)
        + f" --scale {scale}"
        + (" --train-agents" if train_agents else "")
        + f" --out {out}"
    )
    # The hand-written discussion kept beside the results page it is appended to.
    beside = Path(docs).with_name("results-discussion.md") if docs else None
    discussion = beside.read_text() if beside and beside.is_file() else ""
    text = render(results, command, runner.timings, total, discussion=discussion)
    atomic_write_text(out / RESULTS[0], text)
    atomic_write_text(
        out / RESULTS[1],
        jsonout.dumps({"results": results, "timings": runner.timings, "total_seconds": total}),
    )
    if docs is not None:
        atomic_write_text(Path(docs), text)
    log(f"all done in {total / 60:.1f} min: {out / 'results.md'}")
    return Reproduced(
        out=out,
        results_md=out / "results.md",
        results_json=out / "results.json",
        docs=None if docs is None else Path(docs),
        total_seconds=total,
        cases=results,
    )
