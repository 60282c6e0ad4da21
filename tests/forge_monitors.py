"""Forged and damaged monitor files, loaded one after another in this process; run by
tests/test_reliability.py in a subprocess with a timeout, so a crash (SIGSEGV) or a hang fails
the test instead of the suite. Prints one JSON line per case: its name and what happened."""

from __future__ import annotations

import io
import json
import sys
import zipfile
from pathlib import Path

import numpy as np

from smarla_logs.base.errors import MonitorError
from smarla_logs.monitors import load_monitor
from smarla_logs.monitors.monitor_file import checksum_of


def arrays_of(path: Path) -> tuple[dict, dict]:
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    header = json.loads(str(arrays.pop("header")))
    header.pop("checksum")
    header.pop("signature", None)
    return header, arrays


def rewrite(path: Path, header, arrays: dict) -> None:
    """A file as a forger with the format in hand would write it: checksum recomputed."""
    if isinstance(header, dict):
        header = dict(header, checksum=checksum_of(header, arrays))
    text = header if isinstance(header, str) else json.dumps(header)
    np.savez_compressed(path, header=np.array(text), **arrays)


def node_edit(field: str, value):
    def edit(header, arrays):
        nodes = arrays["tree0_nodes"].copy()
        inner = np.flatnonzero(nodes["left_child"] != -1)
        nodes[field][inner[-1]] = value(nodes, inner[-1])
        arrays["tree0_nodes"] = nodes
        return header, arrays

    return edit


def rule_field(field: str, value):
    def edit(header, arrays):
        header["info"]["alarm_rule"][field] = value
        return header, arrays

    return edit


def forgeries():
    def values_shape(header, arrays):
        arrays["tree0_values"] = arrays["tree0_values"][:, :, :1]
        return header, arrays

    def depth(header, arrays):
        arrays["tree_max_depth"] = arrays["tree_max_depth"] + 7
        return header, arrays

    def vocabulary_1d(header, arrays):
        arrays["vocabulary"] = arrays["vocabulary"].ravel()
        return header, arrays

    def never_alarms(header, arrays):
        header["info"]["alarm_rule"]["threshold"] = float("nan")
        return header, arrays

    def n_trees(header, arrays):
        header["info"]["trees"] = 10**9
        return header, arrays

    def old_layout(header, arrays):
        nodes = arrays["tree0_nodes"]
        kept = [name for name in nodes.dtype.names if name != "missing_go_to_left"]
        arrays["tree0_nodes"] = np.array(nodes[kept].tolist(), dtype=nodes.dtype[kept])
        return header, arrays

    return {
        "nodes in another scikit-learn's layout": old_layout,
        "a child out of range": node_edit("left_child", lambda n, i: len(n) + 5),
        "a child pointing back to the root (a cycle)": node_edit("right_child", lambda n, i: 0),
        "a feature index out of range": node_edit("feature", lambda n, i: 10**6),
        "a NaN split threshold": node_edit("threshold", lambda n, i: np.nan),
        "tree values of the wrong shape": values_shape,
        "a false tree depth": depth,
        "a 1-D vocabulary": vocabulary_1d,
        "a NaN alarm threshold": never_alarms,
        "alarm_rule.statistic 'bogus'": rule_field("statistic", "bogus"),
        "alarm_rule.kind 'bogus'": rule_field("kind", "bogus"),
        "alarm threshold 2.0 on the probability": lambda h, a: rule_field("threshold", 2.0)(
            rule_field("statistic", "probability")(h, a)[0], a
        ),
        "a billion trees claimed": n_trees,
        "header is a list": lambda h, a: ([h], a),
        "header is a string": lambda h, a: ("just text", a),
        "header nested 100000 deep": lambda h, a: ("[" * 100000 + "]" * 100000, a),
    }


def huge_shape(path: Path, source: Path) -> None:
    """A member whose npy header claims a 10^12-element array."""
    with zipfile.ZipFile(source) as archive, zipfile.ZipFile(path, "w") as out:
        for member in archive.infolist():
            data = archive.read(member)
            if member.filename == "vocabulary.npy":
                buffer = io.BytesIO()
                np.lib.format.write_array_header_1_0(
                    buffer, {"descr": "<i8", "fortran_order": False, "shape": (10**6, 10**6)}
                )
                data = buffer.getvalue() + b"\0" * 64
            out.writestr(member, data)


def deflate_bomb(path: Path, source: Path) -> None:
    """A 4 GiB member of zeros (a few MB compressed) beside the real ones."""
    with zipfile.ZipFile(source) as archive, zipfile.ZipFile(path, "w") as out:
        for member in archive.infolist():
            out.writestr(member, archive.read(member))
        with out.open("extra.npy", "w", force_zip64=True) as stream:
            np.lib.format.write_array_header_1_0(
                stream, {"descr": "|u1", "fortran_order": False, "shape": (4 << 30,)}
            )
            block = bytes(1 << 20)  # small blocks: the forging itself must not fill memory
            for _ in range(4096):
                stream.write(block)


def peak_memory_mib() -> int:
    """This process's own high-water mark (VmHWM; getrusage's maxrss would carry over the
    forking parent's)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) // 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def outcome(path: Path) -> str:
    try:
        load_monitor(path)
    except MonitorError as exc:
        return "refused: " + str(exc).split(": ", 1)[1]
    return "loaded"


def main(source: Path, folder: Path, damaged_cases: int) -> None:
    header, arrays = arrays_of(source)
    for name, forge in forgeries().items():
        path = folder / "forged.npz"
        h, a = forge(json.loads(json.dumps(header)), {k: v.copy() for k, v in arrays.items()})
        rewrite(path, h, a)
        print(json.dumps({"case": name, "outcome": outcome(path)}), flush=True)
    for name, make in (("an npy shape of 10^12 elements", huge_shape),
                       ("a 4 GiB deflate bomb member", deflate_bomb)):  # fmt: skip
        path = folder / "forged.npz"
        make(path, source)
        print(json.dumps({"case": name, "outcome": outcome(path)}), flush=True)
    rng = np.random.default_rng(0)
    data = source.read_bytes()
    for i in range(damaged_cases):
        damaged = bytearray(data)
        if i % 2:
            damaged = damaged[: int(rng.integers(1, len(data)))]
        else:
            for _ in range(int(rng.integers(1, 5))):
                damaged[int(rng.integers(len(data)))] ^= 1 << int(rng.integers(8))
        path = folder / "damaged.npz"
        path.write_bytes(bytes(damaged))
        result = outcome(path)
        print(json.dumps({"case": "cut or flipped", "outcome": result.split(" (")[0]}), flush=True)
    peak_mib = peak_memory_mib()
    print(json.dumps({"case": "peak memory", "outcome": peak_mib}), flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3]))


def chain_tree(arrays: dict, n_nodes: int, tree: int = 0) -> int:
    """Tree `tree` replaced by a consistent chain of `n_nodes` nodes (odd): each split sends
    one side to a leaf and the other on down, children after parents, every node reached once,
    leaves holding samples; returns its true depth (the file states it)."""
    template = arrays[f"tree{tree}_nodes"]
    nodes = np.zeros(n_nodes, dtype=template.dtype)
    inner = np.arange(0, n_nodes - 1, 2)
    nodes["left_child"] = nodes["right_child"] = -1
    nodes["left_child"][inner], nodes["right_child"][inner] = inner + 1, inner + 2
    nodes["feature"][inner] = 0
    nodes["threshold"][inner] = 0.5
    nodes["n_node_samples"] = nodes["weighted_n_node_samples"] = 1
    values = np.ones((n_nodes, 1, 2))
    arrays[f"tree{tree}_nodes"], arrays[f"tree{tree}_values"] = nodes, values
    depth = len(inner)
    arrays["tree_max_depth"] = arrays["tree_max_depth"].copy()
    arrays["tree_max_depth"][tree] = depth
    return depth
