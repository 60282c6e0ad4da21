"""Monitors side by side at one false-alarm budget, on the same split, over several seeds.

Every candidate scores each step from the Q-values of steps 0..t and is fitted on the fit part
of the training logs; its alarm rule is calibrated on the calibration part with the same split
conformal rule (calibration.py: the running maximum of the score, strict >); the test logs
only measure. Per seed s the split and the models use seed s, so the spread covers both.

Candidates (each model's own, from its class: `candidates`, `comparison_candidates`):
- smarla: the paper's forest over abstract-state presence, trained on whole episodes, at the
  monitor's level d; its score is the upper bound.
- smarla-prefixes: the same forest trained on prefixes (labels from the episode): up to
  PREFIXES_PER_EPISODE distinct prefixes per episode, drawn uniformly, as the hybrid's rows.
- hybrid: the hybrid at the same d, its design chosen on the same fit episodes.
- step-classifier: boosted trees on the current Q-vector, t and the Q-gap only.
- any other registered model's candidates (a plug-in's `candidates`: docs/your-own-monitor.md);
- q-threshold: one Q statistic (the Q-gap or max Q, in either direction), the pair chosen by
  recall at the budget on the fit part itself, then calibrated like the others.

Every model is fitted through smarla_logs.monitors' fit_uncalibrated with a settings record;
this module measures, it builds no model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..base.callbacks import ignore
from ..corpus import Corpus
from ..io.atomic import save_with
from ..monitors import (
    ALARM_STEP_COLUMN,
    DEFAULT_FALSE_ALARM_RATE,
    DEFAULT_FEATURES,
    DEFAULT_HOLDOUT,
    EPISODE_LEFT_COLUMN,
    FALSE_ALARMS_COLUMN,
    RECALL_COLUMN,
    calibrate,
    decision_row,
    first_flagged,
    fit_uncalibrated,
    models,
    provisional_level,
    q_statistics,
    rates,
)
from .colours import BASELINE, palette_colour
from .describe import signal_name
from .figures import auc_by_step, running_max

Q_THRESHOLD = "q-threshold"  # the best single Q statistic, no model: the comparison's own

# The table's columns the page's bars draw, by what they hold (their names: monitors.vocabulary).
BAR_COLUMNS = {
    "recall": RECALL_COLUMN,
    "left": EPISODE_LEFT_COLUMN,
    "false_alarms": FALSE_ALARMS_COLUMN,
}


def _candidates() -> dict[str, type]:
    """Each registered model's comparison candidates (the shipped models first), by name."""
    return {name: kind for kind in models().values() for name in kind.candidates}


def __getattr__(name: str):
    if name == "CANDIDATES":  # the registered models' candidates, then the comparison's own
        return (*_candidates(), Q_THRESHOLD)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


DEFAULT_SEEDS = (0, 1, 2, 3, 4)  # the api's default too
AUC_POINTS = 40  # steps t at which the per-step ROC AUC is measured


@dataclass
class Scorer:
    """A fitted candidate: per-step scores of any corpus, and what it is."""

    score: Callable[[Corpus], np.ndarray]
    detail: str
    importance: dict[str, float] | None = None  # the boosted models' share of split gain


def candidate_settings(name: str, *, d: float, features: str, seed: int, rate: float):
    """The settings record each model candidate is fitted with (None: q-threshold's, no model)."""
    if name == Q_THRESHOLD:
        return None
    kind = _candidates().get(name)
    if kind is None:
        raise ValueError(f"unknown candidate {name!r}")
    return kind.comparison_candidates(d=d, features=features, seed=seed, rate=rate)[name]


def fit_candidate(name: str, fit: Corpus, *, d: float, features: str, seed: int, rate: float):
    params = candidate_settings(name, d=d, features=features, seed=seed, rate=rate)
    if params is None:
        return _fit_q_threshold(fit, rate)
    monitor, statistic = fit_uncalibrated(fit, params)
    detail = _candidates()[name].candidate_detail(name, monitor, statistic, d=d, features=features)
    importance = monitor.info.feature_importance or None
    return Scorer(lambda c: monitor.risk_curves(c).value(statistic), detail, importance)


def _fit_q_threshold(fit: Corpus, rate: float) -> Scorer:
    def quality(values: np.ndarray) -> tuple[float, float]:
        rule = calibrate(values, fit.offsets, fit.unsafe, rate, statistic="probability")
        return (rule.calibration_recall or 0.0, rule.calibration_remaining_pct or 0.0)

    statistics = q_statistics(fit.q_values)
    best = max(statistics, key=lambda name: quality(statistics[name]))
    return Scorer(lambda c: q_statistics(c.q_values)[best], f"score {best}")


def compare(
    train: Corpus,
    test: Corpus,
    d: float,
    *,
    features: str = DEFAULT_FEATURES,
    seeds=DEFAULT_SEEDS,
    rate: float = DEFAULT_FALSE_ALARM_RATE,
    holdout: float = DEFAULT_HOLDOUT,
    candidates=None,
    on_fit: Callable[[str, int], None] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(one row per candidate and seed, per-step AUC per candidate and seed, split-gain shares
    of the boosted candidates per seed)."""
    steps = np.unique(np.linspace(0, np.percentile(test.lengths, 90) - 1, AUC_POINTS).astype(int))
    rows, aucs, gains = [], [], []
    candidates = (*_candidates(), Q_THRESHOLD) if candidates is None else candidates
    for seed in seeds:
        fit_ids, calibration_ids = train.split(holdout, seed)
        fit, calibration = train.subset(fit_ids), train.subset(calibration_ids)
        for name in candidates:
            (on_fit or ignore)(name, seed)
            scorer = fit_candidate(name, fit, d=d, features=features, seed=seed, rate=rate)
            for feature, share in (scorer.importance or {}).items():
                gains.append({"candidate": name, "seed": seed, "feature": feature, "gain": share})
            rule = calibrate(
                scorer.score(calibration),
                calibration.offsets,
                calibration.unsafe,
                rate,
                statistic="score",
            )
            scores = scorer.score(test)
            first = first_flagged(rule.fires(scores), test.offsets)
            row = decision_row(first, test.lengths, test.unsafe)
            running = running_max(scores, test.offsets)
            auc = auc_by_step(running, test, steps)
            rows.append(
                {
                    "candidate": name,
                    "seed": seed,
                    "detail": scorer.detail,
                    "threshold": rule.to_dict()["threshold"],
                    **rates(row),
                    **row,
                    "mean_auc": float(np.nanmean(auc)) if np.isfinite(auc).any() else np.nan,
                }
            )
            aucs += [
                {"candidate": name, "seed": seed, "t": int(t), "auc": a}
                for t, a in zip(steps, auc, strict=True)
            ]
    return pd.DataFrame(rows), pd.DataFrame(aucs), pd.DataFrame(gains)


def monitor_colours(names) -> dict[str, str]:
    """Each monitor's colour, the same on every chart and page whichever monitors it is drawn
    beside: q-threshold its own (BASELINE), a registered candidate the colour of its place in
    the registry's order (the shipped models first), any other name the next ones, by name."""
    known = list(_candidates())
    others = sorted({n for n in names if n not in known and n != Q_THRESHOLD})
    place = {name: k for k, name in enumerate(known + others)}
    return {n: BASELINE if n == Q_THRESHOLD else palette_colour(place[n]) for n in names}


def gains_candidate(gains: pd.DataFrame) -> str | None:
    """The candidate whose split gains top_signals gives by default: the first with any, in
    the comparison's order (the hybrid's); None when no candidate records split gains."""
    return next(iter(_order(gains.candidate)), None) if not gains.empty else None


def top_signals(gains: pd.DataFrame, candidate: str | None = None, top: int = 8) -> pd.DataFrame:
    """The candidate's features by mean share of split gain over seeds, largest first (None:
    gains_candidate's)."""
    if gains.empty:
        return pd.DataFrame(columns=["feature", "gain share %"])
    candidate = candidate if candidate is not None else gains_candidate(gains)
    if candidate not in set(gains.candidate):
        return pd.DataFrame(columns=["feature", "gain share %"])
    part = gains[gains.candidate == candidate]
    # A feature its design did not have in some seed counts 0 there (designs may differ).
    mean = part.groupby("feature").gain.sum() / part.seed.nunique()
    mean = mean.sort_values(ascending=False).head(top)
    return pd.DataFrame({"feature": mean.index, "gain share %": (mean.values * 100).round(1)})


def summarise(rows: pd.DataFrame) -> pd.DataFrame:
    """Per candidate: mean and range over seeds of recall, false alarms, decision and lead."""
    out = []
    for name in _order(rows.candidate):
        part = rows[rows.candidate == name]

        def spread(column: str, scale: float = 1.0, digits: int = 1, part=part) -> str:
            values = part[column].astype(float) * scale
            if values.isna().all():
                return ""
            text = f"{values.mean():.{digits}f}"
            if len(values) > 1:
                text += f" [{values.min():.{digits}f}-{values.max():.{digits}f}]"
            return text

        out.append(
            {
                "monitor": name,
                "seeds": len(part),
                "caught": f"{part.TP.mean():.1f}/{int(part.unsafe.iloc[0])}",
                RECALL_COLUMN: spread("recall", 100),
                FALSE_ALARMS_COLUMN: spread("fp_rate", 100),
                ALARM_STEP_COLUMN: spread("decision_avg"),
                EPISODE_LEFT_COLUMN: spread("remaining_pct_avg"),
                "mean AUC": spread("mean_auc", digits=3),
                "detail": _details(part.detail),
            }
        )
    return pd.DataFrame(out)


def _order(names: pd.Series) -> list[str]:
    """The candidates among `names`, in the comparison's order."""
    present = set(names)
    return [c for c in (*_candidates(), Q_THRESHOLD) if c in present]


def _details(details: pd.Series) -> str:
    """The seeds' details, each once, with how many seeds had it when they differ."""
    counts = details.value_counts(sort=False)
    if len(counts) == 1:
        return str(counts.index[0])
    return "; ".join(f"{text} ({n} seed{'s' * (n > 1)})" for text, n in counts.items())


def plot_auc(aucs: pd.DataFrame, path, title: str) -> None:
    from ..base.headless import pyplot

    plt = pyplot()
    figure, axis = plt.subplots(figsize=(7, 4))
    names = _order(aucs.candidate)
    colours = monitor_colours(names)
    for name in names:
        part = aucs[aucs.candidate == name].groupby("t").auc
        mean = part.mean()
        axis.plot(mean.index, mean.values, label=name, color=colours[name])
        axis.fill_between(
            mean.index, part.min().values, part.max().values, alpha=0.15, color=colours[name]
        )
    axis.axhline(0.5, color="grey", linewidth=0.8, linestyle=":")
    axis.set_xlabel("step t")
    axis.set_ylabel("ROC AUC of the running-max score")
    axis.set_ylim(0, 1.02)  # all of AUC's range: no monitor's curve is cut off
    axis.set_title(title)
    axis.legend(fontsize=8)
    figure.tight_layout()
    save_with(path, lambda temporary: figure.savefig(temporary, dpi=110))
    plt.close(figure)


def write_comparison(
    train: Corpus,
    test: Corpus,
    out,
    *,
    d: float | None,
    features: str = DEFAULT_FEATURES,
    seeds=DEFAULT_SEEDS,
    rate: float = DEFAULT_FALSE_ALARM_RATE,
    on_fit: Callable[[str, int], None] | None = None,
) -> dict:
    """comparison.csv (per candidate and seed), comparison_auc.csv, comparison_gain.csv,
    roc_auc_by_step.png and the Markdown section; returns {"table", "signals", "markdown"}.
    d None (a monitor that reads no abstract states): the middle of the level search's range
    for the candidates that need a level."""
    from .report import markdown_table

    if d is None:
        d = provisional_level(train)
        level = f"at d={d:.4g}, the middle of the level search's range (the monitor has no level)"
    else:
        level = f"at the monitor's level d={d:.4g}"
    rows, aucs, gains = compare(
        train, test, d, features=features, seeds=seeds, rate=rate, on_fit=on_fit
    )
    save_with(out / "comparison.csv", lambda path: rows.to_csv(path, index=False))
    save_with(out / "comparison_auc.csv", lambda path: aucs.to_csv(path, index=False))
    save_with(out / "comparison_gain.csv", lambda path: gains.to_csv(path, index=False))
    signals_of = gains_candidate(gains)
    signals = top_signals(gains, signals_of)
    actions = list(test.metadata[0].action_names) if test.metadata else []
    signals.insert(0, "signal", [signal_name(f, actions) for f in signals.feature])
    plot_auc(aucs, out / "roc_auc_by_step.png", f"{test.case}: per-step ROC AUC, test episodes")
    table = summarise(rows)
    intro = (
        f"Fitted on the fit part and calibrated on the calibration part of the "
        f"{train.n_episodes} training episodes, measured on these {test.n_episodes} test "
        f"episodes ({int(test.unsafe.sum())} unsafe), {level}; "
        f"seeds {', '.join(map(str, seeds))} "
        "(split and model); mean [min-max] over seeds. Decision step and episode left are "
        "over caught unsafe episodes; mean AUC is the per-step ROC AUC of the running-max "
        "score averaged over steps."
    )
    text = "\n".join(
        [
            f"## Monitors side by side at a {rate:.0%} false-alarm budget",
            "",
            intro + " (plot below)",
            "",
            markdown_table(table),
            "",
            "![roc_auc_by_step.png](roc_auc_by_step.png)",
            "",
            f"### Which signals carry the {signals_of}'s warning"
            if signals_of
            else "### No candidate records split gains",
            "",
            "Share of the boosted model's split gain per feature, mean over seeds (whatever "
            "statistic its rule ended up reading; `detail` above says which).",
            "",
            markdown_table(signals),
            "",
        ]
    )
    return {
        "table": table.to_dict(orient="records"),
        "signals": signals.to_dict(orient="records"),
        "signals_of": signals_of,
        "seeds": len(seeds),
        "colours": monitor_colours(list(table.monitor)),  # one per monitor, on every chart
        "columns": BAR_COLUMNS,
        "markdown": text,
        "intro": intro,
        "auc": mean_auc_lines(aucs),
        "rate": rate,
    }


def mean_auc_lines(aucs: pd.DataFrame) -> list[dict]:
    """Per candidate its per-step AUC, mean over seeds (as roc_auc_by_step.png draws it)."""
    lines = []
    for name in _order(aucs.candidate):
        mean = aucs[aucs.candidate == name].groupby("t").auc.mean()
        values = [None if not np.isfinite(v) else round(float(v), 5) for v in mean.values]
        lines.append({"label": name, "x": [int(t) for t in mean.index], "y": values})
    return lines
