"""analyse: per SAMPLES/CASE, fit, replay, evaluate and visualise; the cases' table and the
run's pages (index.md, index.html linking each case's report)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ..base.callbacks import ignore
from ..base.errors import CorpusError, SmarlaError
from ..base.names import markdown_text, one_line, relative_link
from ..base.words import message_of
from ..corpus import Corpus, check_same_recording, load_corpus
from ..corpus.damage import DamagedInputError
from ..io.atomic import atomic_write_text, save_with
from ..monitors import PAPER_THRESHOLD, SUMMARY, SUMMARY_NAMES, FitSettings
from .fit import FitResult, fit
from .inputs import seen_episodes, seen_in_training
from .replay import ReplayResult, fixed_rule, replay
from .viz import VizResult, viz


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
    allow_training_episodes: bool = False,
    overwrite: bool = False,
) -> Analysis:
    """Per SAMPLES/CASE/{train,test}: fit with `settings` (a FitSettings) (without d, the
    level chosen by early warning per case), replay, evaluate, visualise. A case that fails
    is reported in `failed` and the others go on. Writes out/summary.csv, out/index.md and
    out/index.html (linking each case's report page). A test/ holding episodes of its
    train/ (by content) is refused before any fit (a TrainingEpisodesError) unless
    allow_training_episodes: then every output of the case marks them. `out` holding
    anything is refused unless it is an earlier output and overwrite (then replaced whole),
    before any log is read; the whole analysis appears there when it ends (staged_outputs)."""
    from ..io.staged_outputs import check_output_folder, output_folder

    settings = FitSettings.of(settings)
    samples, out = Path(samples), Path(out)
    if not samples.is_dir():
        raise CorpusError(f"{samples}: no such folder")
    check_output_folder(out, overwrite=overwrite, inputs=[samples])
    case_dirs = sorted(
        p for p in samples.iterdir() if (p / "train").is_dir() and (p / "test").is_dir()
    )
    if not case_dirs:
        raise CorpusError(f"{samples}: no CASE/train and CASE/test folders{_case_hint(samples)}")
    results: dict[str, CaseAnalysis] = {}
    failed: dict[str, str] = {}
    corpora = {}
    for case_dir in case_dirs:  # every case's logs read and checked before any fit
        try:
            train = load_corpus([case_dir / "train"])
            test = load_corpus([case_dir / "test"], allow_mixed_agents=True)
            check_same_recording(train, test)
        except DamagedInputError:  # --strict: the whole analysis stops, as any verb's
            raise
        except (SmarlaError, OSError) as exc:
            failed[case_dir.name] = message_of(exc)  # Worded: the CLI says its options
            continue
        names = (f"{case_dir}/train", f"{case_dir}/test")
        seen_in_training(train, test, allow_training_episodes, names=names)
        corpora[case_dir.name] = (train, test)
    with output_folder(out, verb="analyse", overwrite=overwrite, inputs=[samples]) as output:
        for case_dir in case_dirs:
            name = case_dir.name
            if name in corpora:
                (on_case or ignore)(name)
                train, test = corpora.pop(name)
                case = _analyse_case(
                    name, train, test, output, settings=settings, threshold=threshold,
                    on_trial=on_trial, on_progress=on_progress, allow=allow_training_episodes,
                )  # fmt: skip
                if isinstance(case, str):
                    failed[name] = case
                else:
                    results[name] = case
        for result in results.values():  # what each case's logs could not give
            output.warnings.extend(case_damage(result))
        table = analysis_table(results)
        save_with(output.folder / "summary.csv", lambda path: table.to_csv(path, index=False))
        write_analysis_pages(output, samples, threshold, table, results=results, failed=failed)
    return Analysis(table, results, failed)


def _analyse_case(name, train, test, output, *, settings, threshold, on_trial, on_progress,
                  allow) -> CaseAnalysis | str:  # fmt: skip
    """One case's fit, replay, evaluation and recording under output.folder/NAME; the paths
    it names (pages, the recording, the result) are the final ones. Its one-line error where
    it fails."""
    from ..evaluation.report import evaluate as evaluated
    from ..evaluation.report import write_evaluation

    case_out = output.folder / name
    monitor_file = output.shown(case_out / "monitor.npz")
    try:
        fitted = fit(
            train, case_out / "monitor.npz", settings=settings, on_trial=on_trial,
            on_progress=on_progress,
        )  # fmt: skip
        fitted.saved_to = monitor_file
        rule = fixed_rule(fitted.monitor, threshold)
        replayed = replay(
            fitted.monitor, test, case_out / "replay",
            threshold=PAPER_THRESHOLD if threshold is None else threshold, rule=rule,
            allow_training_episodes=allow,
        )  # fmt: skip
        seen = seen_episodes(fitted.monitor, test, allow, "analyse")
        report = write_evaluation(
            evaluated(fitted.monitor, test, threshold=threshold).with_seen(seen),
            case_out / "report",
            monitor_file=monitor_file,
        )
        shown = viz(
            case_out / "monitor.npz", test, case_out / f"{name}.rrd", threshold=threshold,
            pictures=case_out / "pictures", monitor_file=monitor_file,
        )  # fmt: skip
    except (SmarlaError, OSError) as exc:
        return message_of(exc)
    shown.rrd, shown.pictures = output.shown(shown.rrd), [output.shown(p) for p in shown.pictures]
    return CaseAnalysis(name, fitted, test, replayed, report, shown)


def case_damage(result: CaseAnalysis) -> list[str]:
    """One line per damaged log of a case, its training logs' then its test logs'."""
    return result.fitted.corpus.damage_warnings() + result.test.damage_warnings()


def _case_hint(samples: Path) -> str:
    """What to pass instead of a case folder (one holding train/ and test/ itself)."""
    if (samples / "train").is_dir() and (samples / "test").is_dir():
        parent = samples.parent if samples.name else samples.resolve().parent
        return (
            f"; {samples} is itself a case folder (its own train/ and test/): pass its "
            f"parent, {parent}, or train on {samples / 'train'} and evaluate on "
            f"{samples / 'test'}"
        )
    return ""


def analysis_table(results: dict[str, CaseAnalysis]) -> pd.DataFrame:
    """Per case its rule's row, then (SMARLA) the paper's: case, model, design, d and
    abstract_states (only where some case's monitor reads abstract states; empty for the
    others), criterion, TP/FP/FN/TN, recall, fp_rate, mean_alarm_step."""
    from ..evaluation.describe import design_text, model_name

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


def write_analysis_pages(output, samples, threshold, table, *, results, failed) -> None:
    """index.md and index.html in output.folder: the cases' table, links to each case's
    report; the command they quote names the final folder."""
    from ..evaluation.html_report import write_analysis_html
    from ..evaluation.report import markdown_table

    out = output.folder
    command = one_line(f"smarla analyse {samples} --out {output.final}")
    rules, starts = case_rules(results, threshold), start_alarms(results)  # both pages' own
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
        markdown_table(table) if results else "No case finished.",  # "-": no number
        "",
    ]
    timing = SUMMARY[[s.key for s in SUMMARY].index("mean_alarm_step") :]
    lines += ["; ".join(f"{s.name}: {s.sentence}" for s in timing) + ".", ""]
    lines += [f"- {name}: {text}" for name, text in starts.items()]
    lines += [
        f"- **{markdown_text(name)}**: alarm rule {markdown_text(rule.describe())}; "
        f"{markdown_text(reads)}. Promise: {markdown_text(promise)}"
        for name, (rule, reads, promise) in rules.items()
    ] + [""]
    lines += [
        f"- **{markdown_text(name)}**: {result.replayed.training_episodes} of its "
        f"{result.test.n_episodes} test episodes are training episodes (allowed, marked "
        "`training_episode`): not test results"
        for name, result in results.items()
        if result.replayed.training_episodes
    ]
    # Case names are folder names: text escaped, links percent-encoded (never a scheme).
    lines += [
        f"- [{markdown_text(name)} report]({relative_link(name, 'report', 'index.md')})"
        for name in results
    ]
    lines += [
        f"- **{markdown_text(name)}**: warning: {markdown_text(warning)}"
        for name, result in results.items()
        for warning in case_damage(result)
    ]
    lines += [
        f"- **{markdown_text(name)} failed**: {markdown_text(error)}"
        for name, error in failed.items()
    ]
    atomic_write_text(out / "index.md", "\n".join(lines) + "\n")
    cases = []
    for name, result in results.items():
        # The monitor's rule comes first; every summary column, as Python numbers.
        rule_row = result.replayed.summary.to_dict(orient="records")[0]
        cases.append(
            {
                "case": name,
                "model": result.report["monitor"]["model_name"],
                "design": result.report["monitor"]["design"],
                "rule": result.report["alarm_rule"]["description"],
                "reads": rules[name][1],
                "promise": rules[name][2],
                **{k: rule_row[k] for k in SUMMARY_NAMES if k != "criterion"},
                "start_note": starts.get(name, ""),
                "warnings": case_damage(result),
            }
        )
    write_analysis_html(out, cases, failed, command)


def case_rules(results: dict, threshold: float | None) -> dict[str, tuple]:
    """Per case its rule, what the rule reads (its statistic in one sentence) and its promise,
    as the case's own page states them."""
    from ..evaluation.describe import guarantee_text, reads_sentence

    rules = {}
    for name, result in results.items():
        monitor = result.fitted.monitor
        rule = fixed_rule(monitor, threshold) or monitor.rule
        rules[name] = (rule, reads_sentence(monitor, rule), guarantee_text(rule))
    return rules


def start_alarms(results: dict) -> dict[str, str]:
    """Per case whose rule alarms at t=0: how many, in words (first_step_text)."""
    from ..evaluation.describe import first_step_text

    notes = {}
    for name, result in results.items():
        row = result.replayed.summary.iloc[0]  # the monitor's rule comes first
        text = first_step_text(int(row["alarms_at_t0"]), int(row["TP"] + row["FP"]))
        if text:
            notes[name] = text
    return notes
