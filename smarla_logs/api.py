"""The pipeline as plain functions: fit, select_level, replay, evaluate, compare, viz, analyse,
reproduce, and the recording side (record, train_agent, annotate, import_minari, export_minari:
these and reproduce need the `record` extra, imported only when one runs).

Each returns its results and prints nothing; progress and warnings go to optional callbacks.
The `smarla` commands are these functions plus argument parsing and printing: smarla_logs.cli
imports this module, the settings' names for its option types, and nothing else of the project
(but the error hierarchy it turns into exit codes and the JSON it prints).

    from smarla_logs import api
    fitted = api.fit(["logs/train"], out="my.monitor")
    replayed = api.replay(fitted.monitor, ["logs/test"], out="replay")
    api.viz(fitted.monitor, ["logs/test"], out="episodes.rrd")
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from . import jsonout
from .atomic import atomic_write_text, save_with
from .callbacks import ignore
from .corpus import Corpus, load_corpus
from .errors import CorpusError, OutputError, RecordingError, SettingsError, SmarlaError
from .monitors import (
    DEFAULT_FALSE_ALARM_RATE,
    DEFAULT_FEATURES,
    PAPER_THRESHOLD,
    SMARLA,
    AlarmRule,
    FitSettings,
    Monitor,
    check_corpus_fits,
    load_monitor,
)

if TYPE_CHECKING:  # reproduce (and its stages) load only when a reproduce runs
    from .reproduce import Reproduced

LEVEL_METHODS = ("calibrated", "paper")

Logs = Sequence[str | Path] | Corpus
Warn = Callable[[str], None]


def _corpus(logs: Logs, allow_mixed_agents: bool = False) -> Corpus:
    if isinstance(logs, Corpus):
        return logs
    return load_corpus(list(logs), allow_mixed_agents=allow_mixed_agents)


def _monitor(monitor: Monitor | str | Path) -> Monitor:
    """A monitor (SMARLA's or the hybrid) or the path of its file."""
    return load_monitor(monitor) if isinstance(monitor, str | Path) else monitor


# -- logs, monitors and outputs, as the commands open them -------------------------------------
# load_monitor (imported above) is the commands' way to a monitor file too.
def lock_output_folder(out: Path) -> None:
    """Locks an output folder (made if need be) for this run: a second run into it is refused
    rather than mixed in (see smarla_logs.atomic)."""
    from .atomic import lock_output_folder as lock

    lock(out)


def is_url(path: str | Path) -> bool:
    """Whether `path` names remote storage (s3://, gs://, file://...) rather than a local path."""
    from .storage import is_url as remote

    return remote(path)


def load_logs(logs: Sequence[str | Path], *, allow_mixed_agents: bool = False) -> Corpus:
    """The logs' complete episodes as one corpus (the incomplete ones in corpus.lost())."""
    return load_corpus(list(logs), allow_mixed_agents=allow_mixed_agents)


def read_logs(logs: Sequence[str | Path], *, check: bool = False) -> list[tuple]:
    """(path, metadata, columns, recovery report) per log file under `logs`; check=True reads
    each file itself (the cache would answer for what the file was)."""
    from .corpus import expand_paths, read_columns

    files = expand_paths(logs)
    if not files:
        raise CorpusError("no .mcap logs found in the given paths")
    return [(str(path), *read_columns(path, use_cache=not check)) for path in files]


def split_monitor_files(paths: Sequence[str | Path]) -> tuple[list[str], list[str]]:
    """(monitor files, the rest: logs) of `paths`: a monitor file is an .npz archive."""
    from .monitors import is_monitor_file

    monitors = [str(path) for path in paths if is_monitor_file(path)]
    return monitors, [str(path) for path in paths if str(path) not in monitors]


def describe_monitor(monitor: Monitor) -> dict:
    """What `monitor` is, as a JSON-ready record (monitors.describe)."""
    from .monitors import describe

    return describe(monitor)


def describe_monitor_file(path: str | Path) -> dict:
    """What the monitor file at `path` is (monitors.describe_file): model, design, level, rule
    and budget, training corpus, agent digest, the versions that wrote it."""
    from .monitors import describe_file

    return describe_file(path)


def check_fits(corpus: Corpus, monitor: Monitor) -> None:
    """A MonitorError when the corpus is of another case or action count than the monitor."""
    check_corpus_fits(corpus, monitor.info.case, monitor.info.n_actions)


def open_backend(name: str | None, jobs: int = 1, address: str | None = None):
    """The backend of a command's --backend/--jobs/--address, open around the work inside
    (a context manager; see smarla_logs.backends)."""
    from .backends import opened

    return opened(name, jobs, address)


def replays_by_file(out: str | Path) -> bool:
    """Whether a replay into `out` runs partitioned, one task per log: when `out` is a URL or
    a backend other than this process is open around it. The one place that chooses."""
    from . import backends

    return is_url(out) or backends.current().name != "in-process"


# -- fit --------------------------------------------------------------------------------------
def select_level(
    logs: Logs,
    *,
    settings: FitSettings | None = None,
    method: str = "calibrated",
    test: Logs | None = None,
    on_trial: Callable[[object], None] | None = None,
    **keywords,
):
    """The abstraction level d of a fit with `settings` (a FitSettings, or its fields as
    keywords as for fit; no d: this chooses it). method "calibrated": by early warning at the
    budget on the calibration episodes, with the model alone (a WarningLevelSearch: trials,
    chosen_d, at_edge). method "paper": SMARLA's RQ4 search by hold-out F1 and the earliest
    plateau on `test` (or the hold-out episodes), training on whole episodes (a LevelSearch;
    it calibrates no rule, so no confidence). features, trees and train_on are SMARLA's: given
    with the hybrid, an error."""
    from .monitors import search_levels, search_warning_levels

    if method not in LEVEL_METHODS:
        raise SettingsError(f"method must be one of {LEVEL_METHODS}, got {method!r}")
    settings = FitSettings.of(settings, **keywords)
    if settings.d is not None:
        raise SettingsError(
            f"d={settings.d!r}: the level search chooses d; leave it out", setting="d"
        )
    params = settings.params()
    if method == "calibrated":
        if test is not None:
            raise SettingsError("the calibrated method never looks at test logs; test is for paper")
        return search_warning_levels(_corpus(logs), params, on_trial=on_trial)
    if settings.model != SMARLA:
        raise SettingsError("the paper's level search is SMARLA's: use model='smarla'")
    if params.train_on != "episodes":
        raise SettingsError("the paper's RQ4 search trains on whole episodes")
    if settings.confidence is not None:
        raise SettingsError(
            "the paper's level search calibrates no rule: leave confidence out",
            setting="confidence",
        )
    if settings.false_alarm_rate not in (None, DEFAULT_FALSE_ALARM_RATE):
        raise SettingsError(
            "the paper's level search calibrates no rule: leave false_alarm_rate out",
            setting="false_alarm_rate",
        )
    test_corpus = _corpus(test) if test is not None else None
    return search_levels(_corpus(logs), test_corpus, params, on_trial=on_trial)


def level_edge_warning(search) -> str:
    return (
        f"the chosen level d={search.chosen_d:.4g} ({search.chosen.n_states} abstract states) "
        "is at the edge of the searched range; a level outside it may warn better"
    )


@dataclass
class FitResult:
    monitor: Monitor
    corpus: Corpus
    search: object | None  # the level search, when the level was chosen here
    warnings: list[str] = field(default_factory=list)
    saved_to: Path | None = None


def fit(
    logs: Logs,
    out: str | Path | None = None,
    *,
    settings: FitSettings | None = None,
    on_trial: Callable[[object], None] | None = None,
    on_progress: Callable[[str, int, int, str], None] | None = None,
    **keywords,
) -> FitResult:
    """Fits on 70% of the episodes and calibrates the alarm rule on the rest; without d, the
    level is chosen by calibrated early warning where the monitor's design reads abstract
    states; saves to `out` when given. `settings`: a FitSettings (default: the defaults), its
    fields given as keywords in place of some (d, model, features, trees, seed,
    false_alarm_rate, confidence, train_on: fit(logs, d=0.5, model="smarla")).
    on_progress(phase, done, total, doing) follows the fit (phases "design" and "level").
    features, trees and train_on are SMARLA's settings: given with the hybrid, they are an
    error, not ignored. confidence None: the marginal rule (the budget on average over
    calibration draws); C: the budget with probability >= C over the draw (too few safe
    calibration episodes for it is an error naming how many it needs)."""
    from .monitors import fit as fit_monitor
    from .monitors import rule_warnings

    params = FitSettings.of(settings, **keywords).params()
    corpus = _corpus(logs)
    warnings = []
    monitor, search = fit_monitor(corpus, params, on_trial=on_trial, on_progress=on_progress)
    if search is not None and search.at_edge:
        warnings.append(level_edge_warning(search))
    if out is not None:
        try:
            monitor.save(Path(out))
        except OSError as exc:
            raise OutputError(f"{out}: cannot write the monitor ({exc.strerror or exc})") from None
    report = monitor.info.holdout_report
    if report is not None and report.test_episodes is not None:
        held_out = corpus.subset(report.test_episodes)
        curves = monitor.calibration_curves or monitor.risk_curves(held_out)
        warnings += rule_warnings(monitor.rule, curves, held_out, "hold-out episodes")
    return FitResult(monitor, corpus, search, warnings, Path(out) if out is not None else None)


# -- replay -----------------------------------------------------------------------------------
@dataclass
class ReplayResult:
    """What a replay gives, in memory or partitioned to a folder alike."""

    decisions: pd.DataFrame  # one row per episode, in corpus (file) order
    summary: pd.DataFrame  # one row per criterion
    steps: int
    warnings: list[str] = field(default_factory=list)
    risk: pd.DataFrame | None = None  # one row per step; None when partitioned to files
    partitions: list[str] = field(default_factory=list)  # risk/NNNNN-LOG.parquet under `out`
    lost: list = field(default_factory=list)  # (file, LostEpisode) of incomplete episodes
    threshold: float = PAPER_THRESHOLD  # the fixed T of the alarm_CRITERION columns


def _write_overlay(out: Path, monitor, corpus: Corpus, risk, rule) -> list[str]:
    """The replay as an overlay log and its Foxglove layout (the case plug-in's, where it
    ships one): replay_overlay.py. Returns its warnings."""
    import json

    from .replay_overlay import write_replay_overlay

    about = {
        "monitor": monitor_text(monitor),
        "rule": rule.describe(),
        "logs": json.dumps(corpus.files),
    }
    *_, warnings = write_replay_overlay(
        out, corpus, risk, rule, about=about, layout=case_layout(corpus.case)
    )
    return warnings


def case_layout(case_name: str) -> dict | None:
    """The Foxglove layout a registered case plug-in ships; None where it ships none, the
    name is no registered case, or the recording side (gymnasium) is not installed."""
    try:
        from recorders.cases import get_case

        case = get_case(case_name)
    except (ImportError, RecordingError):
        return None
    return case.layout()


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
    monitor: Monitor | str | Path,
    logs: Logs,
    out: str | Path | None = None,
    *,
    threshold: float = PAPER_THRESHOLD,
    lag: bool = False,
    alarm_on_unseen: bool = False,
    partitioned: bool | None = None,
    backend=None,
    rule: AlarmRule | None = None,
    csv: bool = False,
    overlay: bool = False,
) -> ReplayResult:
    """Risk per step and decisions per episode; written to `out` (risk.parquet, decisions.csv,
    and with csv the risk as risk.csv too) when given. `alarm` is by `rule` (default: the
    monitor's own); SMARLA's monitors also get the paper's fixed threshold on each criterion
    (alarm_upper...).
    partitioned: one task per log on `backend` (see smarla_logs.backends; the one opened
    around the call by default), each writing out/risk/NNNNN-LOG.parquet with the same
    columns, the steps never all in memory; `out` is then needed and may be a URL (s3://,
    gs://, file://...). partitioned=None: by file when replays_by_file(out) says so."""
    from .replay import confusion_summary

    monitor = _monitor(monitor)
    if partitioned is None:
        partitioned = out is not None and not isinstance(logs, Corpus) and replays_by_file(out)
    if csv and (out is None or partitioned):
        raise SettingsError(
            "risk.csv is written by a replay in one process into an output folder "
            "(a partitioned replay writes risk/ in Parquet only)"
        )
    if overlay and (out is None or partitioned):
        raise SettingsError(
            "risk.mcap is written by a replay in one process into an output folder "
            "(a partitioned replay writes risk/ in Parquet only)",
            setting="overlay",
        )
    # What decides each step's alarm, the same in one process and by file.
    decide = {"threshold": threshold, "lag": lag, "alarm_on_unseen": alarm_on_unseen}
    decide["rule"] = rule = rule or monitor.rule
    if partitioned:
        if out is None or isinstance(logs, Corpus):
            raise SettingsError("a partitioned replay needs log paths and an output folder")
        return _replay_by_file(monitor, logs, out, backend, decide=decide)
    from .replay import replay as run_replay
    from .replay import unseen_steps

    corpus = _corpus(logs, allow_mixed_agents=True)
    check_corpus_fits(corpus, monitor.info.case, monitor.info.n_actions)
    other_agent = corpus.metadata[0].agent_sha256 != monitor.info.agent_sha256
    risk, decisions = run_replay(monitor, corpus, **decide)
    unseen = unseen_steps(monitor, corpus, risk, lag=lag) / max(1, corpus.n_steps)
    warnings = replay_warnings(other_agent, unseen)
    if out is not None:
        out = Path(out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            save_with(out / "risk.parquet", lambda path: risk.to_parquet(path, index=False))
            if csv:
                save_with(out / "risk.csv", lambda path: risk.to_csv(path, index=False))
            save_with(out / "decisions.csv", lambda path: decisions.to_csv(path, index=False))
        except OSError as exc:
            raise OutputError(f"{out}: cannot write results ({exc.strerror or exc})") from None
        if overlay:
            warnings += _write_overlay(out, monitor, corpus, risk, rule)
    summary = confusion_summary(decisions, threshold, rule=rule)
    return ReplayResult(
        decisions, summary, corpus.n_steps, warnings, risk, [], corpus.lost(), threshold=threshold
    )


def _replay_by_file(monitor, logs, out, backend, *, decide: dict) -> ReplayResult:
    """replay() partitioned, one task per log; `decide` as replay()'s."""
    from . import backends
    from .partitioned import replay_files
    from .replay import confusion_summary

    decisions, parts = replay_files(monitor, logs, out, backend or backends.current(), **decide)
    threshold, rule = decide["threshold"], decide["rule"]
    steps = sum(part.steps for part in parts)
    other_agent = any(part.agent_sha256 != monitor.info.agent_sha256 for part in parts)
    warnings = replay_warnings(other_agent, sum(p.unseen_steps for p in parts) / max(1, steps))
    return ReplayResult(
        decisions,
        confusion_summary(decisions, threshold, rule=rule),
        steps,
        warnings,
        None,
        [part.partition for part in parts],
        [lost for part in parts for lost in part.lost],
        threshold=threshold,
    )


# -- evaluate and compare ---------------------------------------------------------------------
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
    from .evaluation.report import evaluate as evaluated
    from .evaluation.report import write_evaluation

    if monitor_file is None and isinstance(monitor, str | Path):
        monitor_file = monitor
    monitor = _monitor(monitor)
    corpus = _corpus(logs, allow_mixed_agents=True)
    train_corpus = None
    if train is not None:
        train_corpus = _corpus(train)
        check_corpus_fits(train_corpus, monitor.info.case, monitor.info.n_actions)
    out = Path(out)
    evaluation = evaluated(monitor, corpus, threshold=threshold, lag=lag)
    summary = write_evaluation(evaluation, out, monitor_file=monitor_file)
    if train_corpus is None:
        return EvaluationResult(summary, out / "index.md")
    comparison = compare(
        train_corpus,
        corpus,
        out,
        d=monitor.info.d if monitor.n_states else None,
        features=monitor.info.features if monitor.info.model == SMARLA else DEFAULT_FEATURES,
        seeds=seeds,
        false_alarm_rate=monitor.rule.false_alarm_rate or DEFAULT_FALSE_ALARM_RATE,
        on_fit=on_fit,
    )
    index = out / "index.md"
    atomic_write_text(index, index.read_text() + "\n" + comparison["markdown"])
    summary["comparison"] = comparison["table"]
    atomic_write_text(out / "summary.json", jsonout.dumps(summary))
    return EvaluationResult(summary, index, comparison)


def compare(
    train: Logs,
    test: Logs,
    out: str | Path,
    *,
    d: float | None = None,
    features: str = DEFAULT_FEATURES,
    seeds: Sequence[int] | None = None,
    false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
    on_fit: Callable[[str, int], None] | None = None,
) -> dict:
    """SMARLA, prefix training, the hybrid and two Q-value baselines side by side at one
    false-alarm budget, each seed a split and a fit: comparison*.csv, roc_auc_by_step.png under
    `out`; returns {"table", "signals", "markdown"}. d None: the middle of the level search's
    range for the candidates that need a level. on_fit(candidate, seed) as each is fitted.
    seeds None: the comparison's default (evaluation.comparison.DEFAULT_SEEDS)."""
    from .evaluation.comparison import DEFAULT_SEEDS, write_comparison

    train_corpus, test_corpus = _corpus(train), _corpus(test, allow_mixed_agents=True)
    check_corpus_fits(test_corpus, train_corpus.case, train_corpus.n_actions)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)  # once the inputs hold: a refusal makes no folder
    return write_comparison(
        train_corpus, test_corpus, out, d=d, features=features,
        seeds=DEFAULT_SEEDS if seeds is None else tuple(seeds), rate=false_alarm_rate,
        on_fit=on_fit,
    )  # fmt: skip


# -- viz --------------------------------------------------------------------------------------
@dataclass
class VizResult:
    rrd: Path
    rule: AlarmRule
    views: list  # viz.episodes.EpisodeView, one per episode drawn
    pictures: list[Path] = field(default_factory=list)

    @property
    def landing(self):
        """The episode the recording opens on (the first alarmed one, a caught unsafe first)
        and the step shown of it: its first alarm, else its last step."""
        from .viz.recording import landing_view

        view = self.views[landing_view(self.views)]
        return view, (view.length - 1 if view.alarm is None else view.alarm)

    def screenshot(self, png: str | Path) -> Path:
        """A PNG of the real viewer (headless, on 127.0.0.1) on the landing episode's step;
        SmarlaError in one line where no graphics stack lets it paint."""
        from .viz.recording import TIMELINE
        from .viz.screenshot import viewer_screenshot

        _, step = self.landing
        viewer_screenshot(self.rrd, Path(png), TIMELINE, step)
        return Path(png)

    def open_viewer(self) -> dict:
        """A Rerun viewer started on 127.0.0.1 with the recording open and its time cursor
        at the landing episode's step, left running: {pid, port, episode_id, t}."""
        from .viz.recording import TIMELINE
        from .viz.viewer import open_at

        view, step = self.landing
        process, port = open_at(self.rrd, TIMELINE, step)
        return {"pid": process.pid, "port": port, "episode_id": view.episode_id, "t": step}

    def to_dict(self) -> dict:
        return {
            "recording": str(self.rrd),
            "alarm_rule": self.rule.describe(),
            "episodes": [
                {
                    "episode_id": view.episode_id,
                    "role": view.role,
                    "unsafe": view.unsafe,
                    "steps": view.length,
                    "first_alarm": view.alarm,
                    "scene": bool(view.scene_frames),
                }
                for view in self.views
            ],
            "pictures": [str(path) for path in self.pictures],
        }


def viz(
    monitor: Monitor | str | Path,
    logs: Logs,
    out: str | Path,
    episodes: Sequence[int] | None = None,
    *,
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
            raise CorpusError(f"episode {missing[0]} is not in the given logs")
        chosen = corpus.subset([position[e] for e in episodes])
        curves = monitor.risk_curves(chosen)
        indices, roles = list(range(len(episodes))), ["chosen"] * len(episodes)
    else:
        chosen = corpus
        curves = monitor.risk_curves(chosen)
        indices, roles = pick_examples(chosen, curves, rule)
    views = episode_views(
        chosen, curves, indices, roles, rule=rule, abstract_states=monitor.n_states > 0
    )
    attach_scenes(views, chosen)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_recording(out, monitor.info.case, views, rule, corpus=corpus, monitor_file=monitor_file)
    written = []
    if pictures is not None:
        pictures = Path(pictures)
        pictures.mkdir(parents=True, exist_ok=True)
        for view in views:
            step = view.alarm
            path = pictures / f"{monitor.info.case}-episode{view.episode_id}.png"
            render_episode(
                path, monitor.info.case, view, view.length - 1 if step is None else step, rule=rule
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
    settings: FitSettings | None = None,
    threshold: float | None = None,
    on_case: Callable[[str], None] | None = None,
    on_trial: Callable[[object], None] | None = None,
    on_progress: Callable[[str, int, int, str], None] | None = None,
    **keywords,
) -> Analysis:
    """Per SAMPLES/CASE/{train,test}: fit with `settings` as fit takes them (without d, the
    level chosen by early warning per case), replay, evaluate, visualise. A case that fails
    is reported in `failed` and the others go on. Writes out/summary.csv, out/index.md and
    out/index.html (linking each case's report page)."""
    from .evaluation.report import evaluate as evaluated
    from .evaluation.report import write_evaluation

    settings = FitSettings.of(settings, **keywords)

    samples, out = Path(samples), Path(out)
    if not samples.is_dir():
        raise CorpusError(f"{samples}: no such folder")
    case_dirs = sorted(
        p for p in samples.iterdir() if (p / "train").is_dir() and (p / "test").is_dir()
    )
    if not case_dirs:
        raise CorpusError(f"{samples}: no CASE/train and CASE/test folders")
    results: dict[str, CaseAnalysis] = {}
    failed: dict[str, str] = {}
    for case_dir in case_dirs:
        name = case_dir.name
        (on_case or ignore)(name)
        case_out = out / name
        try:
            fitted = fit(
                [case_dir / "train"],
                case_out / "monitor.npz",
                settings=settings,
                on_trial=on_trial,
                on_progress=on_progress,
            )
            test = load_corpus([case_dir / "test"], allow_mixed_agents=True)
            rule = fixed_rule(fitted.monitor, threshold)
            replayed = replay(
                fitted.monitor, test, case_out / "replay",
                threshold=PAPER_THRESHOLD if threshold is None else threshold, rule=rule,
            )  # fmt: skip
            report = write_evaluation(
                evaluated(fitted.monitor, test, threshold=threshold),
                case_out / "report",
                monitor_file=case_out / "monitor.npz",
                assets=out,
            )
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
    table = analysis_table(results)
    out.mkdir(parents=True, exist_ok=True)
    save_with(out / "summary.csv", lambda path: table.to_csv(path, index=False))
    write_analysis_pages(out, samples, threshold, table, results=results, failed=failed)
    return Analysis(table, results, failed)


def fixed_rule(monitor: Monitor, threshold: float | None) -> AlarmRule | None:
    """The paper's fixed rule at `threshold` in place of the monitor's (None: its own): on
    the upper bound for SMARLA, on P for a model without bounds."""
    if threshold is None:
        return None
    return AlarmRule.fixed(threshold, "upper" if monitor.info.model == SMARLA else "probability")


def analysis_table(results: dict[str, CaseAnalysis]) -> pd.DataFrame:
    """Per case its rule's row, then (SMARLA) the paper's: case, model, design, d and
    abstract_states (only where some case's monitor reads abstract states; empty for the
    others), criterion, TP/FP/FN/TN, recall, fp_rate, mean_alarm_step."""
    from .evaluation.describe import design_text, model_name

    rows = []
    with_states = any(r.fitted.monitor.n_states for r in results.values())
    for name, result in results.items():
        summary = result.replayed.summary.copy()
        monitor = result.fitted.monitor
        summary.insert(0, "case", name)
        summary.insert(1, "model", model_name(monitor))
        summary.insert(2, "design", design_text(monitor))
        if with_states:
            states = monitor.n_states or None
            summary.insert(3, "d", monitor.info.d if states else float("nan"))
            summary.insert(4, "abstract_states", pd.array([states] * len(summary), "Int64"))
        rows.append(summary)
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()


def write_analysis_pages(out, samples, threshold, table, *, results, failed) -> None:
    """out/index.md and out/index.html: the cases' table, links to each case's report."""
    from .evaluation.html_report import write_analysis_html
    from .evaluation.report import markdown_table

    command = f"smarla analyse {samples} --out {out}"
    rule_text = (
        "each monitor's calibrated rule (its promise below)"
        if threshold is None
        else f"threshold {threshold}"
    )
    lines = [
        "# smarla analysis",
        "",
        f"`{command}`; alarms by {rule_text}. Per case: "
        "`monitor.npz`, `replay/` (risk and decisions), `report/` (evaluation with plots; "
        "`report/index.html`, every test episode), `CASE.rrd` (open with `rerun`), "
        "`pictures/`. Open `index.html` here for the cases' pages.",
        "",
        markdown_table(table, missing="") if results else "No case finished.",
        "",
    ]
    if threshold is None:
        lines += [
            f"- {name}: {result.fitted.monitor.rule.guarantee()}"
            for name, result in results.items()
        ] + [""]
    lines += [f"- [{name} report]({name}/report/index.md)" for name in results]
    lines += [f"- **{name} failed**: {error}" for name, error in failed.items()]
    atomic_write_text(out / "index.md", "\n".join(lines) + "\n")
    cases = []
    for name, result in results.items():
        rule_row = result.replayed.summary.iloc[0]  # the monitor's rule comes first
        cases.append(
            {
                "case": name,
                "model": result.report["monitor"]["model_name"],
                "design": result.report["monitor"]["design"],
                "rule": result.report["alarm_rule"]["description"],
                **{k: rule_row[k] for k in ("TP", "FP", "FN", "TN")},
                **{k: float(rule_row[k]) for k in ("recall", "fp_rate", "mean_alarm_step")},
            }
        )
    write_analysis_html(out, cases, failed, command)


# -- a new rule for new logs, and whether a monitor still holds ---------------------------------
def calibrate(
    monitor: Monitor | str | Path,
    logs: Logs,
    out: str | Path | None = None,
    *,
    false_alarm_rate: float | None = None,
    confidence: float | None | str = "keep",
):
    """A new alarm rule for `monitor` from every episode of `logs` (their safe episodes set the
    threshold, their unsafe ones give its recall), the model kept; saved to `out` when given.
    false_alarm_rate None: the monitor's own budget; confidence "keep": its own (None: the
    marginal rule). Returns a Recalibration (the new monitor, the rule it replaced, the
    record the file keeps, warnings, notes such as another agent's logs)."""
    from .monitors import recalibrate

    recalibrated = recalibrate(
        _monitor(monitor),
        _corpus(logs),
        false_alarm_rate=false_alarm_rate,
        confidence=confidence,
    )
    if out is not None:
        try:
            recalibrated.monitor.save(Path(out))
        except OSError as exc:
            raise SmarlaError(f"{out}: cannot write the monitor ({exc.strerror or exc})") from None
    return recalibrated


def check(monitor: Monitor | str | Path, logs: Logs):
    """Does `monitor` still hold on `logs`: their safe episodes' false alarms against the
    budget and the rule's calibration, whether the model still separates, what changed
    against the training corpus, and a verdict ("holds", "recalibrate", "retrain"). Returns
    a DriftCheck (`to_dict()` for JSON)."""
    from .monitors import check_drift

    return check_drift(_monitor(monitor), _corpus(logs, allow_mixed_agents=True))


# -- reproduce --------------------------------------------------------------------------------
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
) -> Reproduced:
    """The paper's pipeline per case (recording, level search, fit, evaluate, the calibrated
    monitor and the comparison), each stage cached in `out`; writes out/results.md and .json
    (and `docs`, with the results-discussion.md beside it appended). on_progress(description,
    done, total) follows recordings and trainings. Returns a reproduce.Reproduced: the files,
    each case's results, `.to_dict()` their headline numbers."""
    import time

    from recorders.agents import shipped_agent
    from recorders.cases import get_case
    from recorders.recorder import record as record_episodes
    from recorders.training import train_agent as train_recipe

    from .evaluation.paper import CASES, COMPARISON_SEEDS, DEFAULT_VARIANTS, SCALES, VARIANTS
    from .evaluation.results_doc import render
    from .reproduce import Reproduced, StageRunner, reproduce_case

    out, log, progress = Path(out), log or ignore, on_progress or ignore
    names = [get_case(c).name for c in (cases or CASES)]
    unknown = [c for c in names if c not in CASES]
    if unknown:
        raise SettingsError(f"{unknown[0]!r} is not one of the paper's cases ({', '.join(CASES)})")
    if scale not in SCALES:
        raise SettingsError(f"scale {scale!r}: one of {', '.join(SCALES)}")
    out.mkdir(parents=True, exist_ok=True)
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
    atomic_write_text(out / "results.md", text)
    atomic_write_text(
        out / "results.json",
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


# -- the recording side (needs the `record` extra) --------------------------------------------
# The api is the analyser's one door to recorders/: the commands that record, train, annotate,
# import and export call these, and recorders is imported only when one of them runs.
def case(spec: str):
    """A registered case (a shipped one or a plug-in's) or package.module:CASE."""
    from recorders.cases import get_case

    return get_case(spec)


def env_case(env: str, unsafe_when: str, *, env_config: str | None = None, name: str | None = None):
    """A case for any gymnasium env id, its safety rule given (`record --env`); env_config is
    gym.make's keyword arguments as JSON."""
    from recorders.generic import generic_case, parse_env_config

    return generic_case(env, unsafe_when, parse_env_config(env_config), name=name)


def shipped_agent(case_name: str) -> Path:
    """The agent shipped with a case; a RecordingError when the case has none."""
    from recorders.agents import shipped_agent as find_shipped

    path = find_shipped(case(case_name).name)
    if path is None:
        raise RecordingError(f"{case_name}: no shipped agent for this case; pass --agent")
    return path


def record(
    study,
    agent: str | Path,
    episodes: int,
    out: str | Path,
    *,
    seed: int = 0,
    shard_size: int = 500,
    jobs: int = 1,
    overwrite: bool = False,
    resume: bool = False,
    starts: list[dict] | None = None,
    scenes: bool = True,
    backend: str | None = None,
    address: str | None = None,
    trust_agent: bool = False,
    on_episode: Callable[[bool], None] | None = None,
    on_note: Warn | None = None,
    on_warning: Warn | None = None,
    start_time: str | int | None = None,
) -> list[Path | str]:
    """Greedy episodes of `agent` in a case (a name or case()/env_case()) to MCAP logs under
    `out` (a folder or URL); returns the files written. See recorders.recorder.record."""
    from recorders.recorder import record as record_episodes

    return record_episodes(
        study, agent, episodes, seed, out_dir=out, shard_size=shard_size, jobs=jobs,
        overwrite=overwrite, resume=resume, starts=starts, scenes=scenes, backend=backend,
        address=address, trust_agent=trust_agent, on_episode=on_episode, on_note=on_note,
        on_warning=on_warning, start_time=start_time,
    )  # fmt: skip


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


def export_minari(logs: Sequence[str | Path], dataset_id: str):
    """A local Minari dataset of the logs' episodes (recorders.minari_io's export: the
    dataset, and the damage of its source logs)."""
    from recorders.minari_io import export_minari as run

    return run(logs, dataset_id)


def import_minari(
    dataset_id: str,
    out: str | Path,
    *,
    unsafe_when: str | None = None,
    agent: str | None = None,
    overwrite: bool = False,
    trust_agent: bool = False,
):
    """Our logs from a local Minari dataset (recorders.minari_io.Imported)."""
    from recorders.minari_io import import_minari as run

    return run(
        dataset_id, Path(out), unsafe_when=unsafe_when, agent=agent, overwrite=overwrite,
        trust_agent=trust_agent,
    )  # fmt: skip


def monitor_text(monitor: Monitor) -> str:
    """A monitor in words, as every title and table names it (evaluation.describe)."""
    from .evaluation.describe import monitor_text as describe

    return describe(monitor)


def paper_cases() -> tuple[str, ...]:
    """The cases of the paper `reproduce` runs (its case names, lower case)."""
    from .evaluation.paper import CASES

    return tuple(CASES)


def comparison_fits(seeds: int) -> int:
    """How many fits a comparison over `seeds` seeds makes (one per candidate and seed)."""
    from .evaluation.comparison import CANDIDATES

    return seeds * len(CANDIDATES)


def viewer_screenshot(rrd: str | Path, png: str | Path, step: int) -> None:
    """A PNG of the Rerun viewer (headless) showing the recording `rrd` at `step`."""
    from .viz.recording import TIMELINE
    from .viz.screenshot import viewer_screenshot as shoot

    shoot(Path(rrd), Path(png), TIMELINE, step)
