"""fit and the level search (select_level): a monitor from logs, its checks and its file."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..base.errors import OutputError, SettingsError
from ..base.words import Named, Worded
from ..corpus import Corpus
from ..monitors import DEFAULT_FALSE_ALARM_RATE, PAPER_MODEL, FitSettings, Monitor, model_class
from .inputs import Logs, as_corpus

LEVEL_METHODS = ("calibrated", "paper")


@dataclass
class FitResult:
    monitor: Monitor
    corpus: Corpus
    search: object | None  # the level search, when the level was chosen here
    warnings: list[str] = field(default_factory=list)
    saved_to: Path | None = None


def check_level_search(
    method: str, settings: FitSettings, *, test_given: bool, budget_given: bool | None = None
) -> None:
    """The level search's refusals, before any log is read (the CLI's too: each names its
    setting, which the CLI shows as its option). budget_given: whether a false-alarm budget
    was given; None, when it is other than the default (a caller that parsed its arguments
    knows a default given on purpose from none)."""
    if method not in LEVEL_METHODS:
        raise SettingsError(f"method must be one of {LEVEL_METHODS}, got {method!r}")
    if settings.d is not None:
        raise SettingsError(
            Worded(Named("d", settings.d), ": the level search chooses d; leave it out"),
            setting="d",
        )
    if method == "calibrated":
        if test_given:
            raise SettingsError(
                Worded(
                    "the calibrated method never looks at test logs; ",
                    Named("test"),
                    " is for ",
                    Named("method", "paper"),
                ),
                setting="test",
            )
        return
    if not model_class(settings.model).paper_level_search:
        raise SettingsError(
            Worded("the paper's level search is SMARLA's: use ", Named("model", PAPER_MODEL))
        )
    if settings.params().train_on != "episodes":
        raise SettingsError("the paper's RQ4 search trains on whole episodes", setting="train_on")
    if settings.confidence is not None:
        raise SettingsError(
            Worded(
                "the paper's level search calibrates no rule: leave ", Named("confidence"), " out"
            ),
            setting="confidence",
        )
    if budget_given is None:
        budget_given = settings.false_alarm_rate not in (None, DEFAULT_FALSE_ALARM_RATE)
    if budget_given:
        raise SettingsError(
            Worded(
                "the paper's level search calibrates no rule (it scores hold-out F1); the "
                "budget is for ",
                Named("method", "calibrated"),
            ),
            setting="false_alarm_rate",
        )


def select_level(
    logs: Logs,
    *,
    settings: FitSettings | None = None,
    method: str = "calibrated",
    test: Logs | None = None,
    on_trial: Callable[[object], None] | None = None,
):
    """The abstraction level d of a fit with `settings` (a FitSettings; no d: this chooses
    it). method "calibrated": by early warning at the budget on the calibration episodes, with
    the model alone (a WarningLevelSearch: trials, chosen_d, at_edge). method "paper": SMARLA's
    RQ4 search by hold-out F1 and the earliest plateau on `test` (or the hold-out episodes),
    training on whole episodes (a LevelSearch; it calibrates no rule, so no confidence and no
    budget of its own). features, trees and train_on are SMARLA's: given with the hybrid, an
    error."""
    from ..corpus import check_same_recording
    from ..monitors import search_levels, search_warning_levels

    settings = FitSettings.of(settings)
    check_level_search(method, settings, test_given=test is not None)
    params = settings.params()
    if method == "calibrated":
        return search_warning_levels(as_corpus(logs), params, on_trial=on_trial)
    corpus = as_corpus(logs)
    test_corpus = as_corpus(test) if test is not None else None
    if test_corpus is not None:
        check_same_recording(corpus, test_corpus)
    return search_levels(corpus, test_corpus, params, on_trial=on_trial)


def level_edge_warning(search) -> str:
    return (
        f"the chosen level d={search.chosen_d:.4g} ({search.chosen.n_states} abstract states) "
        "is at the edge of the searched range; a level outside it may warn better"
    )


def unused_level_warning(params, monitor: Monitor) -> list:
    """A level d given to a fit whose design reads no abstract states (the hybrid chooses its
    design after the settings are checked, so d cannot be refused before, as trees are):
    said, never silently dropped."""
    d = getattr(params, "d", None)
    if d is None or monitor.n_states:
        return []
    return [
        Worded(Named("d", d), " not used: the fitted monitor's design reads no abstract states")
    ]


def save_monitor(monitor: Monitor, out: str | Path, *, overwrite: bool = False) -> Path:
    """The monitor's file at `out`, whole (staged_outputs.output_file): refused where a file
    is there already unless overwrite, or where another run writes it; an OutputError in one
    line where it cannot be written (fit's and calibrate's one way to write a monitor)."""
    from ..io.staged_outputs import output_file

    with output_file(out, overwrite=overwrite) as temporary:
        try:
            monitor.save(temporary)
        except OSError as exc:
            raise OutputError(f"{out}: cannot write the monitor ({exc.strerror or exc})") from None
    return Path(out)


def check_monitor_output(out: str | Path, *, overwrite: bool) -> None:
    """A monitor output's refusals, before the work that makes the monitor."""
    from ..io.staged_outputs import check_file_output
    from .preflight import check_output_file

    check_output_file(out, ".npz", strict=False)
    check_file_output(out, overwrite=overwrite)


def fit(
    logs: Logs,
    out: str | Path | None = None,
    *,
    settings: FitSettings | None = None,
    on_trial: Callable[[object], None] | None = None,
    on_progress: Callable[[str, int, int, str], None] | None = None,
    overwrite: bool = False,
) -> FitResult:
    """Fits on 70% of the episodes and calibrates the alarm rule on the rest; without d, the
    level is chosen by calibrated early warning where the monitor's design reads abstract
    states; saves to `out` when given (a file there already is refused unless overwrite).
    `settings`: a FitSettings (default: the defaults;
    fit(logs, settings=FitSettings(d=0.5, model="smarla"))). on_progress(phase, done, total,
    doing) follows the fit (phases "design" and "level"). features, trees and train_on are
    SMARLA's settings: given with the hybrid, they are an error, not ignored. confidence None:
    the marginal rule (the budget on average over calibration draws); C: the budget with
    probability >= C over the draw (too few safe calibration episodes for it is an error
    naming how many it needs). Logs holding more steps than settings.max_steps are fitted on
    an episode-stratified sample of them (read without the rest; the result's corpus and the
    monitor's info.sample say of what), split and calibrated as any corpus: whole episodes."""
    from ..monitors import fit as fit_monitor
    from ..monitors import rule_warnings

    settings = FitSettings.of(settings)
    params = settings.params()
    if out is not None:  # before the fit, not after it
        check_monitor_output(out, overwrite=overwrite)
    corpus = as_corpus(logs, max_steps=settings.max_steps, seed=settings.seed)
    warnings = corpus.damage_warnings()  # what its logs could not give, said first
    monitor, search = fit_monitor(corpus, params, on_trial=on_trial, on_progress=on_progress)
    if search is not None and search.at_edge:
        warnings.append(level_edge_warning(search))
    warnings += unused_level_warning(params, monitor)
    if out is not None:
        save_monitor(monitor, out, overwrite=overwrite)
    report = monitor.info.holdout_report
    if report is not None and report.test_episodes is not None:
        held_out = corpus.subset(report.test_episodes)
        curves = monitor.calibration_curves or monitor.risk_curves(held_out)
        warnings += rule_warnings(monitor.rule, curves, held_out, "hold-out episodes")
    return FitResult(monitor, corpus, search, warnings, Path(out) if out is not None else None)
