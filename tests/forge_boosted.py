"""Forged boosted (hybrid and step) monitor files, every one with its checksum recomputed,
loaded one after another in this process, as forge_monitors.py does for forests; run by
tests/test_reliability.py in a subprocess with a timeout and RuntimeWarnings as errors, so a
crash, a hang or a warning fails the test. Prints one JSON line per case: its name, its group
and what happened (a file that loads is replayed on the log given, and must replay).

python tests/forge_boosted.py HYBRID.npz COMBINED.npz LOG.mcap FOLDER
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
from forge_monitors import arrays_of, peak_memory_mib, rewrite

from smarla_logs.base.errors import MonitorError
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors import load_monitor

TREES = ("boost_feature", "boost_threshold", "boost_left", "boost_right", "boost_value")
NEW_DTYPES = ("float64", "int64", "int32", "float32", "bool", "complex128", "<U8")


def rule_edit(field: str, value):
    def edit(header, arrays):
        if value is _REMOVE:
            header["info"]["alarm_rule"].pop(field)
        else:
            header["info"]["alarm_rule"][field] = value
        return header, arrays

    return edit


def info_edit(field: str, value):
    def edit(header, arrays):
        if value is _REMOVE:
            header["info"].pop(field)
        else:
            header["info"][field] = value
        return header, arrays

    return edit


def header_edit(field: str, value):
    def edit(header, arrays):
        if value is _REMOVE:
            header.pop(field)
        else:
            header[field] = value
        return header, arrays

    return edit


def array_edit(name: str, change):
    def edit(header, arrays):
        arrays[name] = change(arrays[name])
        return header, arrays

    return edit


def tree_edit(change):
    """`change(parts, t)` on copies of the node arrays (by short name), t a tree whose root
    splits and whose children split too (depth >= 2)."""

    def edit(header, arrays):
        parts = {name.removeprefix("boost_"): arrays[name].copy() for name in TREES}
        left = parts["left"]
        deep = [t for t in range(len(left)) if left[t, 0] and (left[t, left[t, 0]] != left[t, 0])]
        change(parts, deep[0])
        for name, part in parts.items():
            arrays[f"boost_{name}"] = part
        return header, arrays

    return edit


class _Remove:
    def __repr__(self) -> str:
        return "removed"


_REMOVE = _Remove()


def _inner(parts, t) -> np.ndarray:
    return np.flatnonzero(parts["left"][t] != np.arange(parts["left"].shape[1]))


def _padding_node(parts) -> tuple[int, int]:
    """(tree, node) of a node no walk from its tree's root reaches (trees padded to one
    node count)."""
    left, right = parts["left"], parts["right"]
    for t in range(len(left)):
        reached, frontier = {0}, [0]
        while frontier:
            node = frontier.pop()
            if left[t, node] != node:
                frontier += [int(left[t, node]), int(right[t, node])]
                reached |= {int(left[t, node]), int(right[t, node])}
        unreached = sorted(set(range(left.shape[1])) - reached)
        if unreached:
            return t, unreached[0]
    raise AssertionError("every tree fills the padded shape: no padding to forge in")


def _reached_leaf_below(parts, t, node) -> int:
    """A leaf under `node`'s left child, not a child of `node` itself."""
    left, right = parts["left"][t], parts["right"][t]
    child = left[node]
    while left[child] != child:
        child = left[child]
    assert child not in (left[node], right[node])
    return int(child)


def issue_escapes():
    """The forgeries issue 34 found accepted or crashing, by the words it used."""

    def float_with_nan(name):
        def change(array):
            array = array.astype(np.float64)
            array[0, 0] = np.nan
            return array

        return array_edit(name, change)

    def self_root(parts, t):
        parts["left"][t, 0] = 0

    def leaf_root(parts, t):
        parts["left"][t, 0] = parts["right"][t, 0] = 0

    return {
        "alarm_rule.statistic 'bogus'": rule_edit("statistic", "bogus"),
        "a float feature index array holding NaN": float_with_nan("boost_feature"),
        "a float left-child array holding NaN": float_with_nan("boost_left"),
        "a root node whose left child is itself": tree_edit(self_root),
        "a root node pointing to itself on both sides (its tree's other nodes kept)": tree_edit(
            leaf_root
        ),
        "alarm_rule.kind 'bogus'": rule_edit("kind", "bogus"),
        "state_risk_known stored as floats": array_edit(
            "state_risk_known", lambda a: a.astype(np.float64)
        ),
        "the model label 'step' on hybrid arrays": info_edit("model", "step"),
        "alarm threshold None (never alarms) with enough calibration episodes for a finite one":
            rule_edit("threshold", None),
        "alarm threshold 2.0 on a probability": rule_edit("threshold", 2.0),
    }  # fmt: skip


def structure_cases():
    """Indices out of range, self-loops, cycles, shared nodes, depth and size."""

    def set_node(field, value, node="inner"):
        def change(parts, t):
            if node == "leaf":
                where = _reached_leaf_below(parts, t, 0)
            else:
                where = 0 if node == "root" else _inner(parts, t)[-1]
            parts[field][t, where] = value(parts, t, where)

        return tree_edit(change)

    def n_nodes(parts, t, _):
        return parts["left"].shape[1]

    def two_parents(parts, t):
        parts["right"][t, 0] = _reached_leaf_below(parts, t, 0)

    def same_child(parts, t):
        parts["right"][t, 0] = parts["left"][t, 0]

    def back_to_parent(parts, t):
        child = parts["left"][t, 0]
        parts["left"][t, child] = 0

    def unreached_value(parts, _):
        t, node = _padding_node(parts)
        parts["value"][t, node] = 0.25  # a leaf (it points to itself) no walk reaches

    def value_on_inner(parts, t):
        parts["value"][t, 0] = 0.5

    def split_on_leaf(parts, t):
        leaf = _reached_leaf_below(parts, t, 0)
        parts["feature"][t, leaf] = 1

    def overflow(parts, t):
        leaves = parts["left"] == np.arange(parts["left"].shape[1])
        parts["value"][leaves & (parts["value"] != 0)] = 1e308  # 10 trees: 1e309 = inf

    cases = {
        "a feature index past the features": set_node("feature", lambda p, t, i: 10**6),
        "a negative feature index": set_node("feature", lambda p, t, i: -1),
        "a feature index of 2^62": set_node("feature", lambda p, t, i: 2**62),
        "a left child past the nodes": set_node("left", n_nodes),
        "a negative right child": set_node("right", lambda p, t, i: -1),
        "a right child of 2^62": set_node("right", lambda p, t, i: 2**62),
        "an inner node whose right child is itself": set_node("right", lambda p, t, i: i),
        "a child pointing back to the root (a cycle)": set_node("right", lambda p, t, i: 0),
        "a child pointing back to its parent (a cycle)": tree_edit(back_to_parent),
        "a node with two parents": tree_edit(two_parents),
        "both children of the root one node": tree_edit(same_child),
        "a node no walk reaches holding a value": tree_edit(unreached_value),
        "a value on an inner node": tree_edit(value_on_inner),
        "a split feature on a leaf": tree_edit(split_on_leaf),
        "an infinite split threshold": set_node("threshold", lambda p, t, i: np.inf),
        "a NaN split threshold": set_node("threshold", lambda p, t, i: np.nan),
        "leaf values whose sum overflows": tree_edit(overflow),
        "the vocabulary's rows reversed (states would be misread)": array_edit(
            "vocabulary", lambda a: a[::-1].copy()
        ),
        "a vocabulary row repeated": array_edit(
            "vocabulary", lambda a: np.concatenate([a[:1], a[:-1]])
        ),
        "a state risk rate of 1.5": array_edit(
            "state_risk_rate", lambda a: np.where(np.arange(len(a)) == 0, 1.5, a)
        ),
        "201 trees (the fit grows at most 200)": lambda h, a: (
            h,
            a | {n: np.concatenate([a[n]] * 201)[:201] for n in TREES},
        ),
    }
    for label, value in (("a NaN", np.nan), ("an infinite", np.inf)):
        cases[f"{label} leaf value"] = set_node("value", lambda p, t, i, v=value: v, "leaf")
        cases[f"{label} baseline"] = array_edit(
            "boost_scalars", lambda a, v=value: np.array([v, a[1]])
        )
    for label, depth in (("one more", 1), ("one less", -1), ("2.5 more", 2.5), ("NaN", None)):
        cases[f"the stated depth {label}"] = array_edit(
            "boost_scalars",
            lambda a, d=depth: np.array([a[0], np.nan if d is None else a[1] + d]),
        )
    return cases


CHAIN_NODES = 61  # the most nodes a tree of 31 leaves has (max_leaf_nodes, the default)


def chain_within_the_node_bound(header, arrays):
    """Every tree padded to CHAIN_NODES nodes and tree 0 rebuilt as a caterpillar of them
    all, 30 levels deep: within the node bound, deeper than the prefixes' max_depth (5)."""
    n_trees, n_nodes = arrays["boost_left"].shape
    own = np.broadcast_to(np.arange(CHAIN_NODES), (n_trees, CHAIN_NODES))
    parts = {}
    for name in TREES:
        padded = own.copy() if name in ("boost_left", "boost_right") else np.zeros(own.shape)
        padded = padded.astype(arrays[name].dtype)
        padded[:, :n_nodes] = arrays[name]
        parts[name] = padded
    left, right, inner = _caterpillar(np.arange(CHAIN_NODES), CHAIN_NODES)
    parts["boost_left"][0], parts["boost_right"][0] = left, right
    parts["boost_feature"][0] = 0
    parts["boost_threshold"][0] = np.where(inner, 0.5, 0.0)
    parts["boost_value"][0] = np.where(inner, 0.0, 0.1)
    arrays = arrays | parts
    arrays["boost_scalars"] = np.array([arrays["boost_scalars"][0], inner.sum()], np.float64)
    return header, arrays


def _caterpillar(index: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left, right, inner) of nodes `index` of a chain of n nodes (n odd): inner node 2k
    splits into leaf 2k+1 and node 2k+2, the last node a leaf; leaves point to themselves.
    Its depth is (n - 1) / 2."""
    inner = (index % 2 == 0) & (index < n - 1)
    return np.where(inner, index + 1, index), np.where(inner, index + 2, index), inner


def dtype_cases(arrays: dict[str, np.ndarray]):
    """Every array: each other dtype, NaN-filled, another shape, removed; one array added."""
    cases = {}
    for name, array in arrays.items():
        for dtype in NEW_DTYPES:
            if np.dtype(dtype) != array.dtype:
                cases[f"{name} as {dtype}"] = array_edit(name, lambda a, d=dtype: a.astype(d))
        cases[f"{name} NaN-filled"] = array_edit(name, lambda a: np.full(a.shape, np.nan))
        if array.ndim != 1:
            cases[f"{name} flattened"] = array_edit(name, np.ravel)
        cases[f"{name} with an extra axis"] = array_edit(name, lambda a: a[..., None])
        cases[f"{name} empty"] = array_edit(name, lambda a: a.reshape(-1)[:0])
        cases[f"{name} removed"] = lambda h, a, n=name: (h, {k: v for k, v in a.items() if k != n})
    cases["an array the design does not hold added"] = lambda h, a: (
        h,
        a | {"combined_model_maxima": np.array([0.1, 0.2])},
    )
    return cases


def header_cases(header: dict, arrays: dict[str, np.ndarray], combined: bool):
    rule = header["info"]["alarm_rule"]
    episodes = rule["calibration_episodes"]
    wrong = {
        "kind": ["bogus", None, 1, True],
        "statistic": ["bogus", None, 1, ["probability"], "q_bogus"],
        "threshold": ["0.5", True, [0.5], float("nan"), -0.5, 1.5, float("inf")],
        "false_alarm_rate": [0, 1, -0.1, float("nan"), "0.2", True, None],
        "calibration_episodes": [-1, 1.5, "12", True, None, rule["calibration_safe"] - 1],
        "calibration_safe": [-1, 1.5, "6", True, None, episodes + 1, 0],
        "calibration_recall": [1.5, -0.1, "1", float("nan"), True],
        "calibration_remaining_pct": [101, -1, "x", float("nan")],
    }
    cases = {}
    for field, values in wrong.items():
        for value in values:
            cases[f"alarm_rule.{field} = {value!r}"] = rule_edit(field, value)
    for field in ("kind", "statistic", "threshold", "false_alarm_rate"):
        cases[f"alarm_rule.{field} removed"] = rule_edit(field, _REMOVE)
    cases["alarm_rule with an unknown field"] = rule_edit("bogus", 1)
    for value in (None, [], "fixed"):
        cases[f"alarm_rule = {value!r}"] = info_edit("alarm_rule", value)
    n_trees = header["info"]["trees"]
    info_wrong = {
        "model": ["bogus", None, 1],
        "features": ["bogus", None, "step" if not combined else "hybrid"],
        "train_on": ["bogus", None, "episodes"],
        "n_actions": [0, -1, 1.5, True, "2", 3, 10**9],
        "action_names": [None, "ab", [1, 2], ["a"]],
        "trees": [0, -1, "5", True, n_trees + 1],
        "d": [float("nan"), -1.0, "x", None, float("inf")] + ([0.5] if combined else [0.0]),
        "feature_importance": [None, [], {"q_0": "x"}, {"q_0": 2.0}],
        "holdout_report": [None, [], "x"],
    }
    for field, values in info_wrong.items():
        for value in values:
            cases[f"info.{field} = {value!r}"] = info_edit(field, value)
    cases["info with an unknown field"] = info_edit("bogus", 1)
    for value in (None, [], "x"):
        cases[f"info = {value!r}"] = header_edit("info", value)
    n_features = header["n_features"]
    for value in (n_features + 1, "4", None, True):
        cases[f"n_features = {value!r}"] = header_edit("n_features", value)
    if combined:
        for value in ("bogus", None, 1):
            cases[f"combined_with = {value!r}"] = header_edit("combined_with", value)
        cases["combined_with removed"] = header_edit("combined_with", _REMOVE)
    return cases


def write_chain(path: Path, header: dict, n_nodes: int) -> None:
    """One tree, a caterpillar of `n_nodes` nodes, written in blocks with its checksum (so
    neither the forging nor a loader that read it would need its size in memory twice)."""
    shape = (1, n_nodes)
    block = 1 << 20
    names = {"boost_" + n: d for n, d in (
        ("feature", "<i8"), ("left", "<i8"), ("right", "<i8"), ("scalars", "<f8"),
        ("threshold", "<f8"), ("value", "<f8"))}  # fmt: skip
    n_inner = (n_nodes - 1) // 2

    def blocks(name):
        if name == "boost_scalars":
            yield np.array([0.0, float(n_inner)]).tobytes()
            return
        for start in range(0, n_nodes, block):
            stop = min(start + block, n_nodes)
            left, right, inner = _caterpillar(np.arange(start, stop, dtype=np.int64), n_nodes)
            part = {
                "boost_feature": np.zeros(stop - start, np.int64),
                "boost_left": left,
                "boost_right": right,
                "boost_threshold": np.where(inner, 0.5, 0.0),
                "boost_value": np.where(inner, 0.0, 1e-3),
            }[name]
            yield part.tobytes()

    header = json.loads(json.dumps(header))
    header["info"].update(trees=1, features="step", d=0.0)
    header["n_features"] = len(header["info"]["action_names"]) + 2
    digest = hashlib.sha256(json.dumps(header, sort_keys=True).encode())
    for name in sorted(names):
        digest.update(name.encode())
        digest.update(np.dtype(names[name]).str.encode())
        digest.update(str((2,) if name == "boost_scalars" else shape).encode())
        for data in blocks(name):
            digest.update(data)
    header["checksum"] = digest.hexdigest()
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        with archive.open("header.npy", "w") as stream:
            np.lib.format.write_array(stream, np.array(json.dumps(header)))
        for name, dtype in names.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as stream:
                shape_of = (2,) if name == "boost_scalars" else shape
                np.lib.format.write_array_header_1_0(
                    stream, {"descr": dtype, "fortran_order": False, "shape": shape_of}
                )
                for data in blocks(name):
                    stream.write(data)


def outcome(path: Path, corpus) -> str:
    try:
        monitor = load_monitor(path)
    except MonitorError as exc:
        return "refused: " + str(exc).split(": ", 1)[1]
    curves = monitor.risk_curves(corpus)
    fired = monitor.rule.fires(curves.value(monitor.rule.statistic))
    return f"loaded; replays ({int(fired.sum())} alarming steps)"


def main(hybrid: Path, combined: Path, log: Path, folder: Path) -> None:
    corpus = load_corpus([log], use_cache=False)
    bases = {"hybrid": arrays_of(hybrid), "combined": arrays_of(combined)}
    h_header, h_arrays = bases["hybrid"]
    c_header, c_arrays = bases["combined"]
    groups = {
        "issue": ("hybrid", issue_escapes()),
        "structure": ("hybrid", structure_cases() | {
            "every tree padded to 61 nodes, tree 0 a chain of them 30 levels deep": (
                chain_within_the_node_bound
            )}),
        "dtype and shape": ("hybrid", dtype_cases(h_arrays)),
        "combination arrays": ("combined", {
            k: v for k, v in dtype_cases(c_arrays).items() if k.startswith("combined_")
        }),
        "header": ("hybrid", header_cases(h_header, h_arrays, combined=False)),
        "combined header": ("combined", {
            k: v for k, v in header_cases(c_header, c_arrays, combined=True).items()
            if k.startswith(("combined_with", "info.d", "alarm_rule.statistic"))
        }),
        "control": ("hybrid", {
            "unchanged, rewritten": lambda h, a: (h, a),
            "a consistent forgery: threshold 0.999, in range": rule_edit("threshold", 0.999),
        }),
    }  # fmt: skip
    path = folder / "forged.npz"
    for group, (base, cases) in groups.items():
        header, arrays = bases[base]
        for name, forge in cases.items():
            h, a = forge(json.loads(json.dumps(header)), {k: v.copy() for k, v in arrays.items()})
            rewrite(path, h, a)
            print(json.dumps({"group": group, "case": name, "outcome": outcome(path, corpus)}))
    for n_nodes in (1_000_001, 20_000_001):
        write_chain(path, h_header, n_nodes)
        started = time.perf_counter()
        result = outcome(path, corpus)
        seconds = time.perf_counter() - started
        case = f"one tree a chain of {n_nodes:,} nodes"
        print(json.dumps({"group": "issue", "case": case, "outcome": result, "seconds": seconds}))
    print(json.dumps({"group": "peak memory", "case": "", "outcome": peak_memory_mib()}))


if __name__ == "__main__":
    main(*(Path(arg) for arg in sys.argv[1:5]))
