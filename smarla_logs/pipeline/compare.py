"""compare: the monitors side by side at one false-alarm budget (evaluation.comparison)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ..base.names import markdown_text
from ..corpus import check_same_recording
from ..monitors import DEFAULT_FALSE_ALARM_RATE, DEFAULT_FEATURES, check_corpus_fits
from .inputs import Logs, as_corpus, input_paths, seen_in_training


def compare(train: Logs, test: Logs, out: str | Path, *, overwrite: bool = False, **keywords):
    """SMARLA, prefix training, the hybrid and two Q-value baselines side by side at one
    false-alarm budget (compare_into's keywords), into `out`: refused where it holds anything
    but an earlier output, that too unless overwrite (then replaced whole), its files
    appearing together (staged_outputs)."""
    from ..io.staged_outputs import output_folder

    inputs = input_paths(train) + input_paths(test)
    with output_folder(out, verb="compare", overwrite=overwrite, inputs=inputs) as output:
        compared = compare_into(output.folder, train, test, **keywords)
        output.warnings.extend(compared["warnings"])
        return compared


def compare_into(
    out: str | Path,
    train: Logs,
    test: Logs,
    *,
    d: float | None = None,
    features: str = DEFAULT_FEATURES,
    seeds: Sequence[int] | None = None,
    false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
    on_fit: Callable[[str, int], None] | None = None,
    allow_training_episodes: bool = False,
) -> dict:
    """SMARLA, prefix training, the hybrid and two Q-value baselines side by side at one
    false-alarm budget, each seed a split and a fit: comparison*.csv, roc_auc_by_step.png under
    `out`; returns {"table", "signals", "markdown", "training_episodes", "damage" (a line per
    damaged log, corpus/damage.py), "warnings" (those and the training episodes')}. d None:
    the middle of the level search's range for the candidates that need a level.
    on_fit(candidate, seed) as each is fitted. seeds None: the comparison's default
    (evaluation.comparison.DEFAULT_SEEDS). Test episodes that are episodes of `train` (by
    content) are refused unless allow_training_episodes: then the result's
    training_episodes counts them and its markdown says so."""
    from ..evaluation.comparison import DEFAULT_SEEDS, write_comparison

    train_corpus, test_corpus = as_corpus(train), as_corpus(test, allow_mixed_agents=True)
    check_corpus_fits(test_corpus, train_corpus.case, train_corpus.n_actions)
    check_same_recording(train_corpus, test_corpus)
    seen = seen_in_training(
        train_corpus, test_corpus, allow_training_episodes, names=("train", "test")
    )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    compared = write_comparison(
        train_corpus, test_corpus, out, d=d, features=features,
        seeds=DEFAULT_SEEDS if seeds is None else tuple(seeds), rate=false_alarm_rate,
        on_fit=on_fit,
    )  # fmt: skip
    compared["training_episodes"] = seen.to_dict()
    # What the logs could not give (damage.py), then the training episodes among the test's.
    compared["damage"] = train_corpus.damage_warnings() + test_corpus.damage_warnings()
    compared["warnings"] = compared["damage"] + ([seen.note()] if seen.count else [])
    if seen.count:
        compared["markdown"] = f"**Warning:** {seen.note()}\n\n" + compared["markdown"]
    return compared


def compare_page(
    train: Logs, test: Logs, out: str | Path, *, overwrite: bool = False, **keywords
) -> dict:
    """`smarla compare`: compare()'s files, and out/index.md and out/index.html, a page with
    the monitors side by side (compare_into's keywords); returns compare()'s result."""
    from ..evaluation.html_report import write_comparison_html
    from ..io.atomic import atomic_write_text
    from ..io.staged_outputs import output_folder

    inputs = input_paths(train) + input_paths(test)
    test_corpus = as_corpus(test, allow_mixed_agents=True)
    with output_folder(out, verb="compare", overwrite=overwrite, inputs=inputs) as output:
        comparison = compare_into(output.folder, train, test_corpus, **keywords)
        title = f"{test_corpus.case}: monitors side by side"
        said = "".join(f"**Warning:** {markdown_text(line)}\n\n" for line in comparison["damage"])
        atomic_write_text(
            output.folder / "index.md", f"# {title}\n\n" + said + comparison["markdown"]
        )
        write_comparison_html(output.folder, comparison, title)
        output.warnings.extend(comparison["warnings"])
    return comparison


def comparison_fits(seeds: int) -> int:
    """How many fits a comparison over `seeds` seeds makes (one per candidate and seed)."""
    from ..evaluation.comparison import CANDIDATES

    return seeds * len(CANDIDATES)
