"""The replay's cost line (issue 36): `smarla replay` of the default monitor and of SMARLA's at
10^3, 10^4 and 10^5 Cart-Pole episodes against reading the same logs alone, each a fresh
process with an empty cache, one thread (steps per second); and the default replay end to end
against its floor, one process that reads the logs and predicts with scikit-learn's own model
(`end_to_end_row`, a row of `python benchmarks/run_all.py replay`).

python benchmarks/replay_cost.py              # 10^3 and 10^4 episodes
python benchmarks/replay_cost.py 1000 100000  # 10^5 (its growth against 10^3)

The corpus is the Cart-Pole sample (1,100 episodes) repeated with new episode ids (seeds and
labels kept), 1,000 episodes a file, written once under SMARLA_CACHE_DIR.
"""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("SMARLA_CACHE_DIR", tempfile.mkdtemp(prefix="smarla-bench-cache-"))

from smarla_logs.logformat import LogWriter, read_log  # noqa: E402

SAMPLES = REPO / "sample_logs" / "cartpole"
PER_FILE = 1000
ID_STRIDE = 10_000_000  # copy k of episode e: id e + k * stride (the samples' ids are below)


def repeated_corpus(episodes: int) -> list[Path]:
    """The first `episodes` episodes of the repeated sample, as files of PER_FILE episodes."""
    folder = Path(os.environ["SMARLA_CACHE_DIR"]) / "repeated-cartpole"
    folder.mkdir(parents=True, exist_ok=True)
    n_files = -(-episodes // PER_FILE)
    paths = [folder / f"repeated-{i:04d}.mcap" for i in range(n_files)]
    missing = [i for i, path in enumerate(paths) if not path.is_file()]
    if missing:
        parts = [read_log(path) for path in sorted(SAMPLES.glob("*/*.mcap"))]
        episodes_of = _SampleEpisodes([columns for _, columns, _ in parts])
        for i in missing:
            _write_file(paths[i], parts[0][0], episodes_of, range(i * PER_FILE, (i + 1) * PER_FILE))
        _check_first_file(paths[0], episodes_of)
    return paths


class _SampleEpisodes:
    """The samples' episodes in order, each step serialised once without its episode id."""

    def __init__(self, columns) -> None:
        from smarla_logs.logformat.schema import Step

        self.episodes = [(c, e) for c in columns for e in range(len(c.episode_id))]
        self.bodies = []
        step = Step()
        for c, e in self.episodes:
            bodies = []
            for i in range(c.offsets[e], c.offsets[e + 1]):
                step.t, step.action, step.reward = i - c.offsets[e], int(c.actions[i]), c.rewards[i]
                step.state[:] = c.states[i].tolist()
                step.q_values[:] = c.q_values[i].tolist()
                bodies.append(step.SerializeToString())
            self.bodies.append(bodies)

    def number(self, n: int):
        """Episode `n` of the repetition: (columns, index in them, its id, its step bodies)."""
        c, e = self.episodes[n % len(self.episodes)]
        copy = n // len(self.episodes)
        return c, e, int(c.episode_id[e]) + copy * ID_STRIDE, self.bodies[n % len(self.episodes)]


class _CopyWriter(LogWriter):
    """A LogWriter that takes an episode's steps as serialised Step bodies: Step's field 1
    (episode_id, a varint) goes first on the wire, so a copy's step is its id's tag and
    varint before the body. The bytes the writer's own steps would be (checked after)."""

    def write_step_bodies(self, bodies: list[bytes]) -> None:
        from smarla_logs.logformat.batch import add_messages
        from smarla_logs.logformat.schema import TOPIC_STEP

        value, varint = self._episode_id, bytearray([0x08])
        while value > 0x7F:
            varint.append(value & 0x7F | 0x80)
            value >>= 7
        varint.append(value)
        prefix = bytes(varint) if self._episode_id else b""  # proto3 leaves a zero out
        clock, step_ns = self._clock_ns, self._step_ns
        log_times = [clock + i * step_ns for i in range(len(bodies))]
        add_messages(
            self._mcap, self._channels[TOPIC_STEP], log_times, [prefix + b for b in bodies]
        )
        self._clock_ns = clock + step_ns * len(bodies)
        self._episode_steps += len(bodies)


def _write_file(path: Path, metadata, episodes_of: _SampleEpisodes, numbers: range) -> None:
    temporary = path.with_suffix(".tmp")
    with _CopyWriter(temporary, metadata) as writer:
        for n in numbers:
            c, e, episode_id, bodies = episodes_of.number(n)
            writer.begin_episode(episode_id, int(c.seed[e]))
            writer.write_step_bodies(bodies)
            writer.end_episode(
                bool(c.unsafe[e]), str(c.termination[e]), float(c.episode_return[e]),
                c.final_state[e],
            )  # fmt: skip
    os.replace(temporary, path)


def _check_first_file(path: Path, episodes_of: _SampleEpisodes) -> None:
    """The first file reads back as the samples' episodes under their new ids."""
    _, columns, _ = read_log(path)
    for k in range(len(columns.episode_id)):
        c, e, episode_id, _ = episodes_of.number(k)
        ours = slice(columns.offsets[k], columns.offsets[k + 1])
        theirs = slice(c.offsets[e], c.offsets[e + 1])
        same = (
            columns.episode_id[k] == episode_id
            and columns.unsafe[k] == c.unsafe[e]
            and np.array_equal(columns.q_values[ours], c.q_values[theirs])
            and np.array_equal(columns.states[ours], c.states[theirs])
        )
        if not same:
            raise RuntimeError(f"{path}: episode {k} does not read back as written")


class Timing(NamedTuple):
    wall: float  # seconds on the clock
    cpu: float  # the process's user + system seconds: what a shared machine's waits leave out


def fresh_process(code: str, *args: str) -> Timing:
    """`python -c code args`, a fresh process with an empty cache, one thread."""
    cache = tempfile.mkdtemp(prefix="smarla-bench-cold-")
    env = os.environ | {"SMARLA_CACHE_DIR": cache, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, *args], check=True, env=env,
                   stdout=subprocess.DEVNULL)  # fmt: skip
    elapsed = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    shutil.rmtree(cache)  # a corpus's columns: a gigabyte at 10^5 episodes
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return Timing(elapsed, cpu)


READ = "import sys; from smarla_logs.corpus import load_corpus; load_corpus(sys.argv[1:])"
REPLAY = "import sys; from smarla_logs.cli import main; main(sys.argv[1:])"
FLOOR = """import pickle, sys
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors.boosted.step_features import STEP, step_features
corpus = load_corpus(sys.argv[2:])
with open(sys.argv[1], "rb") as stream:
    model = pickle.load(stream)
model.predict_proba(step_features(corpus.q_values, corpus.offsets, STEP))
"""


def repeated_steps(episodes: int) -> int:
    """Steps in the first `episodes` episodes of the repetition."""
    from smarla_logs.corpus import load_corpus

    lengths = load_corpus(sorted(SAMPLES.glob("*/*.mcap"))).lengths
    whole, rest = divmod(episodes, len(lengths))
    return int(whole * lengths.sum() + lengths[:rest].sum())


def replay_timing(monitor: Path, logs: list[Path]) -> Timing:
    """`smarla replay MONITOR LOGS --out DIR` end to end, a fresh process, an empty cache."""
    folder = Path(tempfile.mkdtemp(prefix="smarla-bench-replay-"))
    args = ["replay", str(monitor), *map(str, logs), "--out", str(folder / "out")]
    timing = fresh_process(REPLAY, *args)
    shutil.rmtree(folder)
    return timing


def fitted_monitors(folder: Path) -> dict[str, Path]:
    """The default monitor (api.fit on the Cart-Pole sample's training logs: the hybrid) and
    SMARLA's (d=0.34, 100 trees, presence, as run_all's replay rows), saved under `folder`."""
    from smarla_logs import api
    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors import SafetyMonitor

    train = load_corpus([SAMPLES / "train"])
    paths = {"hybrid (default)": folder / "hybrid.npz", "SMARLA": folder / "smarla.npz"}
    api.fit(train).monitor.save(paths["hybrid (default)"])
    SafetyMonitor.fit(train, d=0.34, trees=100).save(paths["SMARLA"])
    return paths


def floor_model(path: Path) -> Path:
    """The floor's model: scikit-learn's HistGradientBoostingClassifier with its defaults on
    every training step's (Q-vector, t, Q-gap), pickled."""
    import pickle

    from sklearn.ensemble import HistGradientBoostingClassifier

    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors.boosted.step_features import STEP, step_features

    train = load_corpus([SAMPLES / "train"])
    rows = step_features(train.q_values, train.offsets, STEP)
    model = HistGradientBoostingClassifier(random_state=0)
    model.fit(rows, train.unsafe[train.step_episode])
    with open(path, "wb") as stream:
        pickle.dump(model, stream)
    return path


def end_to_end_row(monitor: Path, model: Path, repeat: int = 3) -> tuple[str, str, str, str]:
    """`smarla replay` of the default monitor on the Cart-Pole sample (test and train) against
    one process that reads the same logs and predicts with the floor's model, alternated,
    best of `repeat` each."""
    logs = [SAMPLES / "test", SAMPLES / "train"]
    replays, floors = [], []
    for _ in range(repeat):
        floors.append(fresh_process(FLOOR, str(model), *map(str, logs)).wall)
        replays.append(replay_timing(monitor, logs).wall)
    replay, floor = min(replays), min(floors)
    return (
        "`smarla replay` of the default monitor, end to end (Cart-Pole sample, 1100 episodes, "
        "fresh process, empty cache, one thread)",
        f"read + sklearn predict_proba in one process {floor:.2f} s",
        f"{replay:.2f} s",
        f"{replay / floor:.2f}x floor (target <= 1.5x)",
    )


def cost_rows(monitors: dict[str, Path], sizes=(1000, 10_000)):
    """Per size: reading alone and each monitor's replay, in steps per second of the wall clock
    and of the process's CPU time (best of two below 10^5 episodes, alternated), and each one's
    CPU time per step against the smallest size's; each row as soon as its size is measured
    (10^5 takes long on a busy machine)."""
    per_step = {}
    for size in sizes:
        logs = repeated_corpus(size)
        steps = repeated_steps(size)
        repeat = 2 if size < 100_000 else 1
        times = {name: [] for name in ["reading alone", *monitors]}
        for _ in range(repeat):
            times["reading alone"].append(fresh_process(READ, *map(str, logs)))
            for name, path in monitors.items():
                times[name].append(replay_timing(path, logs))
        read = best(times["reading alone"])
        for name, timings in times.items():
            run = best(timings)
            what = "read the logs (load_corpus)" if name == "reading alone" else "smarla replay"
            per_step.setdefault(name, run.cpu / steps)
            growth = (run.cpu / steps) / per_step[name]
            yield (
                f"{what}, {name}, {size:,} episodes ({steps:,} steps, {len(logs)} logs)",
                f"reading alone {read.cpu:.1f} s CPU, {read.wall:.1f} s wall",
                f"{run.cpu:.1f} s CPU: {steps / run.cpu:,.0f} steps/s; "
                f"{run.wall:.1f} s wall: {steps / run.wall:,.0f} steps/s",
                f"{run.cpu / read.cpu:.2f}x reading (wall {run.wall / read.wall:.2f}x); CPU per "
                f"step {growth:.2f}x the {sizes[0]:,}-episode run's (<= 1x: linear or better)",
            )


def best(timings: list[Timing]) -> Timing:
    """The run of least CPU time (on a shared machine the wall clock is mostly others' load)."""
    return min(timings, key=lambda timing: timing.cpu)


def main() -> None:
    sizes = tuple(int(size) for size in sys.argv[1:]) or (1000, 10_000)
    folder = Path(tempfile.mkdtemp(prefix="smarla-bench-monitors-"))
    print("| measure | baseline / size | result | ratio / target |")
    print("|---|---|---|---|", flush=True)
    for row in cost_rows(fitted_monitors(folder), sizes):
        print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
