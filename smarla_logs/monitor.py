"""SafetyMonitor: the fitted SMARLA monitor (abstraction + forest), replay, save/load, online.

Replay semantics (the paper's; docs/monitors.md): at step t the monitor scores the prefix 0..t
(or 0..t-1 with `lag=True`, the authors' code). P = mean of the trees' unsafe probabilities,
sigma their standard deviation (ddof=0), Low/Up = P -/+ z * sigma / sqrt(n_trees).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from sklearn.ensemble import RandomForestClassifier
from sklearn.metrics import classification_report

from . import __version__
from .abstraction import UNSEEN, QIrrelevanceAbstraction, count_states
from .backends import current, forest_jobs, joblib_backend
from .calibration import DEFAULT_FALSE_ALARM_RATE, AlarmRule, calibrate
from .corpus import Corpus, local_copy
from .errors import MonitorError
from .features import (
    FREQUENCY,
    KINDS,
    PRESENCE,
    TRAIN_ON,
    episode_matrix,
    prefix_changes,
    prefix_rows,
)
from .forest import LayoutError, TreeEnsemble
from .incremental import FlatForest, presence_tree_probabilities
from .monitor_file import MONITOR_FORMAT, read_monitor_file, version_note, write_monitor
from .settings import (
    DEFAULT_FEATURES,
    DEFAULT_HOLDOUT,
    DEFAULT_SEED,
    DEFAULT_TRAIN_ON,
    DEFAULT_TREES,
)

Z = 1.96
CRITERIA = ("upper", "probability", "lower")


@dataclass
class MonitorInfo:
    case: str
    n_actions: int
    action_names: list[str]
    d: float
    features: str
    n_trees: int
    seed: int
    agent_sha256: str
    corpus_fingerprint: str
    train_episodes: int
    train_unsafe: int
    holdout_report: dict = field(default_factory=dict)
    train_on: str = DEFAULT_TRAIN_ON  # or "prefixes": the forest's training rows
    # The rule that decides an alarm (calibration.py); monitor files written before the rule
    # existed load with the paper's fixed one.
    alarm_rule: dict = field(default_factory=lambda: AlarmRule.fixed().to_dict())
    library_version: str = __version__
    model: str = "smarla"  # "smarla" (this class), "hybrid" or "step" (hybrid.py)
    feature_importance: dict = field(default_factory=dict)  # hybrid/step: share of split gain


@dataclass
class RiskCurves:
    """One row per episode step, episodes in corpus order."""

    episode_index: np.ndarray
    t: np.ndarray
    p: np.ndarray
    sigma: np.ndarray
    low: np.ndarray
    up: np.ndarray
    unseen: np.ndarray  # unseen abstract states so far in the episode
    # Other per-step statistics a rule may read (the hybrid's Q statistics), by name.
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def value(self, criterion: str) -> np.ndarray:
        named = {"upper": self.up, "probability": self.p, "lower": self.low}
        return named[criterion] if criterion in named else self.extra[criterion]


def check_corpus_fits(
    corpus: Corpus, case: str | None = None, n_actions: int | None = None
) -> None:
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


def check_level(corpus: Corpus, d: float) -> None:
    """A level must tell at least two abstract states apart on the training logs."""
    n_states = count_states(corpus.q_values, d)
    if n_states < 2:
        raise MonitorError(
            f"{corpus.files[0]}: abstraction level d={d:g} gives {n_states} abstract "
            "state on these logs, so the monitor could tell nothing apart; choose a smaller d"
        )


def _fit_forest(matrix, labels, n_trees: int, seed: int) -> RandomForestClassifier:
    # n_jobs only spreads the trees: each tree's seed is drawn before dispatch, so the forest
    # is the same for any n_jobs (backends.tree_parallelism sets it for the open backend).
    forest = RandomForestClassifier(
        n_estimators=n_trees, class_weight="balanced", random_state=seed, n_jobs=forest_jobs()
    )
    with joblib_backend():
        forest.fit(matrix, labels)
    forest.n_jobs = 1  # predicting (tests, evaluation) stays in this process
    return forest


def fit_abstraction(corpus: Corpus, d: float) -> QIrrelevanceAbstraction:
    """The vocabulary of the corpus; on the Ray backend, a distributed unique over its files
    (local processes would spend longer starting than the unique takes)."""
    backend = current()
    if backend.name != "ray" or len(corpus.files) < 2:
        return QIrrelevanceAbstraction.fit(corpus.q_values, d)
    step_file = corpus.file_index[corpus.step_episode]
    parts = [corpus.q_values[step_file == i] for i in np.unique(step_file)]
    return QIrrelevanceAbstraction.fit_parts(parts, d, backend)


class SafetyMonitor:
    def __init__(
        self, abstraction: QIrrelevanceAbstraction, ensemble: TreeEnsemble, info: MonitorInfo
    ):
        self.abstraction = abstraction
        self.ensemble = ensemble
        self.info = info
        self.calibration_curves: RiskCurves | None = None  # set by fit; not saved

    # -- training -------------------------------------------------------------------------
    @classmethod
    def fit(
        cls,
        corpus: Corpus,
        d: float,
        features: str = DEFAULT_FEATURES,
        n_trees: int = DEFAULT_TREES,
        seed: int = DEFAULT_SEED,
        holdout: float = DEFAULT_HOLDOUT,
        refit: bool = True,
        train_on: str = DEFAULT_TRAIN_ON,
        false_alarm_rate: float | None = DEFAULT_FALSE_ALARM_RATE,
        statistic: str = "upper",
        prefixes_per_episode: int | None = None,
    ) -> SafetyMonitor:
        """Splits the episodes (stratified, `holdout` of them held out) and reports macro and
        per-class metrics of whole-episode predictions on the held-out part.

        With a false-alarm rate A (the default): the held-out part is the calibration set, the
        monitor is the one fitted on the rest (vocabulary included), and its rule alarms when
        `statistic` exceeds the split-conformal threshold (calibration.py). It is not refitted
        on all episodes: the guarantee needs calibration episodes the forest never saw.
        With false_alarm_rate=None (the paper): the monitor is refitted on all episodes
        (refit=False keeps the split's, which the level search needs) and alarms at the fixed
        `statistic` >= 0.5. holdout=0 fits on everything, with the fixed rule.
        prefixes_per_episode (train_on="prefixes"): train on at most this many of each
        episode's distinct prefixes, drawn uniformly (all of them when None)."""
        if features not in KINDS:
            raise MonitorError(f"features must be one of {KINDS}, got {features!r}")
        if train_on not in TRAIN_ON:
            raise MonitorError(f"train_on must be one of {TRAIN_ON}, got {train_on!r}")
        if statistic not in CRITERIA:
            raise MonitorError(f"statistic must be one of {CRITERIA}, got {statistic!r}")
        check_corpus_fits(corpus)
        check_level(corpus, d)
        labels = corpus.unsafe
        if labels.all() or not labels.any():
            raise MonitorError(
                f"{corpus.files[0]}: training corpus needs both safe and unsafe "
                f"episodes ({int(labels.sum())} of {len(labels)} unsafe)"
            )
        calibrating = false_alarm_rate is not None and holdout > 0
        can_split = min(labels.sum(), (~labels).sum()) >= 2
        if calibrating and not can_split:
            raise MonitorError(
                f"{corpus.files[0]}: too few episodes to calibrate the alarm rule "
                f"({int(labels.sum())} unsafe, {int((~labels).sum())} safe; each needs >= 2)"
            )
        report = {}
        if holdout > 0 and can_split:
            train, test = corpus.split(holdout, seed)
            part = corpus.subset(train)
            model = cls._fit_on(part, d, features, n_trees, seed, train_on, prefixes_per_episode)
            held_out = corpus.subset(test)
            predicted = model.episode_probability(held_out) >= 0.5
            report = classification_report(
                labels[test],
                predicted,
                output_dict=True,
                zero_division=0,
                target_names=["safe", "unsafe"],
            )
            report["n_train"], report["n_test"] = len(train), len(test)
            report["test_episodes"] = [int(i) for i in test]
            model.info.holdout_report = report
            if calibrating:
                curves = model.risk_curves(held_out)
                model.calibration_curves = curves
                rule = calibrate(
                    curves.value(statistic),
                    held_out.offsets,
                    held_out.unsafe,
                    false_alarm_rate,
                    statistic,
                )
                model.info.alarm_rule = rule.to_dict()
                return model
            if not refit:
                return model
        monitor = cls._fit_on(corpus, d, features, n_trees, seed, train_on, prefixes_per_episode)
        monitor.info.holdout_report = report
        return monitor

    @property
    def rule(self) -> AlarmRule:
        return AlarmRule.from_dict(self.info.alarm_rule)

    @property
    def n_states(self) -> int:
        return self.abstraction.n_states

    @classmethod
    def _fit_on(
        cls,
        corpus: Corpus,
        d: float,
        features: str,
        n_trees: int,
        seed: int,
        train_on: str = DEFAULT_TRAIN_ON,
        prefixes_per_episode: int | None = None,
    ) -> SafetyMonitor:
        abstraction = fit_abstraction(corpus, d)
        states = abstraction.transform(corpus.q_values)
        if train_on == "prefixes":
            rows = prefix_rows(states, corpus.offsets, abstraction.n_states, features)
            keep = np.arange(rows.matrix.shape[0])
            if prefixes_per_episode is not None:
                keep = _sample_per_group(
                    corpus.step_episode[rows.row_step], prefixes_per_episode, seed
                )
            matrix = rows.matrix[keep]
            labels = corpus.unsafe[corpus.step_episode[rows.row_step[keep]]]
        else:
            matrix = episode_matrix(states, corpus.offsets, abstraction.n_states, features)
            labels = corpus.unsafe
        forest = _fit_forest(matrix, labels, n_trees, seed)
        meta = corpus.metadata[0]
        info = MonitorInfo(
            case=corpus.case,
            n_actions=corpus.n_actions,
            action_names=list(meta.action_names),
            d=float(d),
            features=features,
            n_trees=n_trees,
            seed=seed,
            agent_sha256=meta.agent_sha256,
            corpus_fingerprint=corpus.fingerprint(),
            train_episodes=corpus.n_episodes,
            train_unsafe=int(corpus.unsafe.sum()),
            train_on=train_on,
        )
        return cls(abstraction, TreeEnsemble.from_sklearn(forest), info)

    # -- scoring --------------------------------------------------------------------------
    def episode_probability(self, corpus: Corpus) -> np.ndarray:
        """P(unsafe) of each whole episode."""
        states = self.abstraction.transform(corpus.q_values)
        matrix = episode_matrix(
            states, corpus.offsets, self.abstraction.n_states, self.info.features
        )
        return self.ensemble.tree_probabilities(matrix).mean(axis=1)

    def risk_curves(self, corpus: Corpus, lag: bool = False) -> RiskCurves:
        check_corpus_fits(corpus, self.info.case, self.info.n_actions)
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
        episode_index = corpus.step_episode
        t = np.arange(corpus.n_steps) - corpus.offsets[:-1][episode_index]
        unseen_step = (states == UNSEEN).astype(np.int64)
        unseen = _cumsum_within(unseen_step, corpus.offsets)
        if lag:
            unseen = np.where(t == 0, 0, np.concatenate([[0], unseen[:-1]]))
        return RiskCurves(episode_index, t, p, sigma, p - half, p + half, unseen)

    def _prefix_probabilities(
        self, states: np.ndarray, offsets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(distinct prefixes + 1, trees) unsafe probability per tree, the last row the empty
        prefix's, and each step's row. Presence prefixes go through the incremental walk
        (incremental.py, exact); frequency rows through sklearn's own `apply`."""
        n_states = self.abstraction.n_states
        flat = FlatForest.of(self.ensemble) if self.info.features == PRESENCE else None
        if flat is not None:
            change_steps, row_of_step, _ = prefix_changes(states, offsets, n_states, PRESENCE)
            episode = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))[change_steps]
            rank = np.arange(len(change_steps)) - np.searchsorted(episode, episode)
            table = presence_tree_probabilities(flat, states[change_steps], episode, rank)
            return table, row_of_step
        rows = prefix_rows(states, offsets, n_states, self.info.features)
        per_tree = self.ensemble.tree_probabilities(rows.matrix)
        empty = self.ensemble.tree_probabilities(np.zeros((1, n_states)))
        return np.vstack([per_tree, empty]), rows.row_of_step  # row -1: the empty prefix

    # -- online ---------------------------------------------------------------------------
    def online(self, threshold: float | None = None, alarm_on_unseen: bool = False):
        """The step-by-step monitor; threshold=None uses the monitor's own rule."""
        from .online import OnlineMonitor

        return OnlineMonitor(self, threshold, alarm_on_unseen)

    # -- files ----------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        arrays = {"vocabulary": self.abstraction.vocabulary, **self.ensemble.to_arrays()}
        header = {
            "format": MONITOR_FORMAT,
            "info": asdict(self.info),
            "n_features": self.abstraction.n_states,
        }
        write_monitor(path, header, arrays)

    @classmethod
    def load(cls, path: str | Path) -> SafetyMonitor:
        """A SMARLA monitor file; `load_monitor` opens any kind."""
        monitor = load_monitor(path)
        if not isinstance(monitor, cls):
            raise MonitorError(f"{path}: a {monitor.info.model} monitor, not a SMARLA one")
        return monitor

    @classmethod
    def from_file(cls, header: dict, arrays: dict) -> SafetyMonitor:
        info = MonitorInfo(**header["info"])
        abstraction = QIrrelevanceAbstraction(info.d, arrays["vocabulary"])
        if abstraction.n_actions != info.n_actions or abstraction.n_states != header["n_features"]:
            raise ValueError("the vocabulary does not match the header's actions and states")
        ensemble = TreeEnsemble.from_arrays(arrays, info.n_trees, header["n_features"])
        return cls(abstraction, ensemble, info)


def load_monitor(path: str | Path):
    """A monitor file of any kind: SafetyMonitor (SMARLA) or BoostedMonitor (hybrid/step);
    `path` may be a URL."""
    path = Path(local_copy(path))
    header, arrays = read_monitor_file(path)
    try:
        model = header["info"].get("model", "smarla")
        if model == "smarla":
            monitor = SafetyMonitor.from_file(header, arrays)
        elif model in ("hybrid", "step"):
            from .hybrid import BoostedMonitor

            monitor = BoostedMonitor.from_file(header, arrays)
        else:
            raise MonitorError(f"{path}: unknown monitor model {model!r}")
        monitor.rule  # noqa: B018 - validates the alarm rule now, not at its first use
        return monitor
    except MonitorError:
        raise
    except LayoutError as exc:
        raise MonitorError(f"{path}: {exc} ({version_note(header)})") from None
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise MonitorError(f"{path}: malformed monitor file ({exc})") from None


def _sample_per_group(groups: np.ndarray, k: int, seed: int) -> np.ndarray:
    """Indices of at most k members of each group (groups sorted), drawn uniformly."""
    rng = np.random.default_rng(seed)
    keys = rng.random(len(groups))
    order = np.lexsort((keys, groups))  # random order within each group
    starts = np.searchsorted(groups[order], groups[order], side="left")
    rank = np.arange(len(groups)) - starts
    return np.sort(order[rank < k])


def _cumsum_within(values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Running sum restarted at every episode start."""
    total = np.cumsum(values)
    before = np.concatenate([[0], total])[offsets[:-1]]
    return total - np.repeat(before, np.diff(offsets))


__all__ = [
    "CRITERIA",
    "FREQUENCY",
    "PRESENCE",
    "MonitorInfo",
    "RiskCurves",
    "SafetyMonitor",
    "load_monitor",
]
