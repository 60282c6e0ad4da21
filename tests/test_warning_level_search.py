"""The calibrated level search's steering: the coarsest, middle and finest levels first (the
others only where those do not tie), widen while the edge level beats its neighbour, stop on a
tie (the level does not matter there), refine around the best towards the neighbours it does
not tie with, flag a real edge."""

from __future__ import annotations

import numpy as np
import pytest

from smarla_logs.monitors import warning_level_search as search_module
from smarla_logs.monitors.warning_level_search import WarningTrial, search_warning_levels


class FakeCorpus:
    """Stands for a corpus with `distinct` distinct Q-vectors (distinct_rows is patched)."""

    def __init__(self, distinct: int):
        self.q_values = np.array([[float(distinct)]])


@pytest.fixture
def scored(monkeypatch):
    """Install a made-up score per vocabulary size; returns the sizes tried, in order."""
    tried: list[int] = []

    def install(score):
        monkeypatch.setattr(search_module, "level_for_state_count", lambda q, n: 1.0 / n)
        monkeypatch.setattr(search_module, "distinct_rows", lambda q: int(q[0, 0]))

        def score_level(corpus, params, stage):
            n = int(round(1.0 / params.d))
            tried.append(n)
            recall, lead = score(n)
            monitor = object()  # what the search hands back for the level it chooses
            return WarningTrial(params.d, n, recall, lead, 0.5, float("nan"), stage), monitor

        monkeypatch.setattr(search_module, "score_level", score_level)
        return tried

    return install


def test_widens_towards_finer_levels_while_they_win(scored) -> None:
    tried = scored(lambda n: (1.0, min(90.0, 10 * np.log10(n))))  # finer is earlier, to 1e9
    search = search_warning_levels(FakeCorpus(10**7))
    assert max(tried) > 100_000  # widened past the default range
    assert search.chosen.n_states == max(t.n_states for t in search.trials)
    assert search.at_edge  # still improving at the last level tried


def test_a_tie_at_the_edge_stops_widening_and_is_no_edge(scored) -> None:
    tried = scored(lambda n: (0.9, 50.0))  # no level matters
    search = search_warning_levels(FakeCorpus(10**6))
    assert min(tried) >= 100 and max(tried) <= 100_000  # nothing widened
    assert search.chosen.n_states == min(tried)  # ties go to the coarser level
    assert not search.at_edge


def test_an_interior_best_is_refined_and_chosen(scored) -> None:
    best = 3000
    tried = scored(lambda n: (1.0, 90.0 - 10 * abs(np.log10(n / best))))
    search = search_warning_levels(FakeCorpus(10**6))
    stages = {t.stage for t in search.trials}
    assert "fine" in stages and "widened" not in stages
    assert 1000 <= search.chosen.n_states <= 10_000 and not search.at_edge
    assert len(tried) == len(set(tried))  # no level is fitted twice


def test_where_the_coarsest_middle_and_finest_levels_tie_no_other_is_tried(scored) -> None:
    tried = scored(lambda n: (0.9, 50.0 + 0.5 * np.log10(n) / 5))  # within a point: ties
    search = search_warning_levels(FakeCorpus(10**6))
    assert tried == [100, 3162, 100_000]  # the screen alone
    assert search.chosen.n_states == 100 and not search.at_edge  # the coarsest of the ties


def test_a_screen_that_does_not_tie_tries_every_coarse_level(scored) -> None:
    tried = scored(lambda n: (1.0 if n < 50_000 else 0.8, 50.0))  # the finest misses some
    search_warning_levels(FakeCorpus(10**6))
    assert [100, 316, 1000, 3162, 10_000, 31_622, 100_000] == sorted(set(tried) & COARSE)


def test_no_fine_level_between_the_best_and_a_neighbour_it_ties_with(scored) -> None:
    def lead(n: int) -> float:  # best from 316 to 1000 (within a point), falling either side
        above, below = max(0.0, np.log10(n / 1000)), max(0.0, np.log10(316 / n))
        return 90.0 - (0.5 if n < 1000 else 0.0) - 10 * above - 10 * below

    tried = scored(lambda n: (1.0, lead(n)))
    search = search_warning_levels(FakeCorpus(10**6))
    assert search.chosen.n_states == 316  # the coarser of the two that tie
    fine = [t.n_states for t in search.trials if t.stage == "fine"]
    assert fine == [int(round(np.sqrt(316 * 100)))]  # towards 100 only, not towards 1000
    assert len(tried) == len(set(tried))


COARSE = {100, 316, 1000, 3162, 10_000, 31_622, 100_000}
