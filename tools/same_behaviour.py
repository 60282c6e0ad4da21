"""The same behaviour, proven: a fixed set of fits and replays on the shipped samples, digested.

    python tools/same_behaviour.py OUT.json [--work FOLDER]   (in a checkout's root)

Runs `smarla train` and `smarla replay` (the installed CLI of whatever code PYTHONPATH points
at) for a few small fits and writes OUT.json: per fit, the sha256 of the monitor file's content
(its JSON header and every array; the .npz's own bytes carry zip timestamps, so they are not
compared), the arrays' sha256 alone, and the header itself, so that a difference names its
field; per replay, the sha256 of decisions.csv's episode_id and alarm columns (the first
alarms), of those with every other alarm_* column, and of risk.parquet's p column (P). Two runs
(say before and after a refactor) are compared with `diff` or `python tools/same_behaviour.py
--compare A.json B.json` (a difference named by its field, as for the header).

To run it on older code, export the tree and point PYTHONPATH at it, with this file from now:
`git archive REV | tar -x -C /tmp/old && cd /tmp/old && PYTHONPATH=$PWD python
/path/to/tools/same_behaviour.py /tmp/old.json` (sample_logs is the export's own).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

SAMPLES = Path("sample_logs")  # of the checkout it runs in (the current folder)
# name -> (case, train options): small and fast (a couple of minutes in all on 2 cores).
FITS = {
    "cartpole-hybrid": ("cartpole", ["--model", "hybrid"]),
    # at seed 0 the design with abstract states, whose level is searched (by probes)
    "mountaincar-hybrid": ("mountaincar", ["--model", "hybrid"]),
    "highway-hybrid-d": ("highway", ["--model", "hybrid", "--d", "1.0"]),
    "cartpole-smarla": ("cartpole", ["--model", "smarla", "--trees", "20", "--d", "0.5"]),
    "highway-smarla": ("highway", ["--model", "smarla", "--trees", "20", "--d", "1.0"]),
}
# Header fields that name the run, not the fit.
RUN_FIELDS = ("versions", "checksum", "signature")


def smarla(*args: str) -> None:
    command = [sys.executable, "-m", "smarla_logs.cli", *args]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(args)}: exit {done.returncode}\n{done.stderr}")


def digest(*parts: bytes) -> str:
    hashed = hashlib.sha256()
    for part in parts:
        hashed.update(part)
    return hashed.hexdigest()


def monitor_digest(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    header = json.loads(str(arrays.pop("header")))
    for name in RUN_FIELDS:
        header.pop(name, None)
    parts = []
    for name in sorted(arrays):
        array = arrays[name]
        fields = [array[f] for f in array.dtype.names] if array.dtype.names else [array]
        parts += [name.encode()] + [np.ascontiguousarray(f).tobytes() for f in fields]
    arrays_sha256 = digest(*parts)
    whole = digest(json.dumps(header, sort_keys=True).encode(), arrays_sha256.encode())
    return {"sha256": whole, "arrays_sha256": arrays_sha256, "header": header}


def replay_digest(folder: Path) -> dict:
    decisions = pd.read_csv(folder / "decisions.csv")
    alarms = ["episode_id"] + [c for c in decisions.columns if c.startswith("alarm")]
    risk = pd.read_parquet(folder / "risk.parquet")
    first_alarms = decisions[["episode_id", "alarm"]].to_csv(index=False).encode()
    return {
        "decisions_columns": alarms,
        "decisions_sha256": digest(decisions[alarms].to_csv(index=False).encode()),
        # The criterion alone, so that a column dropped on purpose (say the paper's
        # criteria for a monitor they do not apply to) does not hide what stayed the same.
        "first_alarms_sha256": digest(first_alarms),
        "risk_p_sha256": digest(np.ascontiguousarray(risk["p"].to_numpy()).tobytes()),
        "episodes": len(decisions),
    }


def run(work: Path) -> dict:
    results = {}
    for name, (case, options) in FITS.items():
        monitor = work / f"{name}.npz"
        smarla("train", str(SAMPLES / case / "train"), "--out", str(monitor), "--quiet", *options)
        replayed = work / f"{name}-replay"
        smarla("replay", str(monitor), str(SAMPLES / case / "test"), "--out", str(replayed))
        results[name] = {"monitor": monitor_digest(monitor), "replay": replay_digest(replayed)}
    return results


def compare(before: dict, after: dict) -> list[str]:
    """What differs between two runs, one line each (the header by field)."""
    lines = []
    for name in sorted(set(before) | set(after)):
        if name not in before or name not in after:
            lines.append(f"{name}: only in one run")
            continue
        a, b = before[name], after[name]
        lines += _header_changes(name, a["replay"], b["replay"], "replay")
        if a["monitor"]["arrays_sha256"] != b["monitor"]["arrays_sha256"]:
            lines.append(f"{name}: the monitor's arrays differ")
        lines += _header_changes(name, a["monitor"]["header"], b["monitor"]["header"])
    return lines


def _header_changes(name: str, a, b, where: str = "header") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        lines = []
        for key in sorted(set(a) | set(b)):
            if key not in a:
                lines.append(f"{name}: {where}.{key} added ({b[key]!r})")
            elif key not in b:
                lines.append(f"{name}: {where}.{key} removed")
            else:
                lines += _header_changes(name, a[key], b[key], f"{where}.{key}")
        return lines
    return [] if a == b else [f"{name}: {where} {a!r} -> {b!r}"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", type=Path)
    parser.add_argument("--work", type=Path, help="folder for the monitors and replays")
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = parser.parse_args()
    if args.compare:
        before, after = (json.loads(path.read_text()) for path in args.compare)
        lines = compare(before, after)
        print("\n".join(lines) if lines else "identical")
        raise SystemExit(1 if lines else 0)
    if args.out is None:
        parser.error("give OUT.json (or --compare BEFORE AFTER)")
    with tempfile.TemporaryDirectory() as scratch:
        work = args.work or Path(scratch)
        work.mkdir(parents=True, exist_ok=True)
        results = run(work)
    args.out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"wrote {args.out}: {len(results)} fits and replays")


if __name__ == "__main__":
    main()
