"""Speed ratios against in-run baselines (this machine is shared and noisy: compare ratios).

python benchmarks/run_all.py            # prints a Markdown table for benchmarks/README.md
python benchmarks/run_all.py ray        # only the Ray backend's rows
python benchmarks/run_all.py recording  # only the recording overhead's rows
python benchmarks/run_all.py train      # only the default train against its floor
python benchmarks/run_all.py replay     # only the default replay against its floors
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))  # replay_cost
os.environ.setdefault("SMARLA_CACHE_DIR", tempfile.mkdtemp(prefix="smarla-bench-cache-"))

from smarla_logs.corpus import load_corpus, read_columns  # noqa: E402
from smarla_logs.logformat import read_log  # noqa: E402
from smarla_logs.monitors.abstraction import QIrrelevanceAbstraction  # noqa: E402
from smarla_logs.monitors.smarla.features import episode_matrix  # noqa: E402
from smarla_logs.monitors.smarla.model import SafetyMonitor, _fit_forest  # noqa: E402

SAMPLES = REPO / "sample_logs"
AGENTS = REPO / "recorders" / "shipped_agents"
ROWS: list[tuple[str, str, str, str]] = []


def best_of(function, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def bench_recording(episodes: int = 300, blocks: int = 5) -> None:
    """Recording against the bare agent+env loop, episode by episode: each seed runs bare,
    recorded without the scene and recorded as by default (with the case's scene) in a
    shuffled order, in this thread's CPU time, through the recorder's own `record_episode`.
    The bare loop is so cheap (~80 us a step) that load drifting between whole runs moved a
    ratio by +-20 points; pairing per episode cancels the drift. The row gives the ratio of
    the summed times and its range over `blocks` consecutive blocks of episodes."""
    import random

    import torch

    from recorders.agents import load_agent
    from recorders.cases import get_case
    from recorders.recorder import record_episode, recording_metadata
    from recorders.rollout import EpisodeSummary, greedy_episode
    from smarla_logs.logformat import LogWriter

    torch.set_num_threads(1)
    case, agent = get_case("cartpole"), load_agent(AGENTS / "cartpole.zip")
    env = case.make_env()
    case = case.resolved(env)
    folder = Path(tempfile.mkdtemp())
    metadata = recording_metadata(case, agent)
    per_step = case.scene_per_step is not None
    plain = LogWriter(folder / "plain.mcap", metadata)
    drawn = LogWriter(
        folder / "scene.mcap",
        metadata,
        case.static_scene(),
        per_step,
        scene_of_states=case.scene_of_states,
    )

    def bare(seed: int) -> None:  # the agent+env loop with no logging at all
        for item in greedy_episode(env, case, agent, seed):
            if isinstance(item, EpisodeSummary):
                break

    variants = {
        "bare": bare,
        "--no-scene": lambda seed: record_episode(plain, env, case, agent, seed=seed),
        "with the case's scene (default)": lambda seed: record_episode(
            drawn, env, case, agent, seed=seed, per_step_scene=per_step
        ),
    }
    for seed in range(episodes, episodes + 10):  # warm-up: one-off imports and caches
        for variant in variants.values():
            variant(seed)
    times = {name: np.zeros(episodes) for name in variants}
    order = list(variants)
    for seed in range(episodes):
        random.shuffle(order)
        for name in order:
            start = time.thread_time()
            variants[name](seed)
            times[name][seed] = time.thread_time() - start
    plain.close()
    drawn.close()
    bare_blocks = [block.sum() for block in np.array_split(times["bare"], blocks)]
    for name in list(variants)[1:]:
        ratio = times[name].sum() / times["bare"].sum()
        per_block = [
            block.sum() / base
            for block, base in zip(np.array_split(times[name], blocks), bare_blocks, strict=True)
        ]
        ROWS.append(
            (
                f"recording overhead (Cart-Pole, {episodes} episodes interleaved, {name})",
                f"bare loop {times['bare'].sum():.2f} s CPU",
                f"ratio of sums; blocks of {episodes // blocks} episodes "
                f"{(min(per_block) - 1) * 100:+.1f}% to {(max(per_block) - 1) * 100:+.1f}%",
                f"{(ratio - 1) * 100:+.1f}% (target <= 15%)",
            )
        )


def bench_ray(episodes: int = 400, shard_size: int = 25) -> None:
    """The Ray backend on a local 2-CPU instance against local processes (--jobs 2): recording
    shards, and replaying by file. The instance is up before timing, as a cluster would be;
    its start-up is a row of its own. The process pool starts inside each timed call."""
    import ray

    from recorders.recorder import record
    from smarla_logs import api
    from smarla_logs.io import backends

    agent = AGENTS / "cartpole.zip"
    folder = Path(tempfile.mkdtemp())
    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    startup = time.perf_counter() - start

    def recording(name: str, **options):
        return lambda: record(
            "cartpole",
            agent,
            episodes,
            0,
            out_dir=folder / name,
            shard_size=shard_size,
            overwrite=True,
            scenes=False,
            **options,
        )

    try:
        record(
            "cartpole", agent, 4, 0, out_dir=folder / "warm", shard_size=2, backend="ray"
        )  # workers import torch
        local, remote = float("inf"), float("inf")
        for _ in range(3):  # interleaved against drifting load
            local = min(local, best_of(recording("mp", jobs=2), 1))
            remote = min(remote, best_of(recording("ray", backend="ray"), 1))
        ROWS.append(
            (
                f"record {episodes} Cart-Pole episodes ({episodes // shard_size} shards) on a "
                "local 2-CPU Ray instance",
                f"--jobs 2 (local processes) {local:.2f} s",
                f"{remote:.2f} s on a running instance; {remote + startup:.2f} s with its "
                f"start-up ({startup:.1f} s)",
                f"{remote / local:.2f}x / {(remote + startup) / local:.2f}x processes "
                "(target <= 1.3x)",
            )
        )
        monitor = SafetyMonitor.fit(load_corpus([SAMPLES / "cartpole" / "train"]), d=0.5)
        logs = [folder / "mp"]
        with backends.opened("processes", 2):
            local = best_of(lambda: api.replay(monitor, logs, folder / "r1", partitioned=True), 2)
        with backends.opened("ray"):
            remote = best_of(lambda: api.replay(monitor, logs, folder / "r2", partitioned=True), 2)
        ROWS.append(
            (
                f"replay by file ({episodes // shard_size} logs, risk/ partitions) on local Ray",
                f"--jobs 2 (local processes) {local:.2f} s",
                f"{remote:.2f} s",
                f"{remote / local:.2f}x processes",
            )
        )
        bench_ray_level_search()
    finally:
        ray.shutdown()


def bench_ray_level_search() -> None:
    """The calibrated level search (train without --d) with its coarse and fine levels as
    tasks, against one process; the same trials either way (tests/test_ray_backend.py)."""
    from smarla_logs.io import backends
    from smarla_logs.monitors.warning_level_search import search_warning_levels

    corpus = load_corpus([SAMPLES / "cartpole" / "train", SAMPLES / "cartpole" / "test"])
    here = best_of(lambda: search_warning_levels(corpus), 1)
    with backends.opened("ray"):
        there = best_of(lambda: search_warning_levels(corpus), 1)
    ROWS.append(
        (
            f"calibrated level search on local Ray ({corpus.n_episodes} Cart-Pole episodes)",
            f"one process {here:.1f} s",
            f"{there:.1f} s",
            f"{here / there:.2f}x faster",
        )
    )


def bench_reader() -> None:
    files = sorted((SAMPLES / "cartpole" / "train").glob("*.mcap"))
    steps = sum(read_log(path)[1].offsets[-1] for path in files)
    mcap_time = best_of(lambda: [read_log(path) for path in files])
    for path in files:
        read_columns(path)  # fill the cache
    cached_time = best_of(lambda: [read_columns(path) for path in files])
    ROWS.append(
        (
            "read MCAP -> columns",
            f"{steps} steps",
            f"{steps / mcap_time:,.0f} steps/s",
            "target >= 100k steps/s",
        )
    )
    ROWS.append(
        (
            "re-read via columnar cache",
            f"{steps} steps",
            f"{steps / cached_time:,.0f} steps/s",
            f"{mcap_time / cached_time:.0f}x MCAP (target >= 2M steps/s)",
        )
    )


def bench_abstraction(train) -> None:
    repeats = int(np.ceil(425_000 / train.n_steps))
    q = np.tile(train.q_values, (repeats, 1))[:425_000]
    elapsed = best_of(lambda: QIrrelevanceAbstraction.fit(q, 0.11).transform(q))
    ROWS.append(
        (
            "abstraction fit + transform",
            "425,000 Cart-Pole steps, d=0.11",
            f"{elapsed:.3f} s",
            "target < 1 s",
        )
    )


def online_latencies(monitor, test, episodes: int = 50) -> np.ndarray:
    """Seconds per `online.step` over the first test episodes."""
    online = monitor.online()
    latencies = []
    for episode in range(min(episodes, test.n_episodes)):
        online.start_episode()
        for q in test.q_values[test.episode_slice(episode)]:
            begin = time.perf_counter()
            online.step(q)
            latencies.append(time.perf_counter() - begin)
    return np.array(latencies)


def bench_replay(train, test) -> None:
    monitor = SafetyMonitor.fit(train, d=0.34, trees=100, holdout=0)
    fast = best_of(lambda: monitor.risk_curves(test), repeat=2)
    # The original SMARLA loop: per step, per tree, sklearn predict_proba on the prefix vector.
    states = monitor.abstraction.transform(train.q_values)
    forest = _fit_forest(
        episode_matrix(states, train.offsets, monitor.abstraction.n_states, "presence"),
        train.unsafe,
        100,
        0,
    )
    test_states = monitor.abstraction.transform(test.q_values)
    sample_steps = 60
    vector = np.zeros((1, monitor.abstraction.n_states), dtype=np.float32)
    start = time.perf_counter()
    for step in range(sample_steps):
        if test_states[step] >= 0:
            vector[0, test_states[step]] = 1
        [tree.predict_proba(vector) for tree in forest.estimators_]
    per_step = (time.perf_counter() - start) / sample_steps
    naive = per_step * test.n_steps
    ROWS.append(
        (
            f"replay {test.n_episodes} episodes with per-tree bounds",
            f"naive loop {naive:.0f} s (timed on {sample_steps} steps, extrapolated to "
            f"{test.n_steps})",
            f"{fast:.2f} s",
            f"{naive / fast:,.0f}x (target >= 500x)",
        )
    )
    batched = best_of(lambda: batched_sklearn_replay(forest, test_states, test.offsets), 2)
    ROWS.append(
        (
            f"replay {test.n_episodes} episodes ({test.n_steps} steps) against batched sklearn",
            f"every step's prefix as a sparse row, predict_proba per tree: {batched:.2f} s",
            f"{fast:.2f} s",
            f"{batched / fast:,.1f}x (target >= 10x)",
        )
    )
    latencies = online_latencies(monitor, test)
    median = float(np.median(latencies))
    ROWS.append(
        (
            "online monitor step (presence, 100 trees)",
            f"naive per-tree sklearn call {per_step * 1e3:.1f} ms",
            f"median {median * 1e6:.1f} us, p99 {np.percentile(latencies, 99) * 1e6:.0f} us",
            f"{per_step / median:,.0f}x (target <= 50 us)",
        )
    )


def batched_sklearn_replay(forest, states: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """The plain batched way: one sparse row per step holding its prefix's abstract states,
    then predict_proba of every tree on all rows at once; returns P and sigma per step."""
    from scipy import sparse

    indptr, indices = [0], []
    for start, stop in zip(offsets[:-1], offsets[1:], strict=True):
        visited: list[int] = []
        known: set[int] = set()
        for state in states[start:stop].tolist():
            if state >= 0 and state not in known:
                known.add(state)
                visited.append(state)
            indices.append(np.array(visited, dtype=np.int64))
            indptr.append(indptr[-1] + len(visited))
    columns = np.concatenate(indices)
    rows = sparse.csr_matrix(
        (np.ones(len(columns), dtype=np.float32), columns, np.array(indptr)),
        shape=(len(states), forest.n_features_in_),
    )
    per_tree = np.stack([tree.predict_proba(rows)[:, 1] for tree in forest.estimators_], axis=1)
    return per_tree.mean(axis=1), per_tree.std(axis=1)


def level_search_corpus(episodes: int = 2200) -> Path:
    """A Cart-Pole training corpus of the shipped agent's seeds 0..N-1: SMARLA_BENCH_CORPUS
    (for 2,200 episodes), or recorded once (~1 min per 2,000 episodes)."""
    given = os.environ.get("SMARLA_BENCH_CORPUS")
    if given and episodes == 2200:
        return Path(given)
    folder = Path(os.environ["SMARLA_CACHE_DIR"]) / f"cartpole-{episodes}"
    if not folder.is_dir():
        from recorders.recorder import record

        record("cartpole", AGENTS / "cartpole.zip", episodes, 0, out_dir=folder, jobs=2)
    return folder


def bench_level_search() -> None:
    """The calibrated level search (issue 9: <= 3 min on 2,200 Cart-Pole episodes), against
    the paper's RQ4 search on the same corpus as the in-run baseline."""
    from smarla_logs.monitors.level_search import search_levels
    from smarla_logs.monitors.warning_level_search import search_warning_levels

    corpus = load_corpus([level_search_corpus()])
    start = time.perf_counter()
    search = search_warning_levels(corpus)
    calibrated = time.perf_counter() - start
    start = time.perf_counter()
    search_levels(corpus)
    paper = time.perf_counter() - start
    sizes = [t.n_states for t in search.trials]
    ROWS.append(
        (
            f"calibrated level search ({corpus.n_episodes} Cart-Pole episodes, "
            f"{len(sizes)} levels, {min(sizes)}-{max(sizes)} states)",
            f"paper RQ4 search {paper:.0f} s",
            f"{calibrated:.0f} s",
            f"{calibrated / paper:.2f}x RQ4 (target <= 180 s)",
        )
    )


def floor_fit(corpus) -> None:
    """The floor of any hybrid design (issue 26): one HistGradientBoostingClassifier with
    scikit-learn's defaults on every step's (Q-vector, t, Q-gap) of the same episodes."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    from smarla_logs.monitors.boosted.step_features import STEP, step_features

    rows = step_features(corpus.q_values, corpus.offsets, STEP)
    HistGradientBoostingClassifier(random_state=0).fit(rows, corpus.unsafe[corpus.step_episode])


def bench_train(sizes=(60, 800, 5000), repeat: int = 3) -> None:
    """The default `smarla train` (api.fit: design, level where needed, calibration) against
    the floor fit on the same episodes, alternated `repeat` times (best of each), on the first
    N episodes of a 5,000-episode Cart-Pole corpus; and its cost per episode, to see it grow
    no faster than linearly."""
    from smarla_logs import api

    corpus = load_corpus([level_search_corpus(max(sizes))])
    per_episode = {}
    for size in sizes:
        part = corpus.subset(range(size))
        fits, floors = [], []
        for _ in range(repeat):
            floors.append(best_of(lambda part=part: floor_fit(part), 1))
            fits.append(best_of(lambda part=part: api.fit(part), 1))
        fit, floor = min(fits), min(floors)
        per_episode[size] = fit / size
        design = api.fit(part).monitor
        what = getattr(design, "design", "smarla")
        ROWS.append(
            (
                f"default train, {size} Cart-Pole episodes ({part.n_steps} steps; chose {what})",
                f"floor fit {floor:.2f} s",
                f"{fit:.2f} s ({fit / size * 1000:.1f} ms per episode)",
                f"{fit / floor:.1f}x floor (target <= 15x)",
            )
        )
    growth = per_episode[max(sizes)] / per_episode[min(sizes)]
    ROWS.append(
        (
            "default train, growth with episodes",
            f"time per episode at {min(sizes)} episodes",
            f"at {max(sizes)}: {growth:.2f}x",
            "target <= 1x (no faster than linear)",
        )
    )


def bench_hybrid(train, test) -> None:
    """The hybrid's online step (issue 14: median <= 100 us) against the SMARLA online step
    in the same run, and its replay against per-step sklearn predict_proba calls."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    from smarla_logs.monitors.boosted.model import BoostedMonitor

    hybrid = BoostedMonitor.fit(train, d=0.34)
    smarla = SafetyMonitor.fit(train, d=0.34, trees=100)
    medians = {}
    for name, monitor in (("hybrid", hybrid), ("smarla", smarla)):
        latencies = online_latencies(monitor, test)
        medians[name] = (float(np.median(latencies)), float(np.percentile(latencies, 99)))
    ROWS.append(
        (
            f"hybrid online step ({hybrid.trees.n_trees} boosted trees)",
            f"SMARLA online step median {medians['smarla'][0] * 1e6:.1f} us",
            f"median {medians['hybrid'][0] * 1e6:.1f} us, p99 {medians['hybrid'][1] * 1e6:.0f} us",
            f"{medians['hybrid'][0] / medians['smarla'][0]:.1f}x SMARLA (target <= 100 us)",
        )
    )
    rows = hybrid.step_rows(test)
    fast = best_of(lambda: hybrid.risk_curves(test), repeat=2)
    model = HistGradientBoostingClassifier(max_iter=hybrid.trees.n_trees, max_depth=5)
    model.fit(rows[:5000], np.arange(5000) % 2 == 0)
    sample = 200
    start = time.perf_counter()
    for row in rows[:sample]:
        model.predict_proba(row[None, :])
    naive = (time.perf_counter() - start) / sample * len(rows)
    ROWS.append(
        (
            f"hybrid replay {test.n_episodes} episodes",
            f"per-step sklearn predict_proba {naive:.0f} s (timed on {sample} steps)",
            f"{fast:.2f} s",
            f"{naive / fast:,.0f}x",
        )
    )


def bench_default_replay(train, replayed, repeat: int = 3) -> None:
    """The default monitor's model pass (issue 36): `risk_curves` (step rows, the boosted
    trees by scikit-learn's compiled predictor, the rule's statistics) against sklearn's own
    `predict_proba` of a HistGradientBoostingClassifier with its defaults on the same steps'
    (Q-vector, t, Q-gap), one thread, alternated, best of `repeat`; the numpy walk the trees
    had before (the same P, bit for bit) for reference. Then `smarla replay` end to end
    against one process that reads and predicts (replay_cost.py)."""
    import pickle

    from replay_cost import end_to_end_row, floor_model
    from threadpoolctl import threadpool_limits

    from smarla_logs import api
    from smarla_logs.monitors.boosted.step_features import STEP, step_features

    monitor = api.fit(train).monitor
    folder = Path(tempfile.mkdtemp())
    model_path = floor_model(folder / "floor.pickle")
    with open(model_path, "rb") as stream:
        model = pickle.load(stream)
    rows = step_features(replayed.q_values, replayed.offsets, STEP)
    ours, theirs = [], []
    with threadpool_limits(1):
        for _ in range(repeat):
            theirs.append(best_of(lambda: model.predict_proba(rows), 1))
            ours.append(best_of(lambda: monitor.risk_curves(replayed), 1))
        walked = best_of(lambda: monitor.trees.walked_raw_scores(monitor.step_rows(replayed)), 1)
    fast, floor = min(ours), min(theirs)
    ROWS.append(
        (
            f"default monitor's risk_curves, {replayed.n_steps} steps ({monitor.design}, "
            f"{monitor.trees.n_trees} trees, depth {monitor.trees.max_depth}; one thread)",
            f"sklearn predict_proba ({model.n_iter_} trees) {floor:.2f} s",
            f"{fast:.2f} s (the numpy walk before: {walked:.2f} s)",
            f"{fast / floor:.2f}x predict_proba (target <= 1.5x)",
        )
    )
    path = folder / "default.npz"
    monitor.save(path)
    ROWS.append(end_to_end_row(path, model_path))


def main() -> None:
    only = {"ray": bench_ray, "recording": bench_recording, "train": bench_train}
    if sys.argv[1:] == ["replay"]:  # the default monitor's replay against its floors
        both = load_corpus([SAMPLES / "cartpole" / "test", SAMPLES / "cartpole" / "train"])
        bench_default_replay(load_corpus([SAMPLES / "cartpole" / "train"]), both)
        print_rows()
        return
    if sys.argv[1:] and sys.argv[1] in only:  # python benchmarks/run_all.py ray|recording
        only[sys.argv[1]]()
        print_rows()
        return
    bench_train()
    bench_level_search()
    train = load_corpus([SAMPLES / "cartpole" / "train"])
    # 1000 episodes to replay: the 300 test episodes and 700 training ones (the cost of a
    # replay does not depend on whether the monitor saw the episode).
    both = load_corpus([SAMPLES / "cartpole" / "test", SAMPLES / "cartpole" / "train"])
    bench_reader()
    bench_abstraction(train)
    bench_replay(train, both.subset(range(1000)))
    bench_hybrid(train, both.subset(range(1000)))
    bench_default_replay(train, both)
    bench_recording()
    bench_ray()
    print_rows()


def print_rows() -> None:
    print("| measure | baseline / size | result | ratio / target |")
    print("|---|---|---|---|")
    for row in ROWS:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
