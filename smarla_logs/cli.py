"""The `smarla` command. Any SmarlaError becomes one line on stderr and exit code 1."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from .errors import SmarlaError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Record RL episodes to MCAP and monitor them with SMARLA.")
console = Console()
err_console = Console(stderr=True)

REPO_ROOT = Path(__file__).resolve().parents[1]
SHIPPED_AGENTS = REPO_ROOT / "sample_logs" / "agents"

LogPaths = Annotated[list[Path], typer.Argument(help="MCAP log files or folders of them")]


def progress_bar() -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.fields[note]}"), TimeElapsedColumn(), console=err_console,
                    transient=False)


def shipped_agent(case: str) -> Path:
    from recorders.cases import get_case

    path = SHIPPED_AGENTS / f"{get_case(case).name}.zip"
    if not path.is_file():
        raise SmarlaError(f"{path}: no shipped agent for {case}; pass --agent")
    return path


# -- recording ---------------------------------------------------------------------------------
@app.command()
def record(
    case: Annotated[str, typer.Argument(help="cartpole, mountaincar or highway")],
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    episodes: Annotated[int, typer.Option(help="number of episodes")] = 100,
    seed: Annotated[int, typer.Option(help="base seed: episode i uses seed + i")] = 0,
    agent: Annotated[Path | None, typer.Option(help="SB3 DQN zip (default: shipped)")] = None,
    shard_size: Annotated[int, typer.Option(help="episodes per file")] = 500,
    jobs: Annotated[int, typer.Option(help="parallel recording processes")] = 1,
    overwrite: Annotated[bool, typer.Option(help="replace existing files")] = False,
) -> None:
    """Record greedy episodes of a trained agent to MCAP logs."""
    from recorders.recorder import record as record_episodes

    agent_path = agent or shipped_agent(case)
    unsafe_count = [0, 0]
    # Started on the first finished episode, so set-up errors print alone, without a bar.
    progress = progress_bar()
    task = progress.add_task(f"recording {case}", total=episodes, note="")

    def on_episode(unsafe: bool) -> None:
        if unsafe_count[0] == 0:
            progress.start()
        unsafe_count[0] += 1
        unsafe_count[1] += int(unsafe)
        progress.update(task, advance=1, note=f"{unsafe_count[1]} unsafe")

    try:
        files = record_episodes(case, agent_path, episodes, seed, out, shard_size=shard_size,
                                jobs=jobs, overwrite=overwrite, on_episode=on_episode)
    finally:
        progress.stop()
    rate = unsafe_count[1] / max(1, unsafe_count[0])
    console.print(f"wrote {len(files)} file(s) to {out}: {unsafe_count[0]} episodes, "
                  f"{unsafe_count[1]} unsafe ({rate:.1%})")


@app.command("train-agent")
def train_agent(
    case: Annotated[str, typer.Argument(help="cartpole, mountaincar or highway")],
    out: Annotated[Path, typer.Option("--out", help="where to write the agent zip")],
    steps: Annotated[int | None, typer.Option(help="training budget (default: recipe)")] = None,
    seed: Annotated[int, typer.Option(help="training seed")] = 0,
) -> None:
    """Train an SB3 DQN, keeping the checkpoint whose greedy unsafe rate fits the band."""
    from recorders.cases import get_case
    from recorders.training import train_agent as train

    study = get_case(case)
    recipe = study.recipe
    total = steps or recipe.total_steps
    with progress_bar() as progress:
        task = progress.add_task(f"training {study.name}", total=total, note="")

        def on_screen(screen) -> None:
            progress.update(task, completed=screen.steps,
                            note=f"checkpoint {screen.steps}: {screen.unsafe_rate:.1%} unsafe, "
                                 f"mean length {screen.mean_length:.1f}")

        report = train(study, total, out, seed=seed, on_screen=on_screen)
    import dataclasses

    out.with_suffix(".json").write_text(json.dumps(dataclasses.asdict(report), indent=1))
    table = Table(title=f"{study.name}: greedy screens on {recipe.screen_episodes} held-out seeds")
    for column in ("steps", "unsafe rate", "mean length", "mean return", "kept"):
        table.add_column(column, justify="right")
    for screen in report.screens:
        table.add_row(str(screen.steps), f"{screen.unsafe_rate:.1%}", f"{screen.mean_length:.1f}",
                      f"{screen.mean_return:.2f}", "<-" if screen is report.chosen else "")
    console.print(table)
    low, high = recipe.band
    verdict = "inside" if report.in_band else "OUTSIDE (nearest kept; try another --seed)"
    console.print(f"kept the {report.chosen.steps}-step checkpoint: "
                  f"{report.chosen.unsafe_rate:.1%} unsafe, {verdict} the band "
                  f"{low:.0%}-{high:.0%} -> {out} (report: {out.with_suffix('.json')})")


# -- inspection --------------------------------------------------------------------------------
def file_summary(path: str, meta, columns, report) -> dict:
    lengths = np.diff(columns.offsets)
    return {
        "file": path, "case": meta.case, "agent": meta.agent_name,
        "agent_sha256": meta.agent_sha256, "episodes": int(len(lengths)),
        "unsafe": int(columns.unsafe.sum()), "steps": int(lengths.sum()),
        "length_mean": float(lengths.mean()) if len(lengths) else 0.0,
        "length_min": int(lengths.min()) if len(lengths) else 0,
        "length_max": int(lengths.max()) if len(lengths) else 0,
        "intact": report.intact, "footer_found": report.footer_found,
        "problems": report.problems, "lost": [vars(lost) for lost in report.lost],
    }


@app.command()
def inspect(
    logs: LogPaths,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON instead of a table")] = False,
    check: Annotated[bool, typer.Option(help="list damage; exit 2 if files are damaged but no "
                                             "episode was lost, 3 if episodes were lost")] = False,
) -> None:
    """Summarise log files: episodes, unsafe, steps, lengths, case, agent, damage."""
    from .corpus import expand_paths, read_columns

    files = expand_paths(logs)
    if not files:
        raise SmarlaError("no .mcap logs found in the given paths")
    summaries = [file_summary(str(path), *read_columns(path)) for path in files]
    if as_json:
        print(json.dumps({"files": summaries, "total": _totals(summaries)}, indent=2))
    else:
        _print_inspect_table(summaries, check)
    if check and any(s["lost"] for s in summaries):
        raise typer.Exit(3)
    if check and not all(s["intact"] for s in summaries):
        raise typer.Exit(2)


def _totals(summaries: list[dict]) -> dict:
    episodes = sum(s["episodes"] for s in summaries)
    steps = sum(s["steps"] for s in summaries)
    return {"files": len(summaries), "episodes": episodes,
            "unsafe": sum(s["unsafe"] for s in summaries), "steps": steps,
            "length_mean": steps / episodes if episodes else 0.0,
            "lost": sum(len(s["lost"]) for s in summaries)}


def _print_inspect_table(summaries: list[dict], check: bool) -> None:
    table = Table(title="smarla logs")
    for column in ("file", "case", "agent", "episodes", "unsafe", "steps", "length mean/min/max",
                   "state"):
        table.add_column(column, justify="left" if column in ("file", "case", "agent") else
                         "right")
    for s in summaries:
        if s["intact"]:
            state = "intact"
        elif s["lost"]:
            state = f"{len(s['lost'])} lost" + ("" if s["footer_found"] else ", no footer")
        else:
            state = "recovered" + ("" if s["footer_found"] else " (no footer)")
        table.add_row(Path(s["file"]).name, s["case"], s["agent"], str(s["episodes"]),
                      str(s["unsafe"]), str(s["steps"]),
                      f"{s['length_mean']:.1f} / {s['length_min']} / {s['length_max']}", state)
    totals = _totals(summaries)
    table.add_row("total", "", "", str(totals["episodes"]), str(totals["unsafe"]),
                  str(totals["steps"]), f"{totals['length_mean']:.1f}", f"{totals['lost']} lost",
                  style="bold")
    console.print(table)
    if check:
        for s in summaries:
            if s["intact"]:
                console.print(f"{s['file']}: intact ({s['episodes']} episodes)")
            elif not s["lost"]:
                console.print(f"{s['file']}: recovered, all {s['episodes']} episodes intact")
            if not s["footer_found"]:
                console.print(f"{s['file']}: no footer (recording did not finish)")
            for problem in s["problems"]:
                console.print(f"{s['file']}: {problem}")
            for lost in s["lost"]:
                console.print(f"{s['file']}: lost episode {lost['episode_id']} "
                              f"({lost['steps_found']} steps found): {lost['reason']}")


# -- monitoring --------------------------------------------------------------------------------
def fit_monitor(corpus, d: float | None, features: str, trees: int, seed: int, out: Path):
    """Chooses d when none is given, fits, saves, and prints the hold-out report."""
    from .levels import DEFAULT_STATE_TARGETS, choose_level
    from .monitor import SafetyMonitor

    if d is None:
        with progress_bar() as progress:
            task = progress.add_task("choosing level d", total=len(DEFAULT_STATE_TARGETS),
                                     note="")

            def on_trial(trial) -> None:
                progress.update(task, advance=1, note=f"d={trial.d:.4g}: {trial.n_states} "
                                f"states, F1 {trial.holdout_macro_f1:.3f}")

            d, trials = choose_level(corpus, features, n_trees=trees, seed=seed,
                                     on_trial=on_trial)
        for trial in trials:
            console.print(f"  d={trial.d:.4g}: {trial.n_states} abstract states, hold-out macro "
                          f"F1 {trial.holdout_macro_f1:.3f}")
        console.print(f"chose d={d:.4g} (best hold-out macro F1; ties go to the finer level)")
    monitor = SafetyMonitor.fit(corpus, d, features, n_trees=trees, seed=seed)
    try:
        monitor.save(out)
    except OSError as exc:
        raise SmarlaError(f"{out}: cannot write the monitor ({exc.strerror or exc})") from None
    info = monitor.info
    report = info.holdout_report
    table = Table(title=f"{info.case}: hold-out ({report.get('n_test', 0)} episodes) of the "
                        f"{info.train_episodes}-episode corpus")
    for column in ("class", "precision", "recall", "F1", "support"):
        table.add_column(column, justify="right")
    for name in ("safe", "unsafe", "macro avg", "weighted avg"):
        if name in report:
            row = report[name]
            table.add_row(name, f"{row['precision']:.3f}", f"{row['recall']:.3f}",
                          f"{row['f1-score']:.3f}", str(int(row["support"])))
    console.print(table)
    console.print(f"monitor: d={info.d:.4g}, {monitor.abstraction.n_states} abstract states, "
                  f"{info.features} features, {info.n_trees} trees, trained on "
                  f"{info.train_episodes} episodes ({info.train_unsafe} unsafe) -> {out}")
    return monitor


def replay_to_folder(monitor, corpus, out: Path, threshold: float, lag: bool,
                     alarm_on_unseen: bool):
    """Writes risk.parquet, risk.csv, decisions.csv and prints the per-criterion summary."""
    from .monitor import check_corpus_fits
    from .replay import confusion_summary
    from .replay import replay as run_replay

    check_corpus_fits(corpus, monitor.info.case, monitor.info.n_actions)
    if corpus.metadata[0].agent_sha256 != monitor.info.agent_sha256:
        err_console.print("warning: these logs were recorded with another agent than the "
                          "monitor's training logs")
    risk, decisions = run_replay(monitor, corpus, threshold, lag=lag,
                                 alarm_on_unseen=alarm_on_unseen)
    try:
        out.mkdir(parents=True, exist_ok=True)
        risk.to_parquet(out / "risk.parquet", index=False)
        risk.to_csv(out / "risk.csv", index=False)
        decisions.to_csv(out / "decisions.csv", index=False)
    except OSError as exc:
        raise SmarlaError(f"{out}: cannot write results ({exc.strerror or exc})") from None
    summary = confusion_summary(decisions)
    table = Table(title=f"{monitor.info.case}: {corpus.n_episodes} episodes "
                        f"({int(corpus.unsafe.sum())} unsafe), T={threshold}")
    for column in summary.columns:
        table.add_column(column, justify="right")
    for row in summary.itertuples(index=False):
        table.add_row(row.criterion, str(row.TP), str(row.FP), str(row.FN), str(row.TN),
                      f"{row.recall:.3f}", f"{row.fp_rate:.3f}", f"{row.mean_alarm_step:.1f}")
    console.print(table)
    console.print(f"wrote {out}/risk.parquet, risk.csv ({len(risk)} steps), decisions.csv")
    return summary


@app.command()
def train(
    logs: LogPaths,
    out: Annotated[Path, typer.Option("--out", help="monitor file to write (.npz)")],
    d: Annotated[float | None, typer.Option("--d", help="abstraction level (default: chosen "
                                                      "by hold-out F1)")] = None,
    features: Annotated[str, typer.Option(help="presence or frequency")] = "presence",
    trees: Annotated[int, typer.Option(help="trees in the random forest")] = 100,
    seed: Annotated[int, typer.Option(help="random seed of split and forest")] = 0,
) -> None:
    """Train a SMARLA monitor on a log corpus (70/30 hold-out report, then fit on all)."""
    from .corpus import load_corpus

    corpus = load_corpus(logs)
    _warn_lost(corpus)
    fit_monitor(corpus, d, features, trees, seed, out)


@app.command()
def replay(
    monitor_file: Annotated[Path, typer.Argument(metavar="MONITOR", help="monitor file")],
    logs: LogPaths,
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    threshold: Annotated[float, typer.Option(help="decision threshold T")] = 0.5,
    lag: Annotated[bool, typer.Option(help="score steps 0..t-1 at t (the authors' code)")] = False,
    alarm_on_unseen: Annotated[bool, typer.Option(help="an unseen abstract state alarms")] = False,
) -> None:
    """Replay logs through a monitor: risk.parquet/.csv, decisions.csv, summary table."""
    from .corpus import load_corpus
    from .monitor import SafetyMonitor

    monitor = SafetyMonitor.load(monitor_file)
    corpus = load_corpus(logs, allow_mixed_agents=True)
    _warn_lost(corpus)
    replay_to_folder(monitor, corpus, out, threshold, lag, alarm_on_unseen)


@app.command()
def analyse(
    samples: Annotated[Path, typer.Argument(help="folder of CASE/train and CASE/test corpora")],
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    threshold: Annotated[float, typer.Option(help="decision threshold T")] = 0.5,
) -> None:
    """The whole analysis per CASE: train (level chosen automatically), replay, evaluate, and a
    Rerun recording of a safe, an unsafe and a false-positive test episode."""
    import pandas as pd

    from .corpus import load_corpus
    from .evaluation.report import markdown_table, write_report

    cases = sorted(p for p in samples.iterdir() if (p / "train").is_dir() and (p / "test").is_dir())
    if not cases:
        raise SmarlaError(f"{samples}: no CASE/train and CASE/test folders")
    summaries = []
    for case_dir in cases:
        console.rule(case_dir.name)
        case_out = out / case_dir.name
        monitor_file = case_out / "monitor.npz"
        monitor = fit_monitor(load_corpus([case_dir / "train"]), None, "presence", 100, 0,
                              monitor_file)
        test = load_corpus([case_dir / "test"])
        summary = replay_to_folder(monitor, test, case_out / "replay", threshold, False, False)
        write_report(monitor, test, case_out / "report", threshold)
        viz(monitor_file, [case_dir / "test"], case_out / f"{case_dir.name}.rrd", None,
            threshold, case_out / "pictures", None)
        summary.insert(0, "case", case_dir.name)
        summary.insert(1, "d", monitor.info.d)
        summary.insert(2, "abstract_states", monitor.abstraction.n_states)
        summaries.append(summary)
    table = pd.concat(summaries, ignore_index=True)
    table.to_csv(out / "summary.csv", index=False)
    lines = ["# smarla analysis", "", f"`smarla analyse {samples} --out {out}`, threshold "
             f"{threshold}. Per case: `monitor.npz`, `replay/` (risk and decisions), `report/` "
             "(evaluation with plots), `CASE.rrd` (open with `rerun`), `pictures/`.", "",
             markdown_table(table), ""]
    lines += [f"- [{c.name} report]({c.name}/report/index.md)" for c in cases]
    (out / "index.md").write_text("\n".join(lines) + "\n")
    console.print(f"wrote {out}/index.md and summary.csv")


# -- evaluation --------------------------------------------------------------------------------
@app.command()
def evaluate(
    monitor_file: Annotated[Path, typer.Argument(metavar="MONITOR", help="monitor file")],
    logs: LogPaths,
    out: Annotated[Path, typer.Option("--out", help="report folder")],
    threshold: Annotated[float, typer.Option(help="decision threshold T")] = 0.5,
    lag: Annotated[bool, typer.Option(help="score steps 0..t-1 at t (the authors' code)")] = False,
) -> None:
    """The paper's evaluation of a monitor on test logs: tables, plots, index.md, summary.json."""
    from .corpus import load_corpus
    from .evaluation.report import write_report
    from .monitor import SafetyMonitor

    monitor = SafetyMonitor.load(monitor_file)
    corpus = load_corpus(logs, allow_mixed_agents=True)
    _warn_lost(corpus)
    summary = write_report(monitor, corpus, out, threshold, lag)
    _print_decisions(summary, threshold)
    console.print(f"report: {out / 'index.md'}")


@app.command("select-level")
def select_level(
    logs: LogPaths,
    test: Annotated[list[Path] | None, typer.Option(help="test logs for step 2 (default: the "
                                                         "hold-out episodes)")] = None,
    features: Annotated[str, typer.Option(help="presence or frequency")] = "presence",
    trees: Annotated[int, typer.Option(help="trees in the random forest")] = 100,
    seed: Annotated[int, typer.Option(help="random seed")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="print the search as JSON")] = False,
) -> None:
    """RQ4: coarse-to-fine search over d (hold-out macro F1), then the earliest plateau."""
    from .corpus import load_corpus

    search = run_level_search(load_corpus(logs), load_corpus(test) if test else None, features,
                              trees, seed)
    if as_json:
        print(json.dumps(search.to_dict(), indent=1))


def run_level_search(train_corpus, test_corpus, features: str, trees: int, seed: int):
    from .evaluation.level_search import search_levels

    table = Table(title="abstraction-level search")
    for column in ("stage", "d", "abstract states", "hold-out macro F1", "plateau t",
                   "final F1"):
        table.add_column(column, justify="right")
    with progress_bar() as progress:
        task = progress.add_task("level search", total=None, note="")

        def on_trial(trial) -> None:
            progress.update(task, advance=1, note=f"d={trial.d:.4g} ({trial.n_states} states)")

        search = search_levels(train_corpus, test_corpus, features, n_trees=trees, seed=seed,
                               on_trial=on_trial)
    for trial in sorted(search.trials, key=lambda trial: trial.d):
        table.add_row(trial.stage, f"{trial.d:.4g}", str(trial.n_states),
                      f"{trial.holdout_macro_f1:.3f}",
                      "" if trial.plateau_t is None else str(trial.plateau_t),
                      "" if trial.final_macro_f1 is None else f"{trial.final_macro_f1:.3f}")
    console.print(table)
    console.print(f"chosen d={search.chosen_d:.4g}: earliest plateau among the levels within "
                  f"0.01 of the best hold-out F1 (plateau on the {search.operation_set})")
    return search


@app.command()
def reproduce(
    out: Annotated[Path, typer.Option("--out", help="run folder (stages are cached in it)")],
    case: Annotated[list[str] | None, typer.Option(help="case(s); default: all three")] = None,
    scale: Annotated[str, typer.Option(help="paper (2200/1000, 4000/1000), small or "
                                            "tiny")] = "paper",
    train_agents: Annotated[bool, typer.Option(help="train fresh agents (default: the "
                                                     "shipped ones)")] = False,
    jobs: Annotated[int, typer.Option(help="parallel recording processes")] = 2,
    docs: Annotated[Path | None, typer.Option(help="also write results.md here")] = None,
) -> None:
    """The paper's pipeline end to end per case; writes OUT/results.md beside the paper."""
    import time as time_module

    from recorders.cases import get_case
    from recorders.recorder import record as record_episodes
    from recorders.training import train_agent as train_recipe

    from .evaluation.results_doc import render
    from .reproduce import SCALES, StageRunner, reproduce_case

    if scale not in SCALES:
        raise SmarlaError(f"--scale must be one of {', '.join(SCALES)}")
    cases = [get_case(name).name for name in (case or ["cartpole", "mountaincar", "highway"])]
    out.mkdir(parents=True, exist_ok=True)
    log_file = open(out / "run.log", "a")

    def log(line: str) -> None:
        stamp = time_module.strftime("%H:%M:%S")
        console.print(f"[{stamp}] {line}", highlight=False)
        log_file.write(f"{stamp} {line}\n")
        log_file.flush()

    runner = StageRunner(out, log)
    started = time_module.perf_counter()
    results = {}
    for name in cases:
        study = get_case(name)

        def record_with_bar(case_name, agent_path, n, seed, folder):
            with progress_bar() as progress:
                task = progress.add_task(f"recording {case_name} {folder.name}", total=n,
                                         note="")
                record_episodes(case_name, agent_path, n, seed, folder, jobs=jobs,
                                overwrite=True,
                                on_episode=lambda unsafe: progress.update(task, advance=1))

        def train_fresh(target, study=study):
            report = train_recipe(study, None, target)
            return {"chosen_steps": report.chosen.steps, "unsafe_rate": report.chosen.unsafe_rate,
                    "in_band": report.in_band, "total_steps": study.recipe.total_steps}

        variants = [("default", "presence", False), ("lag", "presence", True)]
        if name == "highway":
            variants.append(("frequency", "frequency", False))
        results[name] = reproduce_case(name, runner, SCALES[scale][name], shipped_agent(name),
                                       record_with_bar, train_fresh if train_agents else None,
                                       jobs, variants)
    total = time_module.perf_counter() - started
    command = ("smarla reproduce" + "".join(f" --case {c}" for c in cases) +
               f" --scale {scale}" + (" --train-agents" if train_agents else "") +
               f" --out {out}")
    text = render(results, command, runner.timings, total)
    (out / "results.md").write_text(text)
    (out / "results.json").write_text(json.dumps({"results": results, "timings": runner.timings,
                                                  "total_seconds": total}, indent=1,
                                                 default=str))
    if docs is not None:
        docs.parent.mkdir(parents=True, exist_ok=True)
        docs.write_text(text)
    log(f"all done in {total / 60:.1f} min: {out / 'results.md'}")
    log_file.close()


# -- visualisation -----------------------------------------------------------------------------
@app.command()
def viz(
    monitor_file: Annotated[Path, typer.Argument(metavar="MONITOR", help="monitor file")],
    logs: LogPaths,
    out: Annotated[Path, typer.Option("--out", help="the .rrd file to write")],
    episodes: Annotated[list[int] | None, typer.Option("--episode", help="episode id(s); "
                        "default: a safe, an unsafe and a false-positive one")] = None,
    threshold: Annotated[float, typer.Option(help="decision threshold T")] = 0.5,
    pictures: Annotated[Path | None, typer.Option(help="also render PNGs of each episode "
                                                      "(scene at the first alarm) here")] = None,
    screenshot: Annotated[Path | None, typer.Option(help="also save a screenshot of the Rerun "
                          "viewer (headless) at the first episode's first alarm")] = None,
) -> None:
    """A Rerun recording of the monitor on chosen episodes: scene, risk band, decision lane."""
    from .corpus import load_corpus
    from .logformat.reader import read_vehicles
    from .monitor import SafetyMonitor, check_corpus_fits
    from .viz.episodes import episode_views, pick_examples
    from .viz.recording import write_recording
    from .viz.render import render_episode

    monitor = SafetyMonitor.load(monitor_file)
    corpus = load_corpus(logs, allow_mixed_agents=True)
    check_corpus_fits(corpus, monitor.info.case, monitor.info.n_actions)
    if episodes:
        position = {int(e): i for i, e in enumerate(corpus.episode_id.tolist())}
        missing = [e for e in episodes if e not in position]
        if missing:
            raise SmarlaError(f"episode {missing[0]} is not in the given logs")
        indices = [position[e] for e in episodes]
        roles = ["chosen"] * len(indices)
        chosen = corpus.subset(indices)
    else:
        indices, roles = None, None
        chosen = corpus
    curves = monitor.risk_curves(chosen)
    if indices is None:
        indices, roles = pick_examples(chosen, curves, threshold)
    else:
        indices = list(range(len(indices)))
    views = episode_views(chosen, curves, indices, roles, threshold)
    vehicles = None
    if monitor.info.case == "highway":
        vehicles = {}
        for view in views:
            vehicles.update(read_vehicles(view.file, {view.episode_id}))
    out.parent.mkdir(parents=True, exist_ok=True)
    write_recording(out, monitor.info.case, views, threshold, corpus, str(monitor_file),
                    vehicles)
    for view in views:
        console.print(f"episode {view.episode_id} ({view.role}): {view.length} steps, "
                      f"{'unsafe' if view.unsafe else 'safe'}, first alarm (upper) "
                      f"{view.first_alarm['upper']}")
    if pictures is not None:
        pictures.mkdir(parents=True, exist_ok=True)
        for view in views:
            step = view.first_alarm["upper"] if view.first_alarm["upper"] is not None else (
                view.length - 1)
            render_episode(pictures / f"{monitor.info.case}-episode{view.episode_id}.png",
                           monitor.info.case, view, step, threshold,
                           (vehicles or {}).get(view.episode_id))
        console.print(f"pictures in {pictures}")
    if screenshot is not None:
        from .viz.recording import TIMELINE
        from .viz.screenshot import viewer_screenshot

        first = views[0]
        step = first.first_alarm["upper"]
        viewer_screenshot(out, screenshot, TIMELINE, first.length - 1 if step is None else step)
        console.print(f"screenshot: {screenshot}")
    console.print(f"wrote {out} (open with: rerun {out})")


def _print_decisions(summary: dict, threshold: float) -> None:
    table = Table(title=f"{summary['case']}: decisions at T={threshold}")
    columns = ("criterion", "TP", "FP", "FN", "decision_min", "decision_avg", "decision_max",
               "remaining_pct_avg")
    for column in columns:
        table.add_column(column, justify="right")
    for row in summary["decision_table"]:
        if row["threshold"] == threshold:
            table.add_row(*[f"{row[c]:.2f}" if isinstance(row[c], float) else str(row[c])
                            for c in columns])
    console.print(table)


def _warn_lost(corpus) -> None:
    lost = corpus.lost()
    if lost:
        err_console.print(f"warning: {len(lost)} incomplete episode(s) skipped, e.g. "
                          f"{lost[0][0]}: episode {lost[0][1].episode_id} ({lost[0][1].reason})")


def main() -> None:
    try:
        # Without standalone mode click returns Exit codes instead of raising them.
        code = app(standalone_mode=False)
        sys.exit(code if isinstance(code, int) else 0)
    except SmarlaError as exc:
        err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
        sys.exit(1)
    except KeyboardInterrupt:
        err_console.print("interrupted")
        sys.exit(130)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except Exception as exc:  # click usage errors arrive here with standalone_mode=False
        import click

        if isinstance(exc, click.ClickException):
            exc.show()
            sys.exit(exc.exit_code)
        raise


if __name__ == "__main__":
    main()
