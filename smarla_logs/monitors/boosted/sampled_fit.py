"""The boosted model's fit on sampled prefixes (every design of model.py's but the model on
every step): which steps it sees and how they weigh, the episodes that choose its rounds, and
for the model on all features the state columns, cross-fitted.

A level search fits the model on all features at several levels on the same fit episodes
(level_probe.py: a probe at each level tried, then the chosen level in full). The sampled
steps, their weights, the state-risk folds and the bins of the columns that no level changes
are the same at every level: `HybridFit` holds them, and each level's abstract states and state
columns once, so a level fitted twice (probed, then in full) computes them once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...corpus import Corpus, episode_steps, offsets_of
from ..abstraction import QIrrelevanceAbstraction, first_visits
from ..settings import PREFIXES_PER_EPISODE
from .boost_fit import BoostedFit, QuantileBins, fit_boosted
from .step_features import (
    STATE_NAMES,
    StateRisk,
    level_free_rows,
    state_features,
)

ROWS_PER_EPISODE = PREFIXES_PER_EPISODE  # sampled per training episode (all of a shorter one)
RISK_FOLDS = 5
BOOSTING = {
    "max_iter": 200,  # at most: `boost` keeps the rounds that help on held-out episodes
    "max_depth": 5,
    "learning_rate": 0.1,
    "min_samples_leaf": 40,
    "l2_regularization": 1.0,
    "early_stopping": False,
}
MIN_ROUNDS = 10


@dataclass(frozen=True)
class Sample:
    """The steps a fit sees (up to ROWS_PER_EPISODE of each episode), their labels and weights,
    and which of them belong to the episodes set aside to choose the rounds (None: too few
    episodes of a label to set any aside)."""

    picked: np.ndarray
    labels: np.ndarray
    weights: np.ndarray
    validation: np.ndarray | None

    @classmethod
    def of(cls, corpus: Corpus, rng, seed: int) -> Sample:
        picked = _sample_prefixes(corpus.offsets, rng)
        episode = corpus.step_episode[picked]
        labels = corpus.unsafe[episode]
        # Every step of every episode counts once (a sampled row stands for length/k steps),
        # so at each t the classes weigh what the episodes still running at t weigh. Giving
        # each episode one unit instead would overweight the early steps of short (unsafe)
        # episodes, and every episode's start would look risky. Classes are balanced overall.
        lengths = corpus.lengths[episode]
        sampled = np.bincount(episode, minlength=corpus.n_episodes)[episode]
        steps = lengths / sampled
        unsafe_steps = steps[labels].sum() / steps.sum()
        weights = steps * np.where(labels, 0.5 / unsafe_steps, 0.5 / (1 - unsafe_steps))
        # The rounds are chosen on a stratified fifth of the episodes, set aside. (sklearn's
        # own early stopping holds out rows, not episodes, and an episode's rows are alike:
        # it would stop too late.)
        validation = None
        if min(corpus.unsafe.sum(), (~corpus.unsafe).sum()) >= 5:
            _, outer = corpus.split(0.2, seed)
            validation = np.isin(episode, outer)
        return cls(picked, labels, weights, validation)


def fit_sampled(corpus: Corpus, rows: np.ndarray, seed: int, *, refit: bool) -> BoostedFit:
    """The model on `rows` (every step's), fitted on the steps `Sample` picks."""
    sample = Sample.of(corpus, np.random.default_rng(seed), seed)
    return boost(rows[sample.picked], sample, seed, refit=refit)


def boost(
    rows: np.ndarray, sample: Sample, seed: int, *, refit: bool, known_bins=None
) -> BoostedFit:
    """Boosting with as many trees as help on the episodes set aside: the round count with the
    lowest weighted log-loss on them is kept, and (refit) the model is fitted again on all
    rows with that count. `known_bins`: (QuantileBins, binned) of the rows' first columns."""
    return fit_boosted(
        rows,
        sample.labels,
        sample.weights,
        BOOSTING,
        seed=seed,
        validation=sample.validation,
        min_rounds=MIN_ROUNDS,
        refit=refit,
        known_bins=known_bins,
    )


@dataclass(frozen=True)
class LevelRows:
    """The model on all features at one level: its abstraction, the state risks of every fit
    episode, and the sampled steps' state columns (cross-fitted)."""

    abstraction: QIrrelevanceAbstraction
    risk: StateRisk
    state_columns: np.ndarray


@dataclass
class HybridFit:
    """What fits of the model on all features share at every level, on one corpus and seed: the
    sampled steps, the state-risk folds, the level-free columns and their bins (at the first
    fit); and each level fitted, by d, where `keeps_levels` (a level search's)."""

    episodes: np.ndarray  # the corpus's episode ids: the corpus these are of
    seed: int
    fold: np.ndarray  # each episode's state-risk fold
    sample: Sample
    free: np.ndarray  # the sampled steps' level-free columns (step_features.level_free_rows)
    keeps_levels: bool = False
    levels: dict[float, LevelRows] = field(default_factory=dict)
    free_bins: tuple | None = None  # (QuantileBins, binned) of `free`, at the first fit

    @classmethod
    def of(cls, corpus: Corpus, seed: int, *, keeps_levels: bool = False) -> HybridFit:
        rng = np.random.default_rng(seed)
        fold = rng.permutation(corpus.n_episodes) % RISK_FOLDS  # drawn first, then the sample
        sample = Sample.of(corpus, rng, seed)
        # every step's history is needed to compute the columns; only the sampled rows are kept
        free = level_free_rows(corpus.q_values, corpus.offsets)[sample.picked]
        return cls(corpus.episode_id, seed, fold, sample, free, keeps_levels)

    def is_of(self, corpus: Corpus, seed: int) -> bool:
        return seed == self.seed and np.array_equal(corpus.episode_id, self.episodes)

    def fit(self, corpus: Corpus, d: float, *, refit: bool) -> tuple[LevelRows, BoostedFit]:
        """(the level's rows, the model fitted at level d) on `corpus`, the one these are of."""
        level = self.levels.get(d) or self._level_rows(corpus, d)
        if self.keeps_levels:
            self.levels[d] = level
        if self.free_bins is None:
            self.free_bins = QuantileBins.fit_transform(self.free, self.sample.weights)
        rows = np.concatenate([self.free, level.state_columns], axis=1)
        return level, boost(rows, self.sample, self.seed, refit=refit, known_bins=self.free_bins)

    def _level_rows(self, corpus: Corpus, d: float) -> LevelRows:
        abstraction, states = QIrrelevanceAbstraction.of_corpus_with_states(corpus, d)
        first = first_visits(states, corpus.offsets)  # for the risks of every fold too
        n_states = abstraction.n_states
        risk = StateRisk.fit(states, corpus.offsets, corpus.unsafe, n_states, first=first)
        columns = _cross_fitted_state_columns(corpus, states, n_states, fold=self.fold, first=first)
        return LevelRows(abstraction, risk, columns[self.sample.picked])


def _cross_fitted_state_columns(
    corpus: Corpus, states, n_states: int, *, fold, first
) -> np.ndarray:
    """Every step's state columns (`first`: the steps' first_visits), each fold's state risks
    estimated on the other folds."""
    columns = np.empty((corpus.n_steps, len(STATE_NAMES)))
    for k in range(RISK_FOLDS):
        inside, outside = np.flatnonzero(fold == k), np.flatnonzero(fold != k)
        if not len(inside):
            continue
        # The folds' steps and offsets alone (whole sub-corpora would copy every step column)
        others = episode_steps(corpus.offsets, outside)
        others_offsets = offsets_of(corpus.lengths[outside])
        risk = StateRisk.fit(
            states[others], others_offsets, corpus.unsafe[outside], n_states, first=first[others]
        )
        steps = episode_steps(corpus.offsets, inside)
        part_offsets = offsets_of(corpus.lengths[inside])
        columns[steps] = state_features(part_offsets, states[steps], risk, first=first[steps])
    return columns


def _sample_prefixes(offsets: np.ndarray, rng) -> np.ndarray:
    """Step indices: up to ROWS_PER_EPISODE distinct steps of each episode, uniformly."""
    picked = []
    for start, stop in zip(offsets[:-1], offsets[1:], strict=True):
        n = stop - start
        k = min(n, ROWS_PER_EPISODE)
        picked.append(start + np.sort(rng.choice(n, size=k, replace=False)))
    return np.concatenate(picked)
