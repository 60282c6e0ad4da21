"""The fault suite: damaged logs, faulty recordings, untrusted monitor files.

Every test states its row of docs/reliability.md (tests/fault_doc.py) and fails when the
document's row is stale; `python tools/reliability_doc.py` rewrites the document. Hypothesis runs
derandomised, so the cases are the same on every run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from fault_doc import document_row
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from synthetic import record_spans, write_log, write_messages

from smarla_logs.corpus import load_corpus
from smarla_logs.errors import CorpusError, LogFormatError, MonitorError, RecordingError
from smarla_logs.logformat import read_log
from smarla_logs.logformat.schema import (
    TOPIC_EPISODE_END,
    TOPIC_EPISODE_START,
    TOPIC_STEP,
    EpisodeEnd,
    EpisodeStart,
    Step,
)

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "reliability.md"
EPISODES = [(100 + i, 3 + (i % 4), i % 3 == 0) for i in range(8)]
FUZZ = settings(
    derandomize=True,
    database=None,
    deadline=None,
    max_examples=1500,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> tuple[bytes, dict]:
    path = write_log(tmp_path_factory.mktemp("base") / "base.mcap", EPISODES)
    _, columns, report = read_log(path)
    assert report.intact
    return path.read_bytes(), episodes_of(columns)


def episodes_of(columns) -> dict[int, tuple]:
    """episode id -> everything stored about it, for exact comparison."""
    out = {}
    for i, eid in enumerate(columns.episode_id.tolist()):
        part = slice(columns.offsets[i], columns.offsets[i + 1])
        out[eid] = (
            columns.states[part].tobytes(),
            columns.q_values[part].tobytes(),
            columns.actions[part].tobytes(),
            columns.rewards[part].tobytes(),
            bool(columns.unsafe[i]),
            str(columns.termination[i]),
            columns.final_state[i].tobytes(),
            int(columns.seed[i]),
        )
    return out


class Tally:
    def __init__(self) -> None:
        self.errors = self.whole = self.partial = 0
        self.lost_reported = 0

    def check(self, data: bytes, original: dict, folder: Path) -> None:
        """The invariant: a clear error, or only exact original episodes, and a report that says
        the file is not intact whenever anything is missing."""
        path = folder / "case.mcap"
        path.write_bytes(data)
        try:
            _, columns, report = read_log(path)
        except LogFormatError:
            self.errors += 1
            return
        got = episodes_of(columns)
        for eid, content in got.items():
            assert eid in original and content == original[eid], f"episode {eid} altered"
        if len(got) == len(original):
            self.whole += 1
        else:
            assert not report.intact, "episodes missing but the report says intact"
            self.partial += 1
            self.lost_reported += len(report.lost)

    def outcome(self) -> str:
        # The split between the three outcomes depends on hypothesis' example order, which
        # varies with the tests run before; the document states the invariant, the test log
        # prints the split.
        print(f"{self.errors} errors, {self.whole} whole, {self.partial} partial")
        assert self.errors and self.whole and self.partial, "the fuzzing missed an outcome"
        return (
            "each: a one-line error (nothing readable), or every episode intact, or a "
            "partial recovery flagged as damaged; all three seen"
        )


def fuzz(base, folder: Path, strategy, damage) -> Tally:
    """Runs FUZZ.max_examples generated damages of the base log through the invariant."""
    data, original = base
    tally = Tally()

    @FUZZ
    @given(strategy)
    def one(argument) -> None:
        tally.check(damage(data, argument), original, folder)

    one()
    assert tally.errors + tally.whole + tally.partial == FUZZ.max_examples
    return tally


def cut(data: bytes, fraction: float) -> bytes:
    return data[: int(len(data) * fraction)]


def flip(data: bytes, flips: list[tuple[float, int]]) -> bytes:
    damaged = bytearray(data)
    for where, bit in flips:
        damaged[min(int(where * len(data)), len(data) - 1)] ^= 1 << bit
    return bytes(damaged)


def test_fuzz_rows(base, tmp_path) -> None:
    cuts = fuzz(base, tmp_path, st.floats(0, 1), cut)
    flips = st.lists(st.tuples(st.floats(0, 1), st.integers(0, 7)), min_size=1, max_size=4)
    flipped = fuzz(base, tmp_path, flips, flip)
    document_row(
        "log cut at a random byte offset",
        f"{FUZZ.max_examples} generated",
        cuts.outcome(),
        "the episodes after the cut; never a partial one returned",
    )
    document_row(
        "1-4 random bit flips",
        f"{FUZZ.max_examples} generated",
        flipped.outcome(),
        "the episodes of a chunk whose CRC fails; nothing altered is returned",
    )


def chunks_of(data: bytes) -> list[tuple[int, int]]:
    return [(start, end) for opcode, start, end in record_spans(data) if opcode == 0x06]


def test_duplicated_and_reordered_chunks(base, tmp_path) -> None:
    data, original = base
    chunks = chunks_of(data)
    cases = 0
    for i, (start, end) in enumerate(chunks):
        duplicated = data[:end] + data[start:end] + data[end:]
        path = tmp_path / "dup.mcap"
        path.write_bytes(duplicated)
        _, columns, report = read_log(path)
        assert episodes_of(columns) == original and "duplicate chunk skipped" in report.problems
        cases += 1
        if i + 1 < len(chunks):
            (a0, a1), (b0, b1) = chunks[i], chunks[i + 1]
            swapped = data[:a0] + data[b0:b1] + data[a1:b0] + data[a0:a1] + data[b1:]
            path.write_bytes(swapped)
            assert episodes_of(read_log(path)[1]) == original
            cases += 1
    document_row(
        "a chunk duplicated, or two chunks swapped",
        f"{cases} (every chunk)",
        "duplicates skipped and reported; order does not matter",
        "nothing",
    )


def test_malformed_episodes_are_dropped_with_a_reason(tmp_path) -> None:
    def step(eid, t, n_q=2, action=0):
        return (
            TOPIC_STEP,
            Step(
                episode_id=eid,
                t=t,
                state=[0.0, 1.0, 2.0],
                action=action,
                q_values=[1.0] * n_q,
                reward=1.0,
            ),
        )

    def end(eid, length, unsafe=False):
        return (
            TOPIC_EPISODE_END,
            EpisodeEnd(
                episode_id=eid,
                length=length,
                unsafe=unsafe,
                termination="time_limit",
                seed=eid,
                final_state=[0.0, 0.0, 0.0],
            ),
        )

    good = [step(1, 0), step(1, 1), end(1, 2)]
    cases = {
        "an episode without its end record": (
            [*good, (TOPIC_EPISODE_START, EpisodeStart(episode_id=2, seed=2)), step(2, 0)],
            "no end record",
        ),
        "an end record without steps": ([*good, end(3, 4)], "file holds 0"),
        "steps with the wrong Q-vector length": (
            [*good, step(4, 0, n_q=3), step(4, 1), end(4, 2)],
            "Q-value vector",
        ),
        "a step index missing, another repeated": (
            [*good, step(5, 0), step(5, 0, action=1), end(5, 2)],
            "not 0..n-1",
        ),
        "one episode id with two conflicting end records": (
            [*good, step(6, 0), end(6, 1), end(6, 1, unsafe=True)],
            "2 end records",
        ),
    }
    for fault, (messages, reason) in cases.items():
        _, columns, report = read_log(write_messages(tmp_path / "m.mcap", messages))
        assert columns.episode_id.tolist() == [1]
        assert len(report.lost) == 1 and reason in report.lost[0].reason, report.lost
        document_row(
            fault,
            "1",
            f'dropped, reported: "{report.lost[0].reason}"',
            f"that episode (steps found: {report.lost[0].steps_found})",
        )


def test_corpus_level_faults(tmp_path) -> None:
    a = write_log(tmp_path / "a.mcap", [(1, 3, False), (2, 3, True)])
    b = write_log(tmp_path / "b.mcap", [(2, 4, False)])
    with pytest.raises(CorpusError, match="episode 2 also appears in"):
        load_corpus([a, b])
    document_row(
        "duplicate episode ids across files",
        "1",
        "one-line error naming both files",
        "nothing (nothing is read)",
    )
    other_case = write_log(tmp_path / "c.mcap", [(9, 3, False)], case="othercase")
    with pytest.raises(CorpusError, match="case 'othercase' differs"):
        load_corpus([a, other_case])
    other_agent = write_log(tmp_path / "d.mcap", [(8, 3, False)], agent_sha256="f" * 64)
    with pytest.raises(CorpusError, match="a monitor is specific to one agent"):
        load_corpus([a, other_agent])
    document_row(
        "a corpus mixing cases, or agents",
        "2",
        "one-line error naming the files",
        "nothing (nothing is read)",
    )


# -- recording under faults ------------------------------------------------------------------
KILL_SCRIPT = """
import sys, time
from pathlib import Path
from recorders.agents import CallableAgent, load_agent
from recorders.recorder import record
inner = load_agent(sys.argv[1])
state = {"episode": 0, "t": 0}
def q(obs):
    # Hang inside episode 3 (episodes 0..2 are finished), after telling the test to kill us.
    if state["episode"] == 3 and state["t"] == 50:
        Path(sys.argv[3]).write_text("ready")
        time.sleep(600)
    state["t"] += 1
    return inner.q_values(obs)
def on_episode(unsafe):
    state["episode"] += 1
    state["t"] = 0
record("cartpole", CallableAgent(q, inner.n_actions, name="hanging"), 10, 0, sys.argv[2],
       on_episode=on_episode)
"""


@pytest.mark.slow
def test_sigkill_mid_recording_keeps_finished_episodes(tmp_path, cartpole_agent) -> None:
    from recorders.recorder import record

    marker, script = tmp_path / "ready", tmp_path / "hang.py"
    script.write_text(KILL_SCRIPT)
    process = subprocess.Popen(
        [sys.executable, str(script), str(cartpole_agent), str(tmp_path / "killed"), str(marker)],
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    deadline = time.time() + 120
    while not marker.exists():
        assert process.poll() is None, "recording exited before reaching the kill point"
        assert time.time() < deadline
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    (killed,) = (tmp_path / "killed").glob("*.mcap")
    _, columns, report = read_log(killed)
    (clean,) = record("cartpole", cartpole_agent, 3, 0, tmp_path / "clean")
    assert episodes_of(columns) == episodes_of(read_log(clean)[1])
    assert [lost.episode_id for lost in report.lost] == [3] and not report.footer_found
    document_row(
        "recording killed with SIGKILL mid-episode",
        "1",
        "finished episodes byte-identical to a clean recording; the open one reported",
        "the episode in flight (id 3)",
    )


class FullDisk:
    """A file that accepts `budget` bytes, then fails like a full disk."""

    def __init__(self, path, budget: int):
        self._file = open(path, "wb")  # noqa: SIM115
        self._left = budget

    def write(self, data) -> int:
        if len(data) > self._left:
            self._file.write(bytes(data[: self._left]))
            self._left = 0
            raise OSError(28, "No space left on device")
        self._left -= len(data)
        return self._file.write(data)

    def __getattr__(self, name):
        return getattr(self._file, name)


@pytest.mark.slow
def test_disk_full_while_recording(tmp_path, cartpole_agent, monkeypatch) -> None:
    import smarla_logs.logformat.writer as writer_module
    from recorders.recorder import record

    (reference,) = record("cartpole", cartpole_agent, 6, 0, tmp_path / "ref")
    expected = episodes_of(read_log(reference)[1])
    budget = reference.stat().st_size // 2
    monkeypatch.setattr(
        writer_module, "open", lambda path, mode: FullDisk(path, budget), raising=False
    )
    with pytest.raises(RecordingError, match="No space left on device"):
        record("cartpole", cartpole_agent, 6, 0, tmp_path / "full")
    monkeypatch.undo()
    (full,) = (tmp_path / "full").glob("*.mcap")
    _, columns, report = read_log(full)
    got = episodes_of(columns)
    assert 0 < len(got) < 6 and all(expected[e] == c for e, c in got.items())
    assert not report.intact
    document_row(
        "disk full (ENOSPC) while recording",
        "1",
        f"one-line error; {len(got)} of 6 episodes written before it stay intact",
        "the episodes not yet written",
    )


@pytest.mark.slow
def test_agent_returning_nan(tmp_path, cartpole_agent) -> None:
    from recorders.agents import CallableAgent, load_agent
    from recorders.recorder import record

    inner = load_agent(cartpole_agent)
    calls = {"n": 0}

    def q(obs):
        calls["n"] += 1
        values = inner.q_values(obs)
        return values * np.nan if calls["n"] > 450 else values

    with pytest.raises(RecordingError, match="non-finite Q-values"):
        record("cartpole", CallableAgent(q, 2), 5, 0, tmp_path)
    (path,) = tmp_path.glob("*.mcap")
    _, columns, report = read_log(path)
    assert len(columns.episode_id) >= 2 and np.isfinite(columns.q_values).all()
    document_row(
        "agent returns NaN Q-values",
        "1",
        f"one-line error naming the step; {len(columns.episode_id)} finished episodes "
        "intact, no NaN written",
        "the episode with the NaN",
    )


# -- untrusted monitor files -----------------------------------------------------------------
@pytest.fixture(scope="module")
def monitor_file(tmp_path_factory) -> Path:
    from smarla_logs.monitor import SafetyMonitor

    corpus = load_corpus(
        [
            write_log(
                tmp_path_factory.mktemp("m") / "t.mcap", [(i, 4, i % 2 == 0) for i in range(20)]
            )
        ]
    )
    path = tmp_path_factory.mktemp("m") / "monitor.npz"
    SafetyMonitor.fit(corpus, 2.0, n_trees=5, holdout=0).save(path)
    return path


def test_monitor_file_with_a_pickle_payload_is_refused(tmp_path, monitor_file) -> None:
    import io
    import zipfile

    from smarla_logs.monitor import SafetyMonitor

    marker = tmp_path / "code-ran"

    class Payload:
        def __reduce__(self):
            return (Path.write_text, (marker, "owned"))

    with np.load(monitor_file) as data:
        arrays = {name: data[name] for name in data.files}
    evil = tmp_path / "evil.npz"
    with zipfile.ZipFile(evil, "w") as archive:
        for name, array in arrays.items():
            buffer = io.BytesIO()
            if name == "vocabulary":  # the payload in place of a real array
                np.save(buffer, np.array([Payload()], dtype=object), allow_pickle=True)
            else:
                np.save(buffer, array)
            archive.writestr(f"{name}.npy", buffer.getvalue())
    with pytest.raises(MonitorError, match="not a smarla monitor file"):
        SafetyMonitor.load(evil)
    assert not marker.exists()
    document_row(
        "monitor file carrying a pickle payload (object array in the npz)",
        "1",
        "refused before any unpickling (allow_pickle=False); the payload never runs",
        "-",
    )


@pytest.mark.parametrize("edit", ["vocabulary", "threshold", "header d", "truncated", "junk"])
def test_edited_or_damaged_monitor_file(tmp_path, monitor_file, edit) -> None:
    import json

    from smarla_logs.monitor import SafetyMonitor

    with np.load(monitor_file) as data:
        arrays = {name: data[name] for name in data.files}
    target = tmp_path / "edited.npz"
    if edit == "vocabulary":
        arrays["vocabulary"][0, 0] += 1
    elif edit == "threshold":
        nodes = arrays["tree0_nodes"].copy()
        nodes["threshold"][0] += 0.25
        arrays["tree0_nodes"] = nodes
    elif edit == "header d":
        header = json.loads(str(arrays["header"]))
        header["info"]["d"] *= 2
        arrays["header"] = np.array(json.dumps(header))
    if edit == "truncated":
        target.write_bytes(monitor_file.read_bytes()[:500])
    elif edit == "junk":
        target.write_bytes(b"not a monitor " * 150)
    else:
        np.savez(target, **arrays)
    with pytest.raises(MonitorError) as caught:
        SafetyMonitor.load(target)
    message = str(caught.value)
    if edit in ("vocabulary", "threshold", "header d"):
        assert "checksum mismatch" in message
    document_row(
        f"monitor file {'edited: ' + edit if edit not in ('truncated', 'junk') else edit}",
        "1",
        f'refused: "{message.split(": ", 1)[1][:70]}"',
        "-",
    )
