"""The Ray backend on a local instance (2 CPUs, started and stopped here): the same logs byte
for byte, the same risk to 1e-12 and the same monitor as one process; a worker killed mid-shard
retried without an episode lost or doubled; Ctrl-C stops the run and every Ray process; URLs
through pyarrow's filesystems and fsspec's."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from smarla_logs import api
from smarla_logs.corpus import load_corpus
from smarla_logs.io import backends
from smarla_logs.io.staged_outputs import write_manifest
from smarla_logs.monitors import SmarlaParams, load_monitor
from smarla_logs.monitors.smarla.model import SafetyMonitor
from smarla_logs.pipeline.replay.by_file import read_risk

ray = pytest.importorskip("ray", reason='the Ray backend is tested with pip install -e ".[ray]"')
pytestmark = pytest.mark.slow

TESTS = Path(__file__).parent
REPO = TESTS.parent
SAMPLES = REPO / "sample_logs" / "cartpole"


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    marker = tmp_path_factory.mktemp("die-once") / "died"
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        # Workers import the flaky test case; the marker makes one of them die once.
        runtime_env={"env_vars": {"PYTHONPATH": str(TESTS), "SMARLA_TEST_DIE_ONCE": str(marker)}},
    )
    yield marker
    ray.shutdown()


def _record(tmp_path, name, case="cartpole", **options):
    from recorders.recorder import record

    return record(
        case,
        REPO / "recorders" / "shipped_agents" / "cartpole.zip",
        12,
        seed=40,
        out_dir=tmp_path / name,
        shard_size=4,
        scenes=False,
        **options,
    )


def test_ray_recording_writes_the_same_logs_byte_for_byte(local_ray, tmp_path):
    local = _record(tmp_path, "local")
    on_ray = _record(tmp_path, "ray", backend="ray")
    assert [Path(p).name for p in on_ray] == [p.name for p in local]
    for mine, theirs in zip(local, on_ray, strict=True):
        assert Path(theirs).read_bytes() == mine.read_bytes()


def test_a_worker_killed_mid_shard_is_retried_without_lost_or_doubled_episodes(local_ray, tmp_path):
    assert not local_ray.exists()
    files = _record(tmp_path, "flaky", case="flaky_case:CASE", backend="ray")
    assert local_ray.exists(), "no worker died: the test proved nothing"
    corpus = load_corpus(files, use_cache=False)
    assert sorted(corpus.episode_id.tolist()) == list(range(40, 52))
    assert not corpus.lost()
    # The same episodes as a run in which nothing died (the marker is there now).
    again = _record(tmp_path, "again", case="flaky_case:CASE")
    for mine, theirs in zip(again, files, strict=True):
        assert Path(theirs).read_bytes() == mine.read_bytes()


def test_ray_replay_partitions_equal_the_one_process_replay(local_ray, tmp_path):
    monitor = SafetyMonitor.fit(load_corpus([SAMPLES / "train"]), d=0.5, trees=20)
    logs = [SAMPLES / "test", SAMPLES / "train"]
    here = api.replay(monitor, logs, allow_training_episodes=True)  # train/ on purpose
    stale = tmp_path / "out" / "risk" / "00007-from-an-earlier-run.parquet"
    stale.parent.mkdir(parents=True)
    here.risk.head(3).to_parquet(stale)
    write_manifest(tmp_path / "out", "replay")  # an earlier replay's: its manifest lists it
    with backends.opened("ray") as backend:
        assert backend.name == "ray" and backend.cpus == 2
        # Inputs and outputs through pyarrow's filesystem, as s3:// or gs:// would go.
        urls = [f"file://{path}" for path in logs]
        there = api.replay(
            monitor, urls, f"file://{tmp_path}/out", partitioned=True, allow_training_episodes=True,
            overwrite=True,  # the earlier run's partition: refused without it, removed with it
        )  # fmt: skip
    assert len(there.partitions) == 3 and there.steps == len(here.risk)
    assert there.training_episodes == here.training_episodes == 800  # train/'s, found by file
    assert (
        there.decisions["training_episode"].tolist() == here.decisions["training_episode"].tolist()
    )
    assert not stale.exists()
    risk = read_risk(tmp_path / "out")
    assert list(risk.columns) == list(here.risk.columns)
    pd.testing.assert_frame_equal(risk, here.risk, check_exact=False, rtol=0, atol=1e-12)
    decisions = pd.read_csv(tmp_path / "out" / "decisions.csv")
    assert decisions["episode_id"].tolist() == here.decisions["episode_id"].tolist()
    for column in ("alarm", "alarm_upper", "length", "unsafe"):
        assert decisions[column].fillna(-1).tolist() == here.decisions[column].fillna(-1).tolist()
    pd.testing.assert_frame_equal(there.summary, here.summary)


def test_ray_training_fits_the_same_monitor(local_ray, tmp_path):
    corpus = load_corpus([SAMPLES / "train"])
    assert len(corpus.files) == 2  # the vocabulary really is a unique over two files
    here = SafetyMonitor.fit(corpus, d=0.5, trees=30, seed=3)
    with backends.opened("ray"):
        there = SafetyMonitor.fit(load_corpus([SAMPLES / "train"]), d=0.5, trees=30, seed=3)
    np.testing.assert_array_equal(there.abstraction.vocabulary, here.abstraction.vocabulary)
    for name, array in here.ensemble.to_arrays().items():
        np.testing.assert_array_equal(there.ensemble.to_arrays()[name], array, err_msg=name)
    assert there.info.alarm_rule == here.info.alarm_rule
    here.save(tmp_path / "here.npz")
    there.save(tmp_path / "there.npz")
    assert type(load_monitor(tmp_path / "there.npz")) is SafetyMonitor


def test_logs_over_the_budget_are_sampled_in_the_ray_tasks_as_here(local_ray):
    """Issue 50: each file's task keeps its share of the sample where it runs; the sample is
    the one drawn in one process."""
    budget = load_corpus([SAMPLES / "train"]).n_steps // 3
    here = load_corpus([SAMPLES / "train"], max_steps=budget, seed=1)
    with backends.opened("ray"):
        there = load_corpus([SAMPLES / "train"], max_steps=budget, seed=1)
    assert here.sample is not None and there.sample == here.sample
    np.testing.assert_array_equal(there.episode_id, here.episode_id)
    np.testing.assert_array_equal(there.q_values, here.q_values)


def test_ctrl_c_stops_a_ray_recording_and_every_ray_process(tmp_path):
    out = tmp_path / "logs"
    command = [sys.executable, "-m", "smarla_logs.cli", "record", "cartpole", "--episodes"]
    # Far more than can run before the interrupt: it is stopped, never finished.
    command += ["20000", "--shard-size", "1000", "--no-scene", "--backend", "ray", "--jobs", "2"]
    run = subprocess.Popen(
        [*command, "--out", str(out)],
        start_new_session=True,
        # As a terminal's foreground command: a test run started in the background (`cmd &`
        # in a script) passes SIGINT down ignored, and the recording would never see Ctrl-C.
        preexec_fn=_sigint_default,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    started = time.monotonic()
    while not (out.is_dir() and any(out.glob("*.mcap"))):
        assert run.poll() is None, run.communicate()[1][-2000:]
        assert time.monotonic() - started < 120, "recording never started"
        time.sleep(0.2)
    time.sleep(0.2)
    os.killpg(run.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole group
    _, stderr = run.communicate(timeout=60)
    assert run.returncode != 0, "the recording finished before the interrupt reached it"
    assert run.returncode == 130, stderr[-2000:]
    assert "Traceback" not in stderr and "StackTrace" not in stderr, stderr[-2000:]
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and _session_processes(run.pid):
        time.sleep(0.5)
    assert not _session_processes(run.pid)


def _sigint_default() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _session_processes(session: int) -> list[str]:
    rows = subprocess.run(
        ["ps", "-eo", "sid=,stat=,args="], capture_output=True, text=True, check=True
    ).stdout.splitlines()
    return [r for r in rows if r.split()[0] == str(session) and not r.split()[1].startswith("Z")]


def test_urls_through_fsspec_fetch_and_write(tmp_path):
    """memory:// is fsspec's, unknown to pyarrow: the remote path (fetch into the cache, write
    by copy) without a network."""
    fsspec = pytest.importorskip("fsspec")
    memory = fsspec.filesystem("memory")
    for log in sorted((SAMPLES / "test").glob("*.mcap")):
        memory.pipe(f"/smarla-test/logs/{log.name}", log.read_bytes())
    monitor = SafetyMonitor.fit(load_corpus([SAMPLES / "train"]), d=0.5, trees=10)
    here = api.replay(monitor, [SAMPLES / "test"])
    there = api.replay(
        monitor,
        ["memory://smarla-test/logs"],
        "memory://smarla-test/out",
        partitioned=True,
        backend=backends.InProcess(),
    )
    assert there.decisions["file"].str.startswith("memory://").all()
    risk = pd.read_parquet(memory.open(f"/smarla-test/out/{there.partitions[0]}"))
    pd.testing.assert_frame_equal(risk, here.risk, check_exact=False, rtol=0, atol=1e-12)
    with pytest.raises(Exception, match="no such file or folder"):
        api.replay(monitor, ["memory://smarla-test/nothing"], tmp_path, partitioned=True)


def test_without_a_backend_nothing_imports_ray(tmp_path):
    monitor = tmp_path / "m.npz"
    code = (
        "import sys; from smarla_logs.cli import main\n"
        "for argv in (['train', sys.argv[1], '--model', 'smarla', '--d', '0.5', '--trees', '5',"
        " '--out', sys.argv[2]], ['replay', sys.argv[2], sys.argv[1], '--out', sys.argv[3],"
        " '--allow-training-episodes']):\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit as exit:\n"
        "        assert not exit.code, exit.code\n"
        "assert 'ray' not in sys.modules, 'ray was imported'\n"
    )
    arguments = [str(SAMPLES / "test"), str(monitor), str(tmp_path / "replay")]
    subprocess.run([sys.executable, "-c", code, *arguments], check=True, capture_output=True)
    assert (tmp_path / "replay" / "risk.parquet").is_file()


def test_recording_to_a_url_stages_each_shard_and_copies_it_up(tmp_path):
    from recorders.recorder import record
    from smarla_logs.base.errors import OutputError

    fsspec = pytest.importorskip("fsspec")
    url = "memory://smarla-test/recorded"
    agent = REPO / "recorders" / "shipped_agents" / "cartpole.zip"
    written = record("cartpole", agent, 6, 7, out_dir=url, shard_size=4, scenes=False)
    assert written == [f"{url}/cartpole-seed7-000.mcap", f"{url}/cartpole-seed7-001.mcap"]
    here = record("cartpole", agent, 6, 7, out_dir=tmp_path / "here", shard_size=4, scenes=False)
    memory = fsspec.filesystem("memory")
    for remote, local in zip(written, here, strict=True):
        assert memory.cat(remote.removeprefix("memory://")) == local.read_bytes()
    assert sorted(load_corpus([url]).episode_id.tolist()) == list(range(7, 13))
    with pytest.raises(OutputError, match="already exists"):
        record("cartpole", agent, 6, 7, out_dir=url, shard_size=4, scenes=False)


@pytest.mark.parametrize("backend", ["ray", "processes"])
def test_level_search_trials_as_tasks_choose_as_one_process(local_ray, backend):
    from dataclasses import asdict

    from smarla_logs.monitors.warning_level_search import search_warning_levels

    corpus = load_corpus([SAMPLES / "train"])
    corpus = corpus.subset(range(0, corpus.n_episodes, 2))  # both files, half the episodes
    here = search_warning_levels(corpus, SmarlaParams(trees=5))
    with backends.opened(backend, jobs=2):
        there = search_warning_levels(corpus, SmarlaParams(trees=5))
    assert len(there.trials) == len(here.trials) >= 7
    assert [asdict(t) for t in there.trials] == [asdict(t) for t in here.trials]
    assert there.chosen_d == here.chosen_d
