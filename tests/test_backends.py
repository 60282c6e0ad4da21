"""Replay by file on local processes (--jobs): the same rows as one process, and a damaged log
among many stops the run with one line naming it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from smarla_logs import api
from smarla_logs.corpus import load_corpus
from smarla_logs.io import backends
from smarla_logs.monitors.smarla.model import SafetyMonitor
from smarla_logs.pipeline.replay.by_file import read_risk

pytestmark = pytest.mark.slow  # spawns worker processes

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs" / "cartpole"


@pytest.fixture(scope="module")
def monitor_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("monitor") / "m.npz"
    SafetyMonitor.fit(load_corpus([SAMPLES / "train"]), d=0.5, trees=10).save(path)
    return path


def test_replay_on_local_processes_equals_one_process(monitor_file, tmp_path):
    logs = [SAMPLES / "test", SAMPLES / "train"]
    here = api.replay(monitor_file, logs, allow_training_episodes=True)  # train/ too
    with backends.opened("processes", jobs=2):
        there = api.replay(
            monitor_file, logs, tmp_path / "out", partitioned=True, allow_training_episodes=True
        )
    pd.testing.assert_frame_equal(
        read_risk(tmp_path / "out"), here.risk, check_exact=False, rtol=0, atol=1e-12
    )
    pd.testing.assert_frame_equal(there.decisions, here.decisions)


def test_a_damaged_log_among_many_stops_the_replay_with_one_line(monitor_file, tmp_path):
    logs = tmp_path / "logs"
    shutil.copytree(SAMPLES / "train", logs)
    (logs / "zz-broken.mcap").write_bytes(b"not a log at all")
    run = subprocess.run(
        [sys.executable, "-m", "smarla_logs.cli", "replay", str(monitor_file), str(logs)]
        + ["--out", str(tmp_path / "out"), "--jobs", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 1, run.stderr
    lines = run.stderr.strip().splitlines()
    assert lines == [f"error: {logs / 'zz-broken.mcap'}: not an MCAP file (bad magic bytes)"]


def openmp_threads(_item) -> list[int]:
    """In a worker: the OpenMP thread pools' sizes (gradient boosting's trees use them)."""
    import sklearn.ensemble  # noqa: F401
    from threadpoolctl import threadpool_info

    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "openmp"]


def test_local_workers_share_the_cpus_among_their_native_threads():
    """Two workers on N CPUs start N/2 OpenMP threads each, not N each (oversubscribed
    spinning threads made two hybrid fits side by side several times slower)."""
    sizes = backends.Processes(jobs=2).map(openmp_threads, [0, 1])
    expected = max(1, backends.usable_cpus() // 2)
    assert all(size and set(size) == {expected} for size in sizes), sizes


def _told(value: int) -> tuple[int, bool]:
    return value, backends.notify(value * 10)


@pytest.mark.parametrize("make", [backends.InProcess, lambda: backends.Processes(2)])
def test_a_tasks_notices_reach_the_caller_as_they_happen(make) -> None:
    heard = []
    results = make().map(_told, [1, 2, 3], on_notice=heard.append)
    assert results == [(1, True), (2, True), (3, True)] and sorted(heard) == [10, 20, 30]
    assert make().map(_told, [4]) == [(4, False)]  # no one listening: the task is told so
