"""The hybrid's online step under two or more versions of the code, in the same minutes (issue 36:
"no slower than today"): one process per code tree, each fitting the monitor `bench_hybrid`
times (BoostedMonitor.fit on the Cart-Pole sample's training logs, d=0.34) and then timing
`online.step` over the first 50 of the 1,000 replayed episodes (run_all.online_latencies's
loop) one round at a time, the processes taking turns, so a busy machine's minutes fall on
every version alike. Per version: the median and p99 of every step of every round (wall clock,
as run_all measures it, and the thread's CPU time, which leaves out the time the process
waited for a core: on a shared machine the wall p99 is mostly that wait), and the range of the
rounds' medians; a digest of every step's P and alarm shows that the versions step the same
monitor to the same numbers.

git archive 5f47b8b | tar -x -C /tmp/base   # a version to compare (any tree of this repository)
python benchmarks/online_step_ab.py /tmp/base .            # 12 rounds each
python benchmarks/online_step_ab.py /tmp/base . --rounds 20
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

# Runs under the code tree being measured: the imports are those every compared version has
# (the boosted monitor moved into smarla_logs/monitors/ with issue 33).
WORKER = """import hashlib, sys, time
import numpy as np
try:
    from smarla_logs.monitors.boosted.model import BoostedMonitor
except ImportError:
    from smarla_logs.hybrid import BoostedMonitor
from smarla_logs.corpus import load_corpus
samples = sys.argv[1]
train = load_corpus([samples + "/train"])
replayed = load_corpus([samples + "/test", samples + "/train"]).subset(range(1000))
online = BoostedMonitor.fit(train, d=0.34).online()
print("ready", flush=True)
for out in sys.stdin:
    latencies, seen = [], hashlib.sha256()
    for episode in range(50):
        online.start_episode()
        for q in replayed.q_values[replayed.episode_slice(episode)]:
            cpu, begin = time.thread_time(), time.perf_counter()
            risk = online.step(q)
            latencies.append((time.perf_counter() - begin, time.thread_time() - cpu))
            seen.update(np.float64(risk.p).tobytes() + bytes([risk.alarm]))
    np.save(out.strip(), np.array(latencies))
    print(seen.hexdigest()[:16], flush=True)
"""


def start(tree: Path) -> subprocess.Popen:
    env = os.environ | {"PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen(
        [sys.executable, "-c", WORKER, str(REPO / "sample_logs" / "cartpole")],
        cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    if process.stdout.readline().strip() != "ready":
        raise RuntimeError(f"{tree}: the worker did not start")
    return process


def one_round(process: subprocess.Popen, out: Path) -> tuple[np.ndarray, str]:
    process.stdin.write(f"{out}\n")
    process.stdin.flush()
    digest = process.stdout.readline().strip()
    return np.load(out), digest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="+", type=Path, help="code trees to compare")
    parser.add_argument("--rounds", type=int, default=12)
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="smarla-online-ab-"))
    workers = [start(tree.resolve()) for tree in args.trees]  # each fits first, none timed
    rounds = {tree: [] for tree in args.trees}
    digests = {tree: set() for tree in args.trees}
    for r in range(args.rounds):
        order = list(zip(args.trees, workers, strict=True))
        for tree, worker in order if r % 2 == 0 else order[::-1]:  # neither always first
            latencies, digest = one_round(worker, folder / "latencies.npy")
            rounds[tree].append(latencies)
            digests[tree].add(digest)
    for worker in workers:
        worker.stdin.close()
        worker.wait()
    shutil.rmtree(folder)
    print(
        "| code | steps | median (wall) | p99 (wall) | median (CPU) | p99 (CPU) "
        "| rounds' wall medians | P and alarms digest |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for tree in args.trees:
        every = np.concatenate(rounds[tree]) * 1e6
        wall, cpu = every[:, 0], every[:, 1]
        medians = [np.median(latencies[:, 0]) * 1e6 for latencies in rounds[tree]]
        print(
            f"| {tree} | {len(every):,} ({len(rounds[tree])} rounds) "
            f"| {np.median(wall):.1f} us | {np.percentile(wall, 99):.0f} us "
            f"| {np.median(cpu):.1f} us | {np.percentile(cpu, 99):.0f} us "
            f"| {min(medians):.1f}-{max(medians):.1f} us | {', '.join(sorted(digests[tree]))} |"
        )


if __name__ == "__main__":
    main()
