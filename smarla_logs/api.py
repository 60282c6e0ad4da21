"""The pipeline as plain functions: fit, replay, viz, analyse, and reproduce (the one that
records, so the one that needs the `record` extra).

Each returns its results and prints nothing; progress and warnings go to optional callbacks.
The `smarla` commands are these functions plus argument parsing and printing.

    from smarla_logs import api
    fitted = api.fit(["logs/train"], out="my.monitor")
    replayed = api.replay(fitted.monitor, ["logs/test"], out="replay")
    api.viz(fitted.monitor, ["logs/test"], out="episodes.rrd")
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from .atomic import atomic_write_text, save_with
from .calibration import DEFAULT_FALSE_ALARM_RATE, AlarmRule
from .corpus import Corpus, load_corpus
from .errors import SmarlaError
from .monitor import SafetyMonitor, check_corpus_fits, load_monitor
from .settings import DEFAULT_MODEL, DEFAULT_SEED, forest_settings

Logs = Sequence[str | Path] | Corpus
Warn = Callable[[str], None]


def _corpus(logs: Logs, allow_mixed_agents: bool = False) -> Corpus:
    if isinstance(logs, Corpus):
        return logs
    return load_corpus(list(logs), allow_mixed_agents=allow_mixed_agents)


def _monitor(monitor: SafetyMonitor | str | Path) -> SafetyMonitor:
    """A monitor (SMARLA's or the hybrid) or the path of its file."""
    return load_monitor(monitor) if isinstance(monitor, str | Path) else monitor


def _ignore(_: str) -> None:
    pass


# -- fit --------------------------------------------------------------------------------------
def choose_level(
    logs: Logs,
    *,
    model: str = DEFAULT_MODEL,
    features: str | None = None,
    trees: int | None = None,
    seed: int = DEFAULT_SEED,
    false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
    train_on: str | None = None,
    on_trial: Callable[[object], None] | None = None,
):
    """The abstraction level by early warning at the budget on the calibration episodes
    (a WarningLevelSearch: its trials, chosen_d, at_edge), with the model alone. features,
    trees and train_on are SMARLA's: given with the hybrid, an error."""
    from .evaluation.warning_level_search import search_warning_levels

    forest = forest_settings(model, features, trees, train_on)
    return search_warning_levels(
        _corpus(logs),
        forest.features,
        n_trees=forest.trees,
        seed=seed,
        false_alarm_rate=false_alarm_rate,
        train_on=forest.train_on,
        on_trial=on_trial,
        model=model,
    )


def level_edge_warning(search) -> str:
    return (
        f"the chosen level d={search.chosen_d:.4g} ({search.chosen.n_states} abstract states) "
        "is at the edge of the searched range; a level outside it may warn better"
    )


@dataclass
class FitResult:
    monitor: SafetyMonitor
    corpus: Corpus
    search: object | None  # the level search, when the level was chosen here
    warnings: list[str] = field(default_factory=list)
    saved_to: Path | None = None


def fit(
    logs: Logs,
    out: str | Path | None = None,
    *,
    d: float | None = None,
    model: str = DEFAULT_MODEL,
    features: str | None = None,
    trees: int | None = None,
    seed: int = DEFAULT_SEED,
    false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
    train_on: str | None = None,
    on_trial: Callable[[object], None] | None = None,
    on_progress: Callable[[str, int, int, str], None] | None = None,
) -> FitResult:
    """Fits on 70% of the episodes and calibrates the alarm rule on the rest; without d, the
    level is chosen by calibrated early warning where the monitor's design reads abstract
    states; saves to `out` when given. on_progress(phase, done, total, doing) follows the fit
    (phases "design" and "level"). features, trees and train_on are SMARLA's settings: given
    with the hybrid, they are an error, not ignored."""
    from .evaluation.rule_checks import rule_warnings
    from .evaluation.warning_level_search import fit_default

    forest = forest_settings(model, features, trees, train_on)
    corpus = _corpus(logs)
    warnings = []
    monitor, search = fit_default(
        corpus, d, model, forest.features, forest.trees, seed, false_alarm_rate,
        forest.train_on, on_trial=on_trial, on_progress=on_progress,
    )  # fmt: skip
    if search is not None and search.at_edge:
        warnings.append(level_edge_warning(search))
    if out is not None:
        try:
            monitor.save(Path(out))
        except OSError as exc:
            raise SmarlaError(f"{out}: cannot write the monitor ({exc.strerror or exc})") from None
    report = monitor.info.holdout_report
    if "test_episodes" in report:
        held_out = corpus.subset(report["test_episodes"])
        curves = monitor.calibration_curves or monitor.risk_curves(held_out)
        warnings += rule_warnings(monitor.rule, curves, held_out, "hold-out episodes")
    return FitResult(monitor, corpus, search, warnings, Path(out) if out is not None else None)


# -- replay -----------------------------------------------------------------------------------
@dataclass
class ReplayResult:
    risk: pd.DataFrame  # one row per step
    decisions: pd.DataFrame  # one row per episode
    summary: pd.DataFrame  # one row per criterion
    warnings: list[str] = field(default_factory=list)


def replay_warnings(other_agent: bool, unseen_share: float) -> list[str]:
    """What a replay warns of: logs of another agent, most steps in unseen abstract states."""
    warnings = []
    if other_agent:
        warnings.append(
            "these logs were recorded with another agent than the monitor's training logs"
        )
    if unseen_share > 0.5:
        warnings.append(
            f"{unseen_share:.0%} of the steps are in abstract states the monitor never "
            "saw in training (another agent's logs, or a d too fine for this corpus?); "
            "their risk comes from the states it knows, or the empty prefix"
        )
    return warnings


def replay(
    monitor: SafetyMonitor | str | Path,
    logs: Logs,
    out: str | Path | None = None,
    threshold: float = 0.5,
    lag: bool = False,
    alarm_on_unseen: bool = False,
) -> ReplayResult:
    """Risk per step and decisions per episode; written to `out` (risk.parquet, risk.csv,
    decisions.csv) when given."""
    from .replay import confusion_summary
    from .replay import replay as run_replay

    monitor = _monitor(monitor)
    corpus = _corpus(logs, allow_mixed_agents=True)
    check_corpus_fits(corpus, monitor.info.case, monitor.info.n_actions)
    unseen = 0.0
    if monitor.abstraction is not None:
        unseen = float((monitor.abstraction.transform(corpus.q_values) < 0).mean())
    other_agent = corpus.metadata[0].agent_sha256 != monitor.info.agent_sha256
    warnings = replay_warnings(other_agent, unseen)
    risk, decisions = run_replay(
        monitor, corpus, threshold, lag=lag, alarm_on_unseen=alarm_on_unseen
    )
    if out is not None:
        out = Path(out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            save_with(out / "risk.parquet", lambda path: risk.to_parquet(path, index=False))
            save_with(out / "risk.csv", lambda path: risk.to_csv(path, index=False))
            save_with(out / "decisions.csv", lambda path: decisions.to_csv(path, index=False))
        except OSError as exc:
            raise SmarlaError(f"{out}: cannot write results ({exc.strerror or exc})") from None
    return ReplayResult(risk, decisions, confusion_summary(decisions), warnings)


@dataclass
class PartitionedReplay:
    decisions: pd.DataFrame  # one row per episode, in file order
    summary: pd.DataFrame  # one row per criterion
    partitions: list[str]  # risk/NNNNN-LOG.parquet under `out`, one per log, in file order
    steps: int
    warnings: list[str] = field(default_factory=list)
    lost: list = field(default_factory=list)  # (file, LostEpisode) of incomplete episodes


def replay_partitioned(
    monitor: SafetyMonitor | str | Path,
    logs: Sequence[str | Path],
    out: str | Path,
    backend=None,
    threshold: float = 0.5,
    lag: bool = False,
    alarm_on_unseen: bool = False,
) -> PartitionedReplay:
    """replay() one task per log on `backend` (see smarla_logs.backends; the one opened around
    the call by default): each writes out/risk/NNNNN-LOG.parquet with replay()'s risk columns;
    decisions.csv as replay() writes it. `out` may be a URL (s3://, gs://, file://...)."""
    from . import backends
    from .partitioned import replay_files
    from .replay import confusion_summary

    monitor = _monitor(monitor)
    backend = backend or backends.current()
    decisions, parts = replay_files(monitor, logs, out, backend, threshold, lag, alarm_on_unseen)
    steps = sum(part.steps for part in parts)
    other_agent = any(part.agent_sha256 != monitor.info.agent_sha256 for part in parts)
    warnings = replay_warnings(other_agent, sum(p.unseen_steps for p in parts) / max(1, steps))
    return PartitionedReplay(
        decisions,
        confusion_summary(decisions),
        [part.partition for part in parts],
        steps,
        warnings,
        [lost for part in parts for lost in part.lost],
    )


# -- viz --------------------------------------------------------------------------------------
@dataclass
class VizResult:
    rrd: Path
    rule: AlarmRule
    views: list  # viz.episodes.EpisodeView, one per episode drawn
    pictures: list[Path] = field(default_factory=list)


def viz(
    monitor: SafetyMonitor | str | Path,
    logs: Logs,
    out: str | Path,
    episodes: Sequence[int] | None = None,
    threshold: float | None = None,
    pictures: str | Path | None = None,
) -> VizResult:
    """A Rerun recording of chosen episodes (default: a safe, an unsafe and a false-positive
    one): the scene the recorder logged (none if it logged none), risk band, decision lane.
    With `pictures`, a PNG of each at its first alarm."""
    from .replay import pick_examples
    from .viz.episodes import attach_scenes, episode_views
    from .viz.recording import write_recording
    from .viz.render import render_episode

    monitor_file = str(monitor) if isinstance(monitor, str | Path) else "(in memory)"
    monitor = _monitor(monitor)
    rule = monitor.rule if threshold is None else AlarmRule.fixed(threshold)
    corpus = _corpus(logs, allow_mixed_agents=True)
    check_corpus_fits(corpus, monitor.info.case, monitor.info.n_actions)
    if episodes:
        position = {int(e): i for i, e in enumerate(corpus.episode_id.tolist())}
        missing = [e for e in episodes if e not in position]
        if missing:
            raise SmarlaError(f"episode {missing[0]} is not in the given logs")
        chosen = corpus.subset([position[e] for e in episodes])
        curves = monitor.risk_curves(chosen)
        indices, roles = list(range(len(episodes))), ["chosen"] * len(episodes)
    else:
        chosen = corpus
        curves = monitor.risk_curves(chosen)
        indices, roles = pick_examples(chosen, curves, rule)
    views = episode_views(chosen, curves, indices, roles, rule)
    attach_scenes(views)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_recording(out, monitor.info.case, views, rule, corpus, monitor_file)
    written = []
    if pictures is not None:
        pictures = Path(pictures)
        pictures.mkdir(parents=True, exist_ok=True)
        for view in views:
            step = view.first_alarm[rule.statistic]
            path = pictures / f"{monitor.info.case}-episode{view.episode_id}.png"
            render_episode(
                path, monitor.info.case, view, view.length - 1 if step is None else step, rule
            )
            written.append(path)
    return VizResult(out, rule, views, written)


# -- analyse ----------------------------------------------------------------------------------
@dataclass
class CaseAnalysis:
    name: str
    fitted: FitResult
    test: Corpus
    replayed: ReplayResult
    report: dict
    shown: VizResult


@dataclass
class Analysis:
    table: pd.DataFrame  # per case and criterion
    cases: dict[str, CaseAnalysis]
    failed: dict[str, str]  # case -> the one-line error that stopped it


def analyse(
    samples: str | Path,
    out: str | Path,
    *,
    threshold: float | None = None,
    model: str = DEFAULT_MODEL,
    features: str | None = None,
    trees: int | None = None,
    seed: int = DEFAULT_SEED,
    false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
    train_on: str | None = None,
    on_case: Callable[[str], None] | None = None,
    on_trial: Callable[[object], None] | None = None,
    on_progress: Callable[[str, int, int, str], None] | None = None,
) -> Analysis:
    """Per SAMPLES/CASE/{train,test}: fit (level chosen by early warning), replay, evaluate,
    visualise. A case that fails is reported in `failed` and the others go on."""
    from .evaluation.report import markdown_table, write_report

    samples, out = Path(samples), Path(out)
    if not samples.is_dir():
        raise SmarlaError(f"{samples}: no such folder")
    case_dirs = sorted(
        p for p in samples.iterdir() if (p / "train").is_dir() and (p / "test").is_dir()
    )
    if not case_dirs:
        raise SmarlaError(f"{samples}: no CASE/train and CASE/test folders")
    results: dict[str, CaseAnalysis] = {}
    failed: dict[str, str] = {}
    for case_dir in case_dirs:
        name = case_dir.name
        (on_case or _ignore)(name)
        case_out = out / name
        try:
            fitted = fit(
                [case_dir / "train"],
                case_out / "monitor.npz",
                model=model,
                features=features,
                trees=trees,
                seed=seed,
                false_alarm_rate=false_alarm_rate,
                train_on=train_on,
                on_trial=on_trial,
                on_progress=on_progress,
            )
            test = load_corpus([case_dir / "test"], allow_mixed_agents=True)
            replayed = replay(fitted.monitor, test, case_out / "replay", threshold or 0.5)
            report = write_report(fitted.monitor, test, case_out / "report", threshold)
            shown = viz(
                case_out / "monitor.npz",
                test,
                case_out / f"{name}.rrd",
                threshold=threshold,
                pictures=case_out / "pictures",
            )
        except (SmarlaError, OSError) as exc:
            failed[name] = str(exc)
            continue
        results[name] = CaseAnalysis(name, fitted, test, replayed, report, shown)
    rows = []
    for name, result in results.items():
        summary = result.replayed.summary.copy()
        summary.insert(0, "case", name)
        monitor = result.fitted.monitor
        summary.insert(1, "d", monitor.info.d if monitor.n_states else float("nan"))
        summary.insert(2, "abstract_states", monitor.n_states)
        rows.append(summary)
    table = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()
    out.mkdir(parents=True, exist_ok=True)
    save_with(out / "summary.csv", lambda path: table.to_csv(path, index=False))
    rule_text = "each monitor's calibrated rule" if threshold is None else f"threshold {threshold}"
    lines = [
        "# smarla analysis",
        "",
        f"`smarla analyse {samples} --out {out}`; alarms by {rule_text}. Per case: "
        "`monitor.npz`, `replay/` (risk and decisions), `report/` (evaluation with plots), "
        "`CASE.rrd` (open with `rerun`), `pictures/`.",
        "",
        markdown_table(table) if rows else "No case finished.",
        "",
    ]
    lines += [f"- [{name} report]({name}/report/index.md)" for name in results]
    lines += [f"- **{name} failed**: {error}" for name, error in failed.items()]
    atomic_write_text(out / "index.md", "\n".join(lines) + "\n")
    return Analysis(table, results, failed)


# -- reproduce --------------------------------------------------------------------------------
def reproduce(
    out: str | Path,
    cases: Sequence[str] | None = None,
    scale: str = "paper",
    train_agents: bool = False,
    jobs: int = 2,
    docs: str | Path | None = None,
    log: Callable[[str], None] | None = None,
    on_progress: Callable[[str, int, int], None] | None = None,
) -> dict:
    """The paper's pipeline per case (recording, level search, fit, evaluate, the calibrated
    monitor and the comparison), each stage cached in `out`; writes out/results.md and .json
    (and `docs`). on_progress(description, done, total) follows recordings and trainings."""
    import time

    from recorders.cases import get_case
    from recorders.recorder import record as record_episodes
    from recorders.training import train_agent as train_recipe

    from . import jsonout
    from .evaluation.paper import CASES, COMPARISON_SEEDS, DEFAULT_VARIANTS, SCALES, VARIANTS
    from .evaluation.results_doc import render
    from .reproduce import StageRunner, reproduce_case

    out, log, progress = Path(out), log or _ignore, on_progress or (lambda *_: None)
    names = [get_case(c).name for c in (cases or CASES)]
    unknown = [c for c in names if c not in CASES]
    if unknown:
        raise SmarlaError(f"{unknown[0]!r} is not one of the paper's cases ({', '.join(CASES)})")
    if scale not in SCALES:
        raise SmarlaError(f"scale {scale!r}: one of {', '.join(SCALES)}")
    out.mkdir(parents=True, exist_ok=True)
    runner = StageRunner(out, log)
    started = time.perf_counter()
    shipped = Path(__file__).resolve().parents[1] / "sample_logs" / "agents"
    results = {}
    for name in names:
        study = get_case(name)

        def record(case_name, agent_path, n, seed, folder):
            done = [0]
            description = f"recording {case_name} {folder.name}"

            def on_episode(_unsafe: bool) -> None:
                done[0] += 1
                progress(description, done[0], n)

            # Resumed, in files of 100 episodes: a run killed during a long recording (a case
            # at the paper's scale can take hours on 2 cores) keeps what it had finished.
            files = record_episodes(
                case_name, agent_path, n, seed, folder, shard_size=100, jobs=jobs, resume=True,
                on_episode=on_episode, on_note=lambda line: log(f"{description}: {line}"),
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

        agent = shipped / f"{name}.zip"
        if not agent.is_file():
            raise SmarlaError(f"{agent}: no shipped agent for {name}")
        results[name] = reproduce_case(
            name,
            runner,
            SCALES[scale][name],
            agent,
            record,
            train_fresh if train_agents else None,
            jobs,
            list(VARIANTS.get(name, DEFAULT_VARIANTS)),
            COMPARISON_SEEDS[scale],
        )
    total = time.perf_counter() - started
    command = (
        "smarla reproduce"
        + "".join(f" --case {c}" for c in names)
        + f" --scale {scale}"
        + (" --train-agents" if train_agents else "")
        + f" --out {out}"
    )
    discussion_file = Path(__file__).resolve().parents[1] / "docs" / "results-discussion.md"
    discussion = discussion_file.read_text() if discussion_file.is_file() else ""
    text = render(results, command, runner.timings, total, discussion)
    atomic_write_text(out / "results.md", text)
    atomic_write_text(
        out / "results.json",
        jsonout.dumps({"results": results, "timings": runner.timings, "total_seconds": total}),
    )
    if docs is not None:
        atomic_write_text(Path(docs), text)
    log(f"all done in {total / 60:.1f} min: {out / 'results.md'}")
    return results
