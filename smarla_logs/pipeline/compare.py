"""compare: the monitors side by side at one false-alarm budget (evaluation.comparison)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ..monitors import DEFAULT_FALSE_ALARM_RATE, DEFAULT_FEATURES, check_corpus_fits
from .inputs import Logs, as_corpus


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
    from ..evaluation.comparison import DEFAULT_SEEDS, write_comparison

    train_corpus, test_corpus = as_corpus(train), as_corpus(test, allow_mixed_agents=True)
    check_corpus_fits(test_corpus, train_corpus.case, train_corpus.n_actions)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)  # once the inputs hold: a refusal makes no folder
    return write_comparison(
        train_corpus, test_corpus, out, d=d, features=features,
        seeds=DEFAULT_SEEDS if seeds is None else tuple(seeds), rate=false_alarm_rate,
        on_fit=on_fit,
    )  # fmt: skip


def compare_page(train: Logs, test: Logs, out: str | Path, **keywords) -> dict:
    """`smarla compare`: compare()'s files, and out/index.md and out/index.html, a page with
    the monitors side by side (compare()'s keywords); returns compare()'s result."""
    from ..atomic import atomic_write_text
    from ..evaluation.html_report import write_comparison_html

    test_corpus = as_corpus(test, allow_mixed_agents=True)
    comparison = compare(train, test_corpus, out, **keywords)
    out = Path(out)
    title = f"{test_corpus.case}: monitors side by side"
    atomic_write_text(out / "index.md", f"# {title}\n\n" + comparison["markdown"])
    write_comparison_html(out, comparison, title)
    return comparison


def comparison_fits(seeds: int) -> int:
    """How many fits a comparison over `seeds` seeds makes (one per candidate and seed)."""
    from ..evaluation.comparison import CANDIDATES

    return seeds * len(CANDIDATES)
