"""SafetyMonitor: the fitted SMARLA monitor (abstraction + forest), replay, save/load, online.

Replay semantics (the paper's; docs/monitors.md): at step t the monitor scores the prefix 0..t
(or 0..t-1 with `lag=True`, the authors' code). P = mean of the trees' unsafe probabilities,
sigma their standard deviation (ddof=0), Low/Up = P -/+ z * sigma / sqrt(n_trees).
"""

from __future__ import annotations

import numpy as np

from ...base.callbacks import ignore
from ...base.errors import SettingsError
from ...corpus import Corpus, episodes_of_steps
from ...io.backends import forest_jobs, joblib_backend
from ..abstraction import UNSEEN, QIrrelevanceAbstraction, check_vocabulary_order, unseen_so_far
from ..corpus_checks import check_level
from ..interface import Monitor, MonitorInfo, Progress, step_t
from ..scores import Scores
from ..settings import DEFAULT_TRAIN_ON, PREFIXES_PER_EPISODE
from .features import FREQUENCY, PRESENCE, episode_matrix, prefix_changes, prefix_rows
from .forest import ForestLimits, TreeEnsemble, check_forest_shapes
from .incremental import FlatForest, presence_tree_probabilities
from .settings import SMARLA_CRITERIA, SmarlaParams, Z


def _fit_forest(matrix, labels, n_trees: int, seed: int):
    # scikit-learn here, not at the top: --help describes the model without it
    from sklearn.ensemble import RandomForestClassifier

    # n_jobs only spreads the trees: each tree's seed is drawn before dispatch, so the forest
    # is the same for any n_jobs (backends.tree_parallelism sets it for the open backend).
    forest = RandomForestClassifier(
        n_estimators=n_trees, class_weight="balanced", random_state=seed, n_jobs=forest_jobs()
    )
    with joblib_backend():
        forest.fit(matrix, labels)
    forest.n_jobs = 1  # predicting (tests, evaluation) stays in this process
    return forest


class SafetyMonitor(Monitor):
    """SMARLA: the abstract states seen so far, one random forest."""

    Params = SmarlaParams
    label = "SMARLA"
    description = "the paper's forest over abstract states"
    reads_levels = True
    paper_criteria = SMARLA_CRITERIA
    has_bounds = True
    lag_supported = True
    fixed_statistic = "upper"
    paper_level_search = True
    candidates = ("smarla", "smarla-prefixes")

    @property
    def model_label(self) -> str:
        return "SMARLA"

    @property
    def described_design(self) -> str:
        return self.design  # it says its level itself

    @property
    def model_text(self) -> str:
        return f"{self.features} features, {self.ensemble.n_trees} trees"

    @property
    def comparison_features(self) -> str:
        return self.features

    @classmethod
    def comparison_candidates(cls, *, d: float, features: str, seed: int, rate: float):
        return {
            "smarla": SmarlaParams(d=d, features=features, seed=seed, train_on="episodes"),
            "smarla-prefixes": SmarlaParams(
                d=d, features=features, seed=seed, train_on="prefixes",
                prefixes_per_episode=PREFIXES_PER_EPISODE,
            ),
        }  # fmt: skip

    @classmethod
    def candidate_detail(cls, name, monitor, statistic, *, d: float, features: str) -> str:
        return f"d={d:.4g}, {features}"

    def __init__(
        self,
        abstraction: QIrrelevanceAbstraction,
        ensemble: TreeEnsemble,
        features: str,
        train_on: str = DEFAULT_TRAIN_ON,
    ):
        self.abstraction = abstraction
        self.ensemble = ensemble
        self.features = features
        self.train_on = train_on

    # -- training (the split, the rule and the hold-out report are the interface's) --------
    @classmethod
    def prepared(cls, corpus: Corpus, params: SmarlaParams) -> SmarlaParams:
        if params.d is None:
            raise SettingsError("the smarla monitor needs an abstraction level d")
        check_level(corpus, params.d)
        return params

    @classmethod
    def keeps_split_fit(cls, params: SmarlaParams) -> bool:
        return params.refit is False

    @classmethod
    def fit_statistic(
        cls, corpus: Corpus, params: SmarlaParams, *, on_progress: Progress | None = None
    ) -> tuple[SafetyMonitor, str]:
        """The abstraction and the forest on every episode of `corpus`, and the rule's
        `statistic`."""
        (on_progress or ignore)("design", 0, 1, "fitting the forest")
        abstraction = QIrrelevanceAbstraction.of_corpus(corpus, params.d)
        states = abstraction.transform(corpus.q_values)
        features = params.features
        if params.train_on == "prefixes":
            rows = prefix_rows(states, corpus.offsets, abstraction.n_states, features)
            keep = np.arange(rows.matrix.shape[0])
            if params.prefixes_per_episode is not None:
                keep = _sample_per_group(
                    corpus.step_episode[rows.row_step], params.prefixes_per_episode, params.seed
                )
            matrix = rows.matrix[keep]
            labels = corpus.unsafe[corpus.step_episode[rows.row_step[keep]]]
        else:
            matrix = episode_matrix(states, corpus.offsets, abstraction.n_states, features)
            labels = corpus.unsafe
        forest = _fit_forest(matrix, labels, params.trees, params.seed)
        ensemble = TreeEnsemble.from_sklearn(forest, rows=int(matrix.shape[0]))
        return cls(abstraction, ensemble, features, params.train_on), params.statistic

    def learned(self) -> dict:
        return {
            "d": self.abstraction.d,
            "features": self.features,
            "trees": self.ensemble.n_trees,
            "train_on": self.train_on,
        }

    @property
    def n_states(self) -> int:
        return self.abstraction.n_states

    @property
    def has_unseen(self) -> bool:
        return True

    def unseen_states(self, q_values: np.ndarray) -> np.ndarray:
        return self.abstraction.transform(q_values) == UNSEEN

    @property
    def design(self) -> str:
        return (
            f"SMARLA forest of {self.ensemble.n_trees} trees on {self.features} of "
            f"{self.n_states} abstract states (d={self.abstraction.d:.4g})"
        )

    def statistic_description(self, statistic: str) -> str:
        """One sentence: what `statistic` (one its rule may read) is."""
        p = (
            f"P(t), the forest's estimate (the mean of its {self.ensemble.n_trees} trees' "
            "votes) that the episode will end unsafe, from which abstract states steps 0..t "
            "visited"
        )
        half = f"{Z:g} standard deviations of the trees' votes over the square root of their number"
        words = {
            "probability": p,
            "upper": f"Up(t), the upper end of P(t)'s band: P(t) plus {half} "
            "(it crosses a threshold as soon as some trees are sure enough)",
            "lower": f"Low(t), the lower end of P(t)'s band: P(t) minus {half}",
        }
        return words.get(statistic) or super().statistic_description(statistic)

    def params_from_info(self) -> SmarlaParams:
        rule = self.rule
        return SmarlaParams(
            d=self.info.d,
            features=self.info.features,
            trees=self.info.trees,
            train_on=self.info.train_on or DEFAULT_TRAIN_ON,
            seed=self.info.seed,
            false_alarm_rate=rule.false_alarm_rate,
            confidence=rule.confidence,
            statistic=rule.statistic,
        )

    # -- scoring --------------------------------------------------------------------------
    def episode_probability(self, corpus: Corpus) -> np.ndarray:
        """P(unsafe) of each whole episode."""
        states = self.abstraction.transform(corpus.q_values)
        matrix = episode_matrix(states, corpus.offsets, self.abstraction.n_states, self.features)
        return self.ensemble.tree_probabilities(matrix).mean(axis=1)

    def scores(self, corpus: Corpus, lag: bool = False) -> Scores:
        states = self.abstraction.transform(corpus.q_values)
        table, row_of_step = self._prefix_probabilities(states, corpus.offsets)
        if lag:  # step t scores steps 0..t-1: shift by one inside each episode
            shifted = np.empty_like(row_of_step)
            shifted[1:] = row_of_step[:-1]
            shifted[corpus.offsets[:-1]] = -1
            row_of_step = shifted
        # Per distinct prefix, then per step: the same rows reduced once, not once per step.
        p = table.mean(axis=1)[row_of_step]
        sigma = table.std(axis=1)[row_of_step]
        half = Z * sigma / np.sqrt(self.ensemble.n_trees)
        unseen = unseen_so_far(states, corpus.offsets)
        if lag:
            unseen = np.where(step_t(corpus) == 0, 0, np.concatenate([[0], unseen[:-1]]))
        return Scores(p=p, low=p - half, up=p + half, sigma=sigma, unseen=unseen)

    def _prefix_probabilities(
        self, states: np.ndarray, offsets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(distinct prefixes + 1, trees) unsafe probability per tree, the last row the empty
        prefix's, and each step's row. Presence prefixes go through the incremental walk
        (incremental.py, exact); frequency rows through sklearn's own `apply`."""
        n_states = self.abstraction.n_states
        flat = FlatForest.of(self.ensemble) if self.features == PRESENCE else None
        if flat is not None:
            change_steps, row_of_step, _ = prefix_changes(states, offsets, PRESENCE)
            episode = episodes_of_steps(offsets)[change_steps]
            rank = np.arange(len(change_steps)) - np.searchsorted(episode, episode)
            table = presence_tree_probabilities(flat, states[change_steps], episode, rank)
            return table, row_of_step
        rows = prefix_rows(states, offsets, n_states, self.features)
        per_tree = self.ensemble.tree_probabilities(rows.matrix)
        empty = self.ensemble.tree_probabilities(np.zeros((1, n_states)))
        return np.vstack([per_tree, empty]), rows.row_of_step  # row -1: the empty prefix

    def online_scorer(self, statistic: str):
        from .online import OnlineForest

        return OnlineForest(self)

    # -- files ----------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        return {"vocabulary": self.abstraction.vocabulary, **self.ensemble.to_arrays()}

    def file_entries(self) -> dict:
        rows = self.ensemble.rows  # what bounds the trees a load accepts (forest.py)
        return {"n_features": self.n_states} | ({} if rows is None else {"forest_rows": rows})

    @classmethod
    def check_shapes(cls, header: dict, shapes: dict[str, tuple]) -> None:
        """The trees' node counts from their npy headers, before any array is read."""
        info = header["info"]
        check_forest_shapes(shapes, info.get("trees"), _forest_limits(header))

    @classmethod
    def from_arrays(cls, arrays: dict, *, info: MonitorInfo, header: dict) -> SafetyMonitor:
        check_vocabulary_order(arrays["vocabulary"])  # a fit's is sorted: features keep their state
        abstraction = QIrrelevanceAbstraction(info.d, arrays["vocabulary"])
        if abstraction.n_actions != info.n_actions or abstraction.n_states != header["n_features"]:
            raise ValueError("the vocabulary does not match the header's actions and states")
        ensemble = TreeEnsemble.from_arrays(
            arrays,
            info.trees,
            header["n_features"],
            limits=_forest_limits(header),
            rows=header.get("forest_rows"),
        )
        if info.features not in (PRESENCE, FREQUENCY):
            raise ValueError(f"unknown abstract-state features {info.features!r}")
        return cls(abstraction, ensemble, info.features, info.train_on or DEFAULT_TRAIN_ON)


def _forest_limits(header: dict) -> ForestLimits:
    """What a fit with the header's training rows, features and level could grow; the rows
    of an episodes fit are its training episodes at most."""
    info, rows = header["info"], header.get("forest_rows")
    n_features = header.get("n_features")
    if not isinstance(n_features, int) or isinstance(n_features, bool) or n_features < 1:
        raise ValueError(f"impossible feature count {n_features!r}")
    if rows is not None and info.get("train_on") == "episodes":
        episodes = info.get("train_episodes")
        if isinstance(episodes, int) and isinstance(rows, int) and rows > episodes:
            raise ValueError(f"forest_rows {rows} for a fit on {episodes} episodes")
    return ForestLimits.of(rows, n_features, info.get("features") == PRESENCE)


def _sample_per_group(groups: np.ndarray, k: int, seed: int) -> np.ndarray:
    """Indices of at most k members of each group (groups sorted), drawn uniformly."""
    rng = np.random.default_rng(seed)
    keys = rng.random(len(groups))
    order = np.lexsort((keys, groups))  # random order within each group
    starts = np.searchsorted(groups[order], groups[order], side="left")
    rank = np.arange(len(groups)) - starts
    return np.sort(order[rank < k])


__all__ = ["SafetyMonitor"]
