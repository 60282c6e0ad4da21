"""The default train's cost (issue 50): `smarla train LOGS --out M` against its floor, one
process that imports the analyser, reads the same logs cold and fits one single-thread
HistGradientBoostingClassifier (scikit-learn's defaults) on every step's (Q-values, t, Q-gap);
each a fresh process with an empty cache, alternated, the process's CPU seconds (user +
system), its wall clock and its peak memory (maximum resident set size), and the time of the
design choice alone (inside the train's process).

python benchmarks/train_cost.py LOGS [LOGS ...]        # one row per corpus (a folder each)
python benchmarks/train_cost.py --before /tmp/old LOGS   # another checkout's train beside
python benchmarks/train_cost.py --smarla LOGS          # the paper's model: its level search
python benchmarks/train_cost.py --threads 1 --sizes 1000 10000 100000   # the cost line
python benchmarks/train_cost.py --instructions [--before /tmp/old] LOGS   # counted, not timed

With --instructions, each process runs once under valgrind's cachegrind (`--cache-sim=no`,
~30-50x slower) at one OpenMP thread and the row gives the instructions it executed: the same
count at every run whatever else the machine does, where CPU seconds of two runs a minute apart
differ by up to 1.5x on a shared machine. Instructions are not time (page faults, reads and
memory stalls are not counted, and an import's instructions run slower than a fit's), so the
CPU ratio stays the measure; the count says whether a change cut work.

With --smarla, each corpus's row is `smarla train LOGS --model smarla` (no --d: the calibrated
level search) against one process that reads the logs cold and fits one 100-tree forest at the
level the search chose, on every episode (the floor of any level search).

The cost line's corpora are the Cart-Pole sample (1,100 episodes) repeated under new episode
ids, 1,000 episodes a file (replay_cost.repeated_corpus), written once under SMARLA_CACHE_DIR.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
os.environ.setdefault("SMARLA_CACHE_DIR", tempfile.mkdtemp(prefix="smarla-bench-cache-"))

FLOOR = """import sys
import smarla_logs.api  # noqa: F401 - the analyser, imported as a script would
from sklearn.ensemble import HistGradientBoostingClassifier
from threadpoolctl import threadpool_limits
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors.boosted.step_features import STEP, step_features
corpus = load_corpus(sys.argv[1:])
rows = step_features(corpus.q_values, corpus.offsets, STEP)
with threadpool_limits(1):
    HistGradientBoostingClassifier(random_state=0).fit(rows, corpus.unsafe[corpus.step_episode])
"""
# One forest at a given level on every episode (SMARLA's own fit, no split, no rule).
SMARLA_FLOOR = """import sys
import smarla_logs.api  # noqa: F401
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors import SafetyMonitor
corpus = load_corpus(sys.argv[2:])
SafetyMonitor.fit(corpus, d=float(sys.argv[1]), holdout=0, false_alarm_rate=None)
"""
# `smarla train`, with the design choice and the level search timed from inside (their CPU
# and wall seconds written as JSON to the file named first).
TRAIN = """import json, sys, time
from smarla_logs.monitors import fit_policy
from smarla_logs.monitors.boosted import model
spent = {}
def timed(owner, name):
    inner = getattr(owner, name)
    def wrapper(*args, **kwargs):
        cpu, wall = time.process_time(), time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            spent[name] = [time.process_time() - cpu, time.perf_counter() - wall]
            with open(sys.argv[1], "w") as stream:
                json.dump(spent, stream)
    setattr(owner, name, wrapper)
timed(model, "choose_design")
timed(fit_policy, "search_warning_levels")
from smarla_logs.cli import main
main(sys.argv[2:])
"""


class Run(NamedTuple):
    wall: float  # seconds on the clock
    cpu: float  # the process's user + system seconds
    peak_mib: float  # its maximum resident set size
    design_cpu: float | None = None  # the design choice or level search alone, CPU seconds
    design_wall: float | None = None


@contextmanager
def cold_environment(tree: Path, threads: int | None):
    """The environment of a fresh process with the code of `tree` (a checkout) and an empty
    column cache (removed after), under OMP_NUM_THREADS=`threads` where given."""
    cache = tempfile.mkdtemp(prefix="smarla-bench-cold-")
    env = os.environ | {"SMARLA_CACHE_DIR": cache, "PYTHONPATH": str(tree)}
    if threads is not None:
        env["OMP_NUM_THREADS"] = str(threads)
    try:
        yield env
    finally:
        shutil.rmtree(cache)


def corpus_name(logs: str) -> str:
    """A corpus's folder as a row names it: relative to the checkout where it is inside it."""
    return os.path.relpath(logs, REPO) if logs.startswith(str(REPO)) else logs


def fresh_process(code: str, *args: str, threads: int | None = None, tree: Path = REPO) -> Run:
    """`python -c code args` with the code of `tree` (a checkout), a fresh process with an
    empty cache; its own rusage (wait4)."""
    with cold_environment(tree, threads) as env:
        start = time.perf_counter()
        process = subprocess.Popen(  # in `tree`: `python -c` puts its folder before PYTHONPATH
            [sys.executable, "-c", code, *args], env=env, stdout=subprocess.DEVNULL, cwd=tree
        )
        _, status, usage = os.wait4(process.pid, 0)
        elapsed = time.perf_counter() - start
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode:
        raise RuntimeError(f"{code.splitlines()[0]} ... {args}: exit {process.returncode}")
    return Run(elapsed, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024)


def counted_instructions(code: str, *args: str, tree: Path = REPO) -> int:
    """The instructions `python -c code args` executes (valgrind's cachegrind), a fresh
    process with an empty cache at one OpenMP thread, with the code of `tree`."""
    valgrind = [
        "valgrind",
        "--tool=cachegrind",
        "--cache-sim=no",
        "--cachegrind-out-file=/dev/null",
    ]
    with cold_environment(tree, threads=1) as env:
        ran = subprocess.run(
            [*valgrind, sys.executable, "-c", code, *args],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tree,
        )  # fmt: skip
    counted = [line for line in ran.stderr.splitlines() if "I   refs:" in line]
    if ran.returncode or not counted:
        raise RuntimeError(f"{code.splitlines()[0]} ... {args}: exit {ran.returncode}")
    return int(counted[-1].split(":")[1].replace(",", ""))


def instruction_rows(logs: str, before: Path | None) -> None:
    """A row per train (`before`'s, then this one's): its instructions against the floor's."""
    floor = counted_instructions(FLOOR, logs)
    for name, tree in ([("before", before)] if before is not None else []) + [("after", REPO)]:
        folder = Path(tempfile.mkdtemp(prefix="smarla-bench-train-"))
        args = ["train", logs, "--out", str(folder / "m.npz"), "-q"]
        train = counted_instructions(TRAIN, str(folder / "design.json"), *args, tree=tree)
        shutil.rmtree(folder)
        counts = f"{floor / 1e9:.2f} G | {train / 1e9:.2f} G | {train / floor:.3f}x"
        print(f"| {corpus_name(logs)}, {name} ({tree}) | {counts} |", flush=True)


def floor_run(logs: list[str], threads: int | None) -> Run:
    """The floor under the train's OMP_NUM_THREADS: unset, the OpenMP threads that its
    imports start spin beside the one-thread fit, and count as CPU seconds it did not need
    (~0.25 s on the Mountain-Car sample), which flattered the train's CPU ratio."""
    return fresh_process(FLOOR, *logs, threads=threads)


def train_run(
    logs: list[str], extra: list[str], threads: int | None, tree: Path = REPO
) -> tuple[Run, float]:
    """`smarla train` (the design choice timed inside) and the level of the monitor it wrote,
    with the code of `tree`."""
    from smarla_logs.monitors import load_monitor

    folder = Path(tempfile.mkdtemp(prefix="smarla-bench-train-"))
    timing = folder / "design.json"
    args = ["train", *logs, "--out", str(folder / "m.npz"), "-q", *extra]
    run = fresh_process(TRAIN, str(timing), *args, threads=threads, tree=tree)
    spent = json.loads(timing.read_text()) if timing.is_file() else {}
    design = [sum(part) for part in zip(*spent.values(), strict=True)] or [None, None]
    level = load_monitor(folder / "m.npz").info.d
    shutil.rmtree(folder)
    return run._replace(design_cpu=design[0], design_wall=design[1]), level


def measure(logs: list[str], repeat: int, extra: list[str], threads: int | None, smarla=False):
    """(floor runs, train runs), alternated; with `smarla`, SMARLA's level search against one
    forest at the level it chose (the train first, for its level)."""
    floors, trains = [], []
    for _ in range(repeat):
        if smarla:
            train, level = train_run(logs, [*extra, "--model", "smarla"], threads)
            trains.append(train)
            floors.append(fresh_process(SMARLA_FLOOR, repr(level), *logs, threads=threads))
        else:
            floors.append(floor_run(logs, threads))
            trains.append(train_run(logs, extra, threads)[0])
    return floors, trains


def spread(values: list[float]) -> str:
    """The range of the pairs' ratios, and past two pairs their median (on a machine whose
    speed moves within seconds the best of each can pair runs of different phases)."""
    if len(values) < 2:
        return f"{values[0]:.2f}"
    text = f"{min(values):.2f}-{max(values):.2f}"
    return text + (f", median {statistics.median(values):.2f}" if len(values) > 2 else "")


def row(name: str, floors: list[Run], trains: list[Run]) -> str:
    """The best (least CPU) of each; the ratios of each alternated pair as the spread."""
    floor = min(floors, key=lambda run: run.cpu)
    train = min(trains, key=lambda run: run.cpu)
    cpu_ratios = [t.cpu / f.cpu for f, t in zip(floors, trains, strict=True)]
    wall_ratios = [t.wall / f.wall for f, t in zip(floors, trains, strict=True)]
    design = (
        f"{train.design_cpu:.2f} s CPU ({train.design_wall:.2f} s wall)"
        if train.design_cpu is not None
        else "-"
    )
    return (
        f"| {name} | {floor.cpu:.2f} s CPU ({floor.wall:.2f} s wall), {floor.peak_mib:,.0f} MiB "
        f"| {train.cpu:.2f} s CPU ({train.wall:.2f} s wall), {train.peak_mib:,.0f} MiB | {design} "
        f"| {train.cpu / floor.cpu:.2f}x (pairs {spread(cpu_ratios)}) "
        f"| {train.wall / floor.wall:.2f}x (pairs {spread(wall_ratios)}) "
        f"| {train.peak_mib / floor.peak_mib:.2f}x |"
    )


HEADER = (
    "| corpus | floor: read + one fit | `smarla train` | of which the design choice and level "
    "search "
    "| CPU ratio (best; each pair) | wall ratio | peak memory ratio |\n"
    "|---|---|---|---|---|---|---|"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", nargs="*", help="corpora (one row each)")
    parser.add_argument("--sizes", nargs="*", type=int, default=[], help="the cost line")
    parser.add_argument("--repeat", type=int, default=3, help="alternated pairs per row")
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="OMP_NUM_THREADS of the train and its floor (default: unset)",
    )
    parser.add_argument("--train-option", action="append", default=[], help="passed to train")
    parser.add_argument("--smarla", action="store_true", help="the paper's model's level search")
    parser.add_argument(
        "--before", type=Path, help="a checkout of other code: its train alternated with this one's"
    )
    parser.add_argument(
        "--instructions", action="store_true", help="instructions counted (valgrind), not time"
    )
    args = parser.parse_args()
    args.logs = [str(Path(logs).resolve()) for logs in args.logs]  # the processes run elsewhere
    if args.instructions:
        print("| corpus, train | floor | `smarla train` | ratio |\n|---|---|---|---|", flush=True)
        for logs in args.logs:
            instruction_rows(logs, args.before)
        return
    print(HEADER, flush=True)
    if args.before is not None:
        for logs in args.logs:
            before_and_after([logs], args.before, args.repeat, args.train_option, args.threads)
        return
    for logs in args.logs:
        floors, trains = measure(
            [logs], args.repeat, args.train_option, args.threads, smarla=args.smarla
        )
        print(row(logs, floors, trains), flush=True)
    if args.sizes:
        cost_line(args.sizes, args.repeat, args.train_option, args.threads)


def before_and_after(logs, before: Path, repeat: int, extra: list[str], threads) -> None:
    """Rows of the floor against the train of `before` (another checkout) and of this one,
    the three alternated in each round."""
    floors, olds, news = [], [], []
    for _ in range(repeat):
        floors.append(floor_run(logs, threads))
        olds.append(train_run(logs, extra, threads, tree=before)[0])
        news.append(train_run(logs, extra, threads)[0])
    name = corpus_name(logs[0])
    print(row(f"{name}, before ({before})", floors, olds), flush=True)
    print(row(f"{name}, after", floors, news), flush=True)


def cost_line(sizes: list[int], repeat: int, extra: list[str], threads: int | None) -> None:
    """A row per size of the repeated Cart-Pole sample (best of `repeat` below 10^5 episodes,
    one of each at 10^5), then how CPU time per step grew from the smallest size."""
    from replay_cost import repeated_corpus, repeated_steps

    per_step = {}
    for size in sizes:
        logs = [str(path) for path in repeated_corpus(size)]
        floors, trains = measure(logs, repeat if size < 100_000 else 1, extra, threads)
        steps = repeated_steps(size)
        print(row(f"{size:,} episodes ({steps:,} steps)", floors, trains), flush=True)
        floor, train = (min(runs, key=lambda run: run.cpu) for runs in (floors, trains))
        per_step[size] = (floor.cpu / steps, train.cpu / steps, train.design_cpu)
    first = per_step[sizes[0]]
    for size in sizes[1:]:
        floor, train, design = per_step[size]
        print(
            f"\nCPU per step at {size:,} episodes against {sizes[0]:,}: floor "
            f"{floor / first[0]:.2f}x, train {train / first[1]:.2f}x (train grows no faster "
            f"than its floor: {train / first[1] <= floor / first[0]}); the design choice "
            f"{design:.2f} s against {first[2]:.2f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
