"""Are two recordings the same episodes? Compares what the monitor reads, episode by episode.

    python tools/same_episodes.py OLD NEW [--q-rtol R] [--rtol R]   (folders or .mcap files)

For a corpus re-recorded in a newer format (sample_logs/) or by another build: matches the
episodes by id and prints their count, then what differs. Exact: the ids, lengths, safety
labels, terminations, seeds and starts, and the greedy actions (each episode where one differs,
with how many steps and the first). Over the episodes whose actions all agree: the states,
rewards, returns and final states, and the Q-values, each equal bit for bit or its largest
difference relative to its row's largest magnitude (a step's largest |Q|), in epsilons of the
type that computed it. Another CPU or build rounds differently: the Q-values come from a
float32 network, whose layers sum in another order (--q-rtol, default 1e-5, some 80 float32
epsilons: a float32 dot product of n terms may err by about n epsilons, and the shipped agents'
hidden layers are 256 wide); the env computes in float64 (--rtol, default 1e-12). Exit 0 when
the two are the same episodes in that sense, 1 otherwise. Reads the logs without the corpus
cache; scenes and Foxglove channels, which the monitor never reads, are not compared.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from smarla_logs.corpus import Corpus, load_corpus

EPISODE_COLUMNS = ("seed", "unsafe", "termination", "reset")  # compared exactly


def steps_of(corpus: Corpus, episodes: list[int]) -> np.ndarray:
    """The step rows of the given episodes (indices into the corpus), in that order."""
    ranges = [np.arange(corpus.offsets[i], corpus.offsets[i + 1]) for i in episodes]
    return np.concatenate(ranges) if ranges else np.zeros(0, dtype=int)


def largest_difference(old: np.ndarray, new: np.ndarray) -> float:
    """The largest |new - old| of a row relative to that row's largest |value| (a step's
    Q-values, say: their scale is the step's largest |Q|)."""
    if old.size == 0:
        return 0.0
    scale = np.maximum(np.abs(old).max(axis=1, keepdims=True), np.finfo(np.float64).tiny)
    return float(np.max(np.abs(new - old) / scale))


def compare(old: Corpus, new: Corpus, q_rtol: float, rtol: float) -> tuple[list[str], bool]:
    """Report lines, and whether the two are the same episodes."""
    lines = [f"episodes: old {old.n_episodes}, new {new.n_episodes}"]
    old_index = {int(e): i for i, e in enumerate(old.episode_id)}
    new_index = {int(e): i for i, e in enumerate(new.episode_id)}
    same = old_index.keys() == new_index.keys()
    if not same:
        for side, ids in (("old", old_index.keys() - new_index.keys()),
                          ("new", new_index.keys() - old_index.keys())):  # fmt: skip
            lines.append(f"ids only in {side}: {len(ids)} {sorted(ids)[:10]}")
    shared = sorted(old_index.keys() & new_index.keys())
    o = np.array([old_index[e] for e in shared], dtype=int)
    n = np.array([new_index[e] for e in shared], dtype=int)

    for name, a, b in [("length", old.lengths, new.lengths)] + [
        (column, getattr(old, column), getattr(new, column)) for column in EPISODE_COLUMNS
    ]:
        differs = [e for e, x, y in zip(shared, a[o], b[n], strict=True) if x != y]
        lines.append(f"{name} differs: {len(differs)} episodes {differs[:10]}")
        same &= not differs
    lines.append(f"unsafe: old {int(old.unsafe.sum())}, new {int(new.unsafe.sum())}")

    agreeing = []  # (old index, new index) of the episodes whose actions all agree
    for episode, i, j in zip(shared, o, n, strict=True):
        a, b = old.actions[old.episode_slice(i)], new.actions[new.episode_slice(j)]
        if len(a) == len(b) and np.array_equal(a, b):
            agreeing.append((i, j))
            continue
        same = False
        k = min(len(a), len(b))
        flips = np.flatnonzero(a[:k] != b[:k])
        first = int(flips[0]) if len(flips) else k
        lines.append(
            f"actions differ in episode {episode}: {len(flips)} of {k} steps, the first at "
            f"t={first}" + ("" if len(a) == len(b) else f" (lengths {len(a)}, {len(b)})")
        )
    lines.append(f"actions agree in {len(agreeing)} of {len(shared)} episodes")

    old_eps, new_eps = [i for i, _ in agreeing], [j for _, j in agreeing]
    old_steps, new_steps = steps_of(old, old_eps), steps_of(new, new_eps)
    step_episode = np.repeat([int(old.episode_id[i]) for i in old_eps], old.lengths[old_eps])
    episode_ids = np.array([int(old.episode_id[i]) for i in old_eps], dtype=np.int64)
    for name, a, b, episode_of, tolerance, unit in (
        ("states", old.states[old_steps], new.states[new_steps], step_episode, rtol, "float64"),
        ("rewards", old.rewards[old_steps], new.rewards[new_steps], step_episode, rtol, "float64"),
        ("episode_return", old.episode_return[old_eps], new.episode_return[new_eps],
         episode_ids, rtol, "float64"),
        ("final_state", old.final_state[old_eps], new.final_state[new_eps],
         episode_ids, rtol, "float64"),
        ("q_values", old.q_values[old_steps], new.q_values[new_steps],
         step_episode, q_rtol, "float32"),
    ):  # fmt: skip
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        if len(a) == 0:  # no episode in both whose actions agree
            lines.append(f"{name}: nothing to compare")
            continue
        if np.array_equal(a, b):
            lines.append(f"{name}: equal, bit for bit")
            continue
        a, b = a.reshape(len(a), -1), b.reshape(len(b), -1)
        changed = np.any(a != b, axis=1)
        relative = largest_difference(a, b)
        episodes = np.unique(episode_of[changed])
        eps = float(np.finfo(unit).eps)
        lines.append(
            f"{name}: differ in {int(changed.sum())} of {len(a)} rows ({len(episodes)} episodes "
            f"{episodes[:10].tolist()}), at most {relative:.3g} of the row's largest magnitude "
            f"({relative / eps:.1f} {unit} epsilons; tolerance {tolerance:g})"
        )
        same &= relative <= tolerance
    return lines, same


def formats(corpus: Corpus) -> str:
    return ", ".join(sorted({m.format_version for m in corpus.metadata}))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", help="a log file or a folder of them")
    parser.add_argument("new", help="a log file or a folder of them")
    parser.add_argument(
        "--q-rtol",
        type=float,
        default=1e-5,
        help="Q-values within this share of the step's largest |Q| count as equal (1e-5)",
    )
    parser.add_argument(
        "--rtol",
        type=float,
        default=1e-12,
        help="states, rewards and returns within this share of their row's largest magnitude "
        "count as equal (1e-12)",
    )
    args = parser.parse_args(argv)
    old = load_corpus([args.old], use_cache=False)
    new = load_corpus([args.new], use_cache=False)
    print(f"{args.old} (format {formats(old)}) vs {args.new} (format {formats(new)})")
    lines, same = compare(old, new, args.q_rtol, args.rtol)
    print("\n".join("  " + line for line in lines))
    print("  the same episodes" if same else "  NOT the same episodes (above: what differs)")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
