"""The words every surface uses for a monitor's decisions: one name and one sentence per
statistic (the summary table's columns, the paper's decision table's, an episode's own), one
way to show each kind of number, the signals by the case's action names, the steps counted
in words. The terminal, index.md, the HTML pages, summary.json, `smarla inspect`, the Rerun
recordings and docs/outputs.md all read them here (a test holds the docs to the sentences).
CSV columns and JSON keys stay the machine keys (`key`); a person reads `name`."""

from __future__ import annotations

import math
from dataclasses import dataclass

# The kinds of number, each shown one way (shown_as): a count as it is, a rate (a share in
# [0, 1]) as a percent with one decimal, steps with one decimal, a share already in % with one
# decimal, a threshold with four.
TEXT, COUNT, RATE, STEPS, PERCENT, THRESHOLD = (
    "text",
    "count",
    "rate",
    "steps",
    "percent",
    "threshold",
)
NONE = "-"  # where a statistic has no value (the timing of a rule that caught nothing)


@dataclass(frozen=True)
class Statistic:
    key: str  # the CSV column, the JSON key
    name: str  # what a person reads: the terminal's, the pages' and the docs' name for it
    sentence: str  # what it holds
    kind: str  # how its number is shown (shown_as)


# A decision's statistics: the summary table's columns, in their order (replay's summary,
# analyse's summary.csv and pages, the terminal's table).
SUMMARY: tuple[Statistic, ...] = (
    Statistic(
        "criterion",
        "criterion",
        "`rule` (the monitor's own), or `paper: upper >= 0.5` (the paper's rule on that "
        "criterion, SMARLA only)",
        TEXT,
    ),
    Statistic("TP", "TP", "unsafe episodes that alarmed", COUNT),
    Statistic("FP", "FP", "safe episodes that alarmed", COUNT),
    Statistic("FN", "FN", "unsafe episodes that did not", COUNT),
    Statistic("TN", "TN", "safe episodes that did not", COUNT),
    Statistic("recall", "recall", "TP / unsafe", RATE),
    Statistic("fp_rate", "false-alarm rate", "FP / safe", RATE),
    Statistic("mean_alarm_step", "mean alarm step", "mean first-alarm step of the TPs", STEPS),
    Statistic(
        "caught_mean_length",
        "mean caught length",
        "mean length of the TPs, in steps (what the mean alarm step is out of)",
        STEPS,
    ),
    Statistic(
        "mean_steps_left",
        "mean steps left",
        "mean steps before the end at a TP's first alarm (n - j - 1)",
        STEPS,
    ),
    Statistic(
        "episode_left_pct",
        "mean episode left",
        "mean share of a TP's episode left at its first alarm, (n - j - 1) / n in %",
        PERCENT,
    ),
    Statistic(
        "alarms_at_t0",
        "alarms at t=0",
        "alarms (TP or FP) at the first step, t=0: decided from the start state alone",
        COUNT,
    ),
)

# The paper's decision table (Table 1) holds the same statistics under its own keys, and their
# spread: one name and one sentence per statistic, whichever key holds it (decision_avg is
# mean_alarm_step).
_SAME = {s.key: s for s in SUMMARY}


def _alias(key: str, same: str) -> Statistic:
    return Statistic(key, _SAME[same].name, _SAME[same].sentence, _SAME[same].kind)


DECISION_TABLE: tuple[Statistic, ...] = (
    *(_SAME[k] for k in ("TP", "FP", "FN", "TN")),
    Statistic("unsafe", "unsafe", "unsafe episodes", COUNT),
    Statistic("decision_min", "earliest alarm step", "earliest first-alarm step of a TP", STEPS),
    _alias("decision_avg", "mean_alarm_step"),
    Statistic("decision_max", "latest alarm step", "latest first-alarm step of a TP", STEPS),
    Statistic(
        "remaining_min",
        "fewest steps left",
        "fewest steps left after a TP's alarm (n - j - 1)",
        STEPS,
    ),
    _alias("remaining_avg", "mean_steps_left"),
    Statistic("remaining_max", "most steps left", "most steps left after a TP's alarm", STEPS),
    _alias("remaining_pct_avg", "episode_left_pct"),
    _SAME["alarms_at_t0"],
    _SAME["recall"],
    _SAME["fp_rate"],
)

# One episode's own (decisions.csv's alarm, the report page's episode table, a recording's
# card): the numbers the summary's means are of.
EPISODE: tuple[Statistic, ...] = (
    Statistic(
        "alarm", "alarm step", "the rule's first alarm step j (none: it never alarmed)", STEPS
    ),
    Statistic("left", "steps left", "steps after the first alarm, n - j - 1", STEPS),
    Statistic("share", "episode left", "the share of the episode left at the first alarm", PERCENT),
)

STATISTICS: dict[str, Statistic] = {s.key: s for s in (*SUMMARY, *DECISION_TABLE)}
# The side-by-side comparison's columns of the decision statistics, each a spread over seeds
# (compare, evaluate --train, the page, results.md): by the statistics' names, a share in %.
RECALL_COLUMN = f"{STATISTICS['recall'].name} (%)"
FALSE_ALARMS_COLUMN = f"{STATISTICS['fp_rate'].name} (%)"
ALARM_STEP_COLUMN = STATISTICS["decision_avg"].name
EPISODE_LEFT_COLUMN = f"{STATISTICS['remaining_pct_avg'].name} (%)"


def is_number(key: str) -> bool:
    """Whether the column `key` is a statistic with a number (not the criterion's name)."""
    return key in STATISTICS and STATISTICS[key].kind != TEXT


def name_of(key: str) -> str:
    """What a person reads for the column `key` (a column no statistic holds: as it is)."""
    statistic = STATISTICS.get(key)
    return key if statistic is None else statistic.name


def _missing(value) -> bool:
    """No number: None, NaN or pandas' NA (named by its type: no pandas import here)."""
    if value is None or type(value).__name__ == "NAType":
        return True
    try:
        return math.isnan(value)
    except TypeError:
        return False


def shown_as(kind: str, value) -> str:
    """`value` as every surface shows a number of this kind ('-' where there is none)."""
    if kind == TEXT:
        return str(value)
    if _missing(value):
        return NONE
    if kind == COUNT:
        return str(int(value))
    if kind == RATE:
        return f"{float(value):.1%}"
    if kind == STEPS:
        return f"{float(value):.1f}"
    if kind == PERCENT:
        return f"{float(value):.1f}%"
    if kind == THRESHOLD:
        return threshold_text(float(value))
    raise ValueError(f"no kind of number {kind!r}")


def shown(key: str, value) -> str:
    """The statistic `key`'s value as every surface shows it."""
    return shown_as(STATISTICS[key].kind, value)


def threshold_text(threshold: float) -> str:
    """A rule's threshold as every surface shows it (the pages' script too: toFixed(4))."""
    return "never" if math.isinf(threshold) else f"{threshold:.4f}"


def rate_text(rate: float) -> str:
    """A share in [0, 1] (recall, a false-alarm rate or budget, a confidence) in %."""
    return shown_as(RATE, rate)


def percent_text(value: float) -> str:
    """A share already in % (the episode left at an alarm)."""
    return shown_as(PERCENT, value)


def steps_text(steps: float) -> str:
    """A mean number of steps (an alarm step, a length, steps left)."""
    return shown_as(STEPS, steps)


def counted(count: int, noun: str, plural: str | None = None) -> str:
    """'1 step', '3 steps': a count with its noun, singular where it is one."""
    return f"{count} {noun if count == 1 else (plural or noun + 's')}"


def signal_name(feature: str, action_names: list[str] | tuple[str, ...]) -> str:
    """A model's feature by the case's names: q_4 -> 'Q(slower)'; q_4 itself where the logs
    name no such action; any other feature (t, q_gap, a Q statistic) as it is."""
    if feature.startswith("q_") and feature[2:].isdigit():
        index = int(feature[2:])
        if index < len(action_names):
            return f"Q({action_names[index]})"
    return feature


def reads_text(statistic: str, meaning: str) -> str:
    """'the rule reads combined: the mean of two ranks ...': the statistic a rule thresholds,
    named and defined in one sentence, as every surface that shows the rule says it."""
    return f"the rule reads {statistic}: {meaning}"


def timing_text(row: dict) -> str:
    """When a rule's caught unsafe episodes alarm, from a summary row (summary_row's keys),
    by the summary's names: the mean alarm step out of the mean caught length, the mean
    steps and share of the episode left."""
    if not row.get("TP"):
        return "no unsafe episode caught: no alarm timing"
    said = {key: f"{name_of(key)} {shown(key, row[key])}" for key in _TIMING}
    return (
        f"caught unsafe episodes: {said['mean_alarm_step']} of a {said['caught_mean_length']}"
        f"; {said['mean_steps_left']}, {said['episode_left_pct']}"
    )


_TIMING = ("mean_alarm_step", "caught_mean_length", "mean_steps_left", "episode_left_pct")


def episode_alarm_text(alarm: int, length: int) -> str:
    """One episode's first alarm: 't=7, 3 steps before its end (27.3% of the episode left)'
    (the report page's script says it the same way)."""
    left = length - alarm - 1
    return (
        f"t={alarm}, {counted(left, 'step')} before its end "
        f"({percent_text(100 * left / length)} of the episode left)"
    )


def in_words(row: dict) -> dict[str, dict[str, str]]:
    """A row's statistics as a person reads them, for JSON beside its machine keys:
    key -> {"name", "text"} (the row's other keys left out)."""
    return {
        key: {"name": STATISTICS[key].name, "text": shown(key, value)}
        for key, value in row.items()
        if is_number(key)
    }


SIGNALS_SHOWN = 5  # the signals a line names (the pages chart more)


def signals_text(gains: dict[str, float], action_names: list[str] | tuple[str, ...]) -> str:
    """'signals (share of split gain): Q(slower) 24.2%, t 21.9%, ...': a boosted model's
    largest shares, its Q-values by the case's action names ('' for a model without)."""
    top = sorted(gains.items(), key=lambda item: -item[1])[:SIGNALS_SHOWN]
    if not top:
        return ""
    named = ", ".join(f"{signal_name(f, action_names)} {rate_text(g)}" for f, g in top)
    return f"signals (share of split gain): {named}"
