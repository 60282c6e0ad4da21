"""What a fit's and a replay's logs must be, refused in one MonitorError line before any work:
episodes of the monitor's case and action count with finite Q-values; to fit, both labels (two
of each to calibrate) and enough calibration episodes for a confidence; at a level d, two
abstract states at least (a model that reads abstract states asks this of its level)."""

from __future__ import annotations

import math

import numpy as np

from ..base.errors import MonitorError
from ..base.words import Named, Worded
from ..corpus import Corpus
from .abstraction import count_states
from .rule.calibration import episodes_needed, percent
from .settings import Params, calibrating


def check_corpus_fits(
    corpus: Corpus, case: str | None = None, n_actions: int | None = None
) -> None:
    """The corpus has episodes, of this case and action count, with finite Q-values."""
    if corpus.n_episodes == 0:
        raise MonitorError("the corpus holds no complete episodes")
    if case is not None and corpus.case != case:
        raise MonitorError(
            f"{corpus.files[0]}: logs of case {corpus.case!r}, monitor was trained on {case!r}"
        )
    if n_actions is not None and corpus.n_actions != n_actions:
        raise MonitorError(
            f"{corpus.files[0]}: logs have {corpus.n_actions} actions, monitor expects {n_actions}"
        )
    bad = ~np.isfinite(corpus.q_values).all(axis=1)
    if bad.any():
        step = int(np.flatnonzero(bad)[0])
        episode = int(np.searchsorted(corpus.offsets, step, side="right") - 1)
        file = corpus.files[corpus.file_index[episode]]
        raise MonitorError(
            f"{file}: episode {corpus.episode_id[episode]} has non-finite "
            f"Q-values at step {step - corpus.offsets[episode]}"
        )


def check_trainable(corpus: Corpus, calibrating: bool) -> bool:
    """A training corpus needs safe and unsafe episodes, and to calibrate, two of each.
    Returns whether it can be split (two of each)."""
    check_corpus_fits(corpus)
    labels = corpus.unsafe
    if labels.all() or not labels.any():
        raise MonitorError(
            f"{corpus.files[0]}: training corpus needs both safe and unsafe "
            f"episodes ({int(labels.sum())} of {len(labels)} unsafe)"
        )
    can_split = min(labels.sum(), (~labels).sum()) >= 2
    if calibrating and not can_split:
        raise MonitorError(
            f"{corpus.files[0]}: too few episodes to calibrate the alarm rule "
            f"({int(labels.sum())} unsafe, {int((~labels).sum())} safe; each needs >= 2)"
        )
    return bool(can_split)


def check_calibration_size(corpus: Corpus, params: Params) -> None:
    """With a confidence, the split's safe calibration episodes must be enough for a finite
    threshold; refused before any fit, naming how many are needed. (The marginal rule with
    too few is warned of, rule/checks.py, as it always was.)"""
    if params.confidence is None or params.false_alarm_rate is None or params.holdout <= 0:
        return
    rate, confidence = params.false_alarm_rate, params.confidence
    _, calibration = corpus.split(params.holdout, params.seed)
    n_safe = int((~corpus.unsafe[calibration]).sum())
    needed = episodes_needed(rate, confidence)
    if n_safe < needed:
        total_safe = int((~corpus.unsafe).sum())
        in_all = math.ceil(needed / params.holdout)
        raise MonitorError(
            Worded(
                f"{corpus.files[0]}: a {rate:.1%} false-alarm budget at {percent(confidence)} "
                f"confidence needs {needed} safe calibration episodes; the "
                f"{params.holdout:.0%} calibration share of these logs holds {n_safe} (of "
                f"{total_safe} safe): record about {in_all} safe episodes, or lower ",
                Named("confidence"),
                " or raise ",
                Named("false_alarm_rate"),
            )
        )


def check_fittable(corpus: Corpus, params: Params, *, d: float | None = None) -> bool:
    """Refuses, before any fitting, a fit with `params` these logs cannot make: both labels
    (two of each to calibrate), enough calibration episodes for a confidence, and at level `d`
    (where one is given) two abstract states at least. Returns whether they can be split."""
    can_split = check_trainable(corpus, calibrating(params))
    check_calibration_size(corpus, params)
    if d is not None:
        check_level(corpus, d)
    return can_split


def check_level(corpus: Corpus, d: float) -> None:
    """A level must tell at least two abstract states apart on the training logs."""
    n_states = count_states(corpus.q_values, d)
    if n_states < 2:
        raise MonitorError(
            f"{corpus.files[0]}: abstraction level d={d:g} gives {n_states} abstract "
            "state on these logs, so the monitor could tell nothing apart; choose a smaller d"
        )
