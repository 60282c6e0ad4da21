"""The one default fit: the design first, the level only for a design that reads abstract states.

The hybrid chooses among its designs on the fit episodes (`Monitor.fit_design_first`); only a
design that reads abstract states, with no d given, searches the level, and that design is
fitted in full at the chosen level alone. SMARLA always reads abstract states: its level is
searched when not given. Every fit with a calibrated rule (the API's, the calibrated
reproduction's) goes through `fit`. The paper's fixed-rule variants in pipeline/reproduce/
(false_alarm_rate=None: no budget to search a level by, which `fit` refuses) call their model's
own `Monitor.fit` at the level the paper's search chose; a measurement that calibrates its own
rule (the comparison) fits through `fit_uncalibrated`.
"""

from __future__ import annotations

from collections.abc import Callable

from ..corpus import Corpus
from .abstraction import provisional_state_count
from .corpus_checks import check_fittable
from .interface import Monitor, Progress, fit_at_level
from .registry import DEFAULT_MODEL, model_class, registered
from .settings import Params
from .warning_level_search import (
    WarningLevelSearch,
    WarningTrial,
    check_calibrated,
    search_warning_levels,
)


def fit(
    corpus: Corpus,
    params: Params | None = None,
    *,
    on_trial: Callable[[WarningTrial], None] | None = None,
    on_progress: Progress | None = None,
) -> tuple[Monitor, WarningLevelSearch | None]:
    """A calibrated monitor of the model `params` are for (default: the hybrid's defaults),
    and the level search it took (None when it took none). The search's chosen monitor is
    the one returned."""
    params = params if params is not None else registered(DEFAULT_MODEL).Params()
    check_calibrated(params)
    check_fittable(corpus, params)  # before any fit: a confidence may need more episodes
    kind = model_class(params.model)
    if getattr(params, "d", None) is not None or not kind.reads_levels:  # no level to search
        return fit_at_level(corpus, params, on_progress=on_progress), None
    known = {}
    if kind.chooses_design:
        chosen = kind.fit_design_first(corpus, params, on_progress=on_progress)
        if not isinstance(chosen, Monitor):  # the design's settings: its level searched next
            params = chosen
        elif not chosen.n_states:  # its design reads no abstract states
            return chosen, None
        else:  # judged at the provisional level (abstraction.provisional_level), fitted there
            known[provisional_state_count(corpus)] = chosen
    search = search_warning_levels(
        corpus, params, on_trial=on_trial, known=known, on_progress=on_progress
    )
    return search.monitor, search


def fit_uncalibrated(
    corpus: Corpus, params: Params, *, on_progress: Progress | None = None
) -> tuple[Monitor, str]:
    """The model `params` are for, fitted on every episode of `corpus` with no rule calibrated
    (the hybrid's design chosen on them), and the statistic its rule would read."""
    return model_class(params.model).fit_uncalibrated(corpus, params, on_progress=on_progress)
