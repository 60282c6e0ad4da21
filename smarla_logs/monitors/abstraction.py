"""Q*-irrelevance abstraction: a step's abstract state is the tuple over actions of ceil(Q/d).

The vocabulary is the set of abstract states seen in training. Rows are matched to it by a
single sort over packed row bytes (no Python loop over steps); unseen rows map to -1.
"""

from __future__ import annotations

import weakref

import numpy as np

from ..base.errors import SettingsError
from ..corpus import Corpus, episodes_of_steps
from ..io.backends import current

UNSEEN = -1


def unseen_so_far(states: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Per step, how many of its episode's abstract states up to it are UNSEEN (episodes at
    `offsets`)."""
    total = np.cumsum(states == UNSEEN, dtype=np.int64)
    before = np.concatenate([[0], total])[offsets[:-1]]
    return total - np.repeat(before, np.diff(offsets))


def first_visits(states: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Per step, whether it is its episode's first visit to its abstract state (never for
    UNSEEN). A subset of whole episodes keeps its steps' flags."""
    n_steps = len(states)
    first = np.zeros(n_steps, dtype=bool)
    at = np.flatnonzero(states != UNSEEN)
    if len(at):
        episode = episodes_of_steps(offsets)
        # One integer per (episode, state) pair, so one 1-D sort (a unique over rows sorts
        # them as byte strings, several times slower; the same pairs).
        width = int(states[at].max()) + 1
        _, found = np.unique(episode[at].astype(np.int64) * width + states[at], return_index=True)
        first[at[found]] = True
    return first


def abstract_keys(q_values: np.ndarray, d: float) -> np.ndarray:
    """(steps, actions) int64 keys ceil(Q/d)."""
    _check_positive_level(d)
    scaled = np.ceil(np.asarray(q_values, dtype=np.float64) / d)
    if scaled.size:
        _check_key_range(np.abs(scaled).max(), d)
    return scaled.astype(np.int64)


def _check_positive_level(d: float) -> None:
    if not (np.isfinite(d) and d > 0):
        raise SettingsError(f"abstraction level d must be a finite number > 0, got {d}")


def _check_key_range(largest: float, d: float) -> None:
    """Past 2**62 the cast to int64 wraps or saturates and distinct states collapse into one
    (`largest`: the largest |ceil(Q/d)|; NaN fails too)."""
    if not largest < 2**62:
        raise SettingsError(
            f"abstraction level d={d:g} is too fine for these Q-values (Q/d overflows the "
            "64-bit abstract-state keys); choose a larger d"
        )


def check_vocabulary_order(vocabulary: np.ndarray) -> None:
    """A file's vocabulary as a fit writes it: sorted and distinct rows. Feature i is the
    presence of state i, so a permuted vocabulary reads every state as another (a forest's
    alarms went from 25 to 0) while each row still looks valid."""
    if np.ndim(vocabulary) != 2 or not np.issubdtype(np.asarray(vocabulary).dtype, np.integer):
        raise ValueError("the vocabulary must be a 2-D integer array (states, actions)")
    keys = _row_bytes(np.asarray(vocabulary))
    if len(keys) > 1 and not np.array_equal(np.unique(keys), keys):
        raise ValueError("the vocabulary is not sorted and distinct (states would be misread)")


def _row_bytes(keys: np.ndarray) -> np.ndarray:
    keys = np.ascontiguousarray(keys, dtype=np.int64)
    return keys.view(np.dtype((np.void, keys.dtype.itemsize * keys.shape[1]))).ravel()


class QIrrelevanceAbstraction:
    def __init__(self, d: float, vocabulary: np.ndarray):
        self.d = float(d)
        if not (np.isfinite(self.d) and self.d > 0):
            raise ValueError(f"abstraction level d must be a positive number, got {d!r}")
        if np.ndim(vocabulary) != 2 or not np.issubdtype(np.asarray(vocabulary).dtype, np.integer):
            raise ValueError("the vocabulary must be a 2-D integer array (states, actions)")
        self.vocabulary = np.asarray(vocabulary, dtype=np.int64)  # (states, actions), sorted
        self._sorted_bytes = _row_bytes(self.vocabulary)
        self._index: dict | None = None  # state_of's lookup, built at its first call

    @classmethod
    def fit(cls, q_values: np.ndarray, d: float) -> QIrrelevanceAbstraction:
        return cls(d, unique_keys(q_values, d))

    @classmethod
    def of_corpus(cls, corpus: Corpus, d: float) -> QIrrelevanceAbstraction:
        """The vocabulary of the corpus; on the Ray backend, a distributed unique over its files
        (local processes would spend longer starting than the unique takes)."""
        backend = current()
        if backend.name != "ray" or len(corpus.files) < 2:
            return cls.fit(corpus.q_values, d)
        step_file = corpus.file_index[corpus.step_episode]
        parts = [corpus.q_values[step_file == i] for i in np.unique(step_file)]
        return cls.fit_parts(parts, d, backend)

    @classmethod
    def of_corpus_with_states(cls, corpus: Corpus, d: float):
        """(`of_corpus`, its transform of the corpus's own Q-values): the keys computed and
        sorted once, each step's state the index its key sorts to."""
        if current().name == "ray" and len(corpus.files) >= 2:
            abstraction = cls.of_corpus(corpus, d)
            return abstraction, abstraction.transform(corpus.q_values)
        keys = abstract_keys(corpus.q_values, d)
        _, first, inverse = np.unique(_row_bytes(keys), return_index=True, return_inverse=True)
        return cls(d, keys[first]), inverse.astype(np.int64).reshape(-1)

    @classmethod
    def fit_parts(cls, parts: list[np.ndarray], d: float, backend) -> QIrrelevanceAbstraction:
        """The same vocabulary as fit() on the parts' rows together: each part's unique keys
        on the backend (one task per part, e.g. per log file), then the unique of those."""
        uniques = backend.map(_unique_keys_task, [(part, d) for part in parts])
        return cls(d, unique_keys_of(np.concatenate(uniques)))

    @property
    def n_states(self) -> int:
        return len(self.vocabulary)

    @property
    def n_actions(self) -> int:
        return self.vocabulary.shape[1]

    def transform(self, q_values: np.ndarray) -> np.ndarray:
        """Vocabulary index of every step, UNSEEN (-1) where the abstract state is new."""
        rows = _row_bytes(abstract_keys(q_values, self.d))
        position = np.searchsorted(self._sorted_bytes, rows)
        position = np.minimum(position, max(self.n_states - 1, 0))
        found = self._sorted_bytes[position] == rows if self.n_states else np.zeros(len(rows), bool)
        return np.where(found, position, UNSEEN).astype(np.int64)

    def state_of(self, q_values: np.ndarray) -> int:
        """One step's index (the online path: a dict lookup, no array search)."""
        key = tuple(
            np.ceil(np.asarray(q_values, dtype=np.float64) / self.d).astype(np.int64).tolist()
        )
        if self._index is None:  # a fit's many abstractions never step online
            self._index = {tuple(row): i for i, row in enumerate(self.vocabulary.tolist())}
        return self._index.get(key, UNSEEN)


def unique_keys(q_values: np.ndarray, d: float) -> np.ndarray:
    """The distinct abstract states of these steps, sorted by row bytes (the order transform
    searches in)."""
    return unique_keys_of(abstract_keys(q_values, d))


def unique_keys_of(keys: np.ndarray) -> np.ndarray:
    _, first = np.unique(_row_bytes(keys), return_index=True)
    return keys[first]


def _unique_keys_task(part: tuple[np.ndarray, float]) -> np.ndarray:
    return unique_keys(*part)


def count_states(q_values: np.ndarray, d: float) -> int:
    """How many abstract states these steps visit at level d (the keys of `abstract_keys`,
    counted as one integer per row: _StateCounts)."""
    return _StateCounts(q_values, every=0).count(d)


def level_for_state_count(q_values: np.ndarray, target: int, iterations: int = 40) -> float:
    """The d whose vocabulary on these Q-values has about `target` abstract states (bisection on
    log d; the count falls as d grows)."""
    return _remembered(q_values, ("level", target, iterations), _bisect_level)


def _bisect_level(q_values: np.ndarray, target: int, iterations: int) -> float:
    spread = float(np.ptp(q_values)) or 1.0
    low, high = np.log(spread * 1e-7), np.log(spread * 10)
    counts = _StateCounts(q_values)
    for _ in range(iterations):
        middle = (low + high) / 2
        if counts.more_than(float(np.exp(middle)), target):
            low = middle
        else:
            high = middle
    return float(np.exp(high))


class _StateCounts:
    """The abstract states of some Q-values counted at any level, for a bisection's 40 levels:
    the keys of `abstract_keys`, from the Q-values stored column by column (contiguous columns
    divide, round and reduce several times faster than the strided columns of the steps'
    rows), each row packed into one integer by mixed radix (Horner's rule, column by column;
    numpy's integer matmul is several times slower) where the keys' ranges allow, and the
    distinct integers counted by a sort. More than `target` states among every eighth step
    settles "more" in an eighth of the work (a subset has at most all the steps' states),
    where the bisection spends half its steps."""

    def __init__(self, q_values: np.ndarray, *, every: int = 8):
        q = np.asarray(q_values, dtype=np.float64)
        self.columns = np.ascontiguousarray(q.T)
        self.sample = None
        if every and len(q) >= every * 8192:
            self.sample = _StateCounts(q[::every], every=0)
        # Buffers every count reuses: a fresh array of every step per operation (a temporary
        # of each division, cast and product) cost several times the arithmetic on it.
        self._scaled = np.empty(len(q))
        self._keys = np.empty(self.columns.shape, dtype=np.int64)
        self._packed = np.empty(len(q), dtype=np.int64)

    def more_than(self, d: float, target: int) -> bool:
        if self.sample is not None and self.sample.count(d) > target:
            return True
        return self.count(d) > target

    def count(self, d: float) -> int:
        """count_states at d (the same SettingsErrors as abstract_keys)."""
        _check_positive_level(d)
        if not self.columns.shape[1]:
            return 0
        low, spans = [], []
        scaled = self._scaled
        for column, keys in zip(self.columns, self._keys, strict=True):
            np.divide(column, d, out=scaled)
            np.ceil(scaled, out=scaled)
            smallest, largest = scaled.min(), scaled.max()
            _check_key_range(max(abs(smallest), abs(largest)), d)
            np.copyto(keys, scaled, casting="unsafe")  # integral already: astype's integers
            low.append(int(smallest))
            spans.append(int(largest) - int(smallest) + 1)
        if float(np.prod(np.array(spans, dtype=np.float64))) >= 2**62:
            return len(np.unique(_row_bytes(self._keys.T)))
        packed = self._packed
        np.subtract(self._keys[0], low[0], out=packed)
        for column, start, span in zip(self._keys[1:], low[1:], spans[1:], strict=True):
            packed *= span
            packed += column
            packed -= start
        packed.sort()
        return int(np.count_nonzero(packed[1:] != packed[:-1])) + 1


# The calibrated level search's range, by vocabulary size (evaluation/warning_level_search.py).
MIN_STATES, MAX_STATES, COARSE_POINTS = 100, 100_000, 7


def distinct_rows(q_values: np.ndarray) -> int:
    """How many distinct Q-vectors: rows sorted column by column (a lexsort, a few times
    faster than a unique over rows), then counted where a row differs from the one before;
    the count np.unique(q_values, axis=0) gives (rows compare by value: -0.0 equals 0.0)."""
    return _remembered(q_values, ("distinct",), _count_distinct_rows)


def _count_distinct_rows(q_values: np.ndarray) -> int:
    q = np.asarray(q_values)
    if len(q) == 0:
        return 0
    ordered = q[np.lexsort(q.T[::-1])]
    return 1 + int(np.count_nonzero((ordered[1:] != ordered[:-1]).any(axis=1)))


# The last Q-values asked about, and what was computed from them: a default fit asks for the
# same corpus's distinct rows and provisional level twice (the design's level, then the
# search's middle one), each a sort or a bisection of every step. Results only, not buffers;
# held by a weak reference, so nothing outlives the corpus. Corpora are never changed in place.
_last_q_values: tuple[weakref.ref, dict] | None = None


def _remembered(q_values, key: tuple, compute):
    """compute(q_values, *key[1:]), once per array (the last one asked about)."""
    global _last_q_values
    if not isinstance(q_values, np.ndarray):
        return compute(q_values, *key[1:])
    held = _last_q_values
    if held is None or held[0]() is not q_values:
        held = _last_q_values = (weakref.ref(q_values), {})
    if key not in held[1]:
        held[1][key] = compute(q_values, *key[1:])
    return held[1][key]


def coarse_state_counts(distinct: int) -> list[int]:
    """The search's first vocabulary sizes: geometric from MIN_STATES to MAX_STATES, capped
    by the number of distinct Q-vectors (`distinct`)."""
    top = min(MAX_STATES, max(2, distinct))
    sizes = np.geomspace(min(MIN_STATES, top), top, COARSE_POINTS).astype(int)
    return [int(n) for n in np.unique(sizes)]


def middle_state_count(distinct: int) -> int:
    """The middle of the coarse sizes: the level a design is judged at before any search."""
    counts = coarse_state_counts(distinct)
    return counts[len(counts) // 2]


def provisional_state_count(corpus) -> int:
    """The vocabulary size of the provisional level (the level search's key for it)."""
    return middle_state_count(distinct_rows(corpus.q_values))


def provisional_level(corpus) -> float:
    """The level the design with abstract states is judged at when none is given: the middle
    of the level search's range, so a search that follows starts from this fit."""
    return level_for_state_count(corpus.q_values, provisional_state_count(corpus))
