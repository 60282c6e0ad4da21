"""The report's PNG figures, drawn from figures.py's data (nothing computed here)."""

from __future__ import annotations

from pathlib import Path

from ..base.headless import pyplot
from ..io.atomic import save_with
from ..monitors import LevelSearch, name_of
from .colours import OWN, criterion_style
from .figures import EpisodePanel, Figures, Line


def _save(figure, path: Path) -> None:
    plt = pyplot()
    figure.tight_layout()
    save_with(path, lambda temporary: figure.savefig(temporary, dpi=110))
    plt.close(figure)


def _lines(axis, lines: list[Line], marker: str | None = None) -> None:
    """The rule's line in the monitor's colour, its other criteria after it in greys and
    dashes (as the HTML page draws them)."""
    for k, line in enumerate(lines):
        colour, _, style = (OWN, None, "-") if k == 0 else criterion_style(k - 1)
        axis.plot(line.x, line.y, color=colour, linestyle=style, marker=marker, label=line.label)


def plot_f1_curves(figures: Figures, path: Path, title: str) -> None:
    plt = pyplot()
    figure, axis = plt.subplots(figsize=(7, 4))
    _lines(axis, figures.f1_curves)
    axis.set(xlabel="time step t", ylabel="macro F1", ylim=(0, 1.02), title=title)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    _save(figure, path)


def _panel(axis, panel: EpisodePanel) -> None:
    if panel.band is not None:
        low, up = panel.band
        axis.fill_between(panel.t, low, up, alpha=0.25, color=OWN, label="[Low, Up]")
    for line in panel.others:
        axis.plot(line.x, line.y, color="tab:gray", linewidth=1, label=line.label)
    axis.plot(panel.t, panel.values, color=OWN, label=panel.statistic)
    if panel.threshold is not None:
        axis.axhline(panel.threshold, color="black", linestyle="--", linewidth=1, label="threshold")
    if panel.alarm_step is not None:
        axis.plot(
            [panel.t[panel.alarm_step]],
            [panel.alarm_value],
            marker="X",
            markersize=10,
            color="tab:red",
            linestyle="none",
            label=f"first alarm (t={panel.alarm_step})",
        )
    axis.set(title=f"{panel.role}: episode {panel.episode_id}", xlabel="t")
    axis.grid(alpha=0.3)
    axis.legend(loc="best", fontsize=7)


def plot_risk_examples(figures: Figures, path: Path) -> None:
    plt = pyplot()
    panels = figures.risk_examples
    count = max(1, len(panels))
    figure, axes = plt.subplots(1, count, figsize=(4.2 * count, 3.4), squeeze=False)
    for axis, panel in zip(axes[0], panels, strict=False):
        _panel(axis, panel)
    axes[0][0].set_ylabel(statistic_label_short(figures.statistic))
    _save(figure, path)


def statistic_label_short(statistic: str) -> str:
    return "violation probability" if statistic in ("probability", "upper", "lower") else statistic


def plot_thresholds(figures: Figures, path: Path) -> None:
    plt = pyplot()
    figure, (left, right) = plt.subplots(1, 2, figsize=(9, 3.6))
    _lines(left, figures.thresholds_left, marker="o")
    _lines(right, figures.thresholds_fp, marker="o")
    if figures.rule_point is not None:
        threshold, share, fp = figures.rule_point
        for axis, y in ((left, share), (right, fp)):
            axis.axvline(threshold, color="black", linestyle="--", linewidth=1)
            axis.plot([threshold], [y], marker="*", markersize=14, color="black",
                      linestyle="none", label="the monitor's rule")  # fmt: skip
    left.set(
        xlabel=f"threshold on {figures.statistic}",
        ylabel=f"{name_of('remaining_pct_avg')} (%)",
        title="how early (true positives)",
    )
    right.set(xlabel=f"threshold on {figures.statistic}", ylabel="false positives",
              title="false alarms")  # fmt: skip
    for axis in (left, right):
        axis.grid(alpha=0.3)
    left.legend(fontsize=7)
    _save(figure, path)


def plot_level_search(search: LevelSearch, path: Path) -> None:
    plt = pyplot()
    trials = sorted(search.trials, key=lambda trial: trial.d)
    figure, axis = plt.subplots(figsize=(7, 4))
    d = [trial.d for trial in trials]
    axis.plot(
        d,
        [trial.holdout_macro_f1 for trial in trials],
        marker="o",
        color=OWN,
        label="hold-out macro F1",
    )
    axis.axvline(search.chosen_d, color="tab:red", linestyle="--", label="chosen d")
    axis.set(xscale="log", xlabel="abstraction level d", ylabel="macro F1 (70/30 split)")
    axis.grid(alpha=0.3)
    states = axis.twinx()
    states.plot(
        d,
        [trial.n_states for trial in trials],
        marker="s",
        color="tab:gray",
        label="abstract states",
    )
    states.set(yscale="log", ylabel="abstract states")
    lines = axis.get_legend_handles_labels()
    more = states.get_legend_handles_labels()
    axis.legend(lines[0] + more[0], lines[1] + more[1], loc="lower left", fontsize=8)
    _save(figure, path)
