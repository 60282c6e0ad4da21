"""The fault suite: damaged logs, faulty recordings, untrusted monitor files.

Every test states its row of docs/reliability.md (tests/fault_doc.py) and fails when the
document's row is stale; `python tools/reliability_doc.py` rewrites the document. Hypothesis runs
derandomised, so the cases are the same on every run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fault_doc import document_row
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from synthetic import (
    end_message,
    record_spans,
    start_message,
    step_message,
    write_log,
    write_messages,
)

from smarla_logs.base.errors import (
    CorpusError,
    LogFormatError,
    MonitorError,
    OutputError,
    RecordingError,
)
from smarla_logs.corpus import load_corpus
from smarla_logs.io.atomic import LOCK_NAME
from smarla_logs.logformat import read_log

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
        self.lost_reported = self.uncounted = self.unlisted = 0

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
            return
        assert not report.intact, "episodes missing but the report says intact"
        self.partial += 1
        self.lost_reported += len(report.lost)
        missing = set(original) - set(got)
        named = {lost.episode_id for lost in report.lost}
        unnamed = sum(lost.episode_id is None for lost in report.lost)
        if report.counted:  # the summary's counts vouch for the list: nothing may be silent
            assert len(missing - named) <= unnamed, (
                f"episodes {sorted(missing - named)} lost without being listed"
            )
        else:  # no counts survive (a cut file): an unlisted loss must come with the reason
            self.uncounted += 1
            self.unlisted += len(missing - named)
            assert not missing - named or report.problems, "episodes lost without a word"

    def outcome(self) -> str:
        # The split between the three outcomes depends on hypothesis' example order, which
        # varies with the tests run before; the document states the invariant, the test log
        # prints the split.
        print(
            f"{self.errors} errors, {self.whole} whole, {self.partial} partial "
            f"({self.uncounted} without summary counts, {self.unlisted} episodes unlisted there)"
        )
        assert self.errors and self.whole and self.partial, "the fuzzing missed an outcome"
        return (
            "each: a one-line error (nothing readable), or every episode intact, or a "
            "partial recovery flagged as damaged; all three seen; whenever the file's summary "
            "survives, every missing episode is listed as lost"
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
        "the episodes after the cut: nothing left in the file counts them, and the report "
        "says where it ends; never a partial one returned",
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


def reencode(source: Path, target: Path, **writer_options) -> Path:
    """The same schemas, channels, messages and metadata through the plain mcap writer."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(source, "rb") as stream, open(target, "wb") as out:
        reader = make_reader(stream)
        writer = Writer(out, **writer_options)
        writer.start(profile="", library="another writer")
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id]
                )
            writer.add_message(
                channels[channel.id], message.log_time, message.data, message.publish_time
            )
        writer.finish()
    return target


def base_log(tmp_path: Path, base) -> Path:
    path = tmp_path / "base.mcap"
    path.write_bytes(base[0])
    return path


def test_files_from_another_writer(base, tmp_path) -> None:
    from mcap.writer import CompressionType

    data, original = base
    source = base_log(tmp_path, base)
    variants = {
        "lz4": {"compression": CompressionType.LZ4},
        "uncompressed": {"compression": CompressionType.NONE},
        "unchunked": {"use_chunking": False},
    }
    for name, options in variants.items():
        _, columns, report = read_log(reencode(source, tmp_path / f"{name}.mcap", **options))
        assert episodes_of(columns) == original and report.intact, (name, report)
    document_row(
        "a log re-encoded by the plain `mcap` writer: lz4, uncompressed, unchunked",
        "3",
        "every episode read, intact",
        "nothing",
    )
    crcless = reencode(source, tmp_path / "nocrc.mcap", enable_crcs=False)
    _, columns, report = read_log(crcless)
    assert episodes_of(columns) == original
    assert report.unverified_chunks and not report.intact, report
    document_row(
        "chunks without a CRC (CRC 0, allowed by the spec)",
        "1",
        f"every episode read; reported as {report.unverified_chunks} unverified chunks, "
        "not intact (a flipped bit there cannot be detected)",
        "nothing",
    )


def chunk_record(body_fields: tuple, compression: str, payload: bytes) -> bytes:
    start, end, size, crc = body_fields
    name = compression.encode()
    body = (
        struct.pack("<QQQII", start, end, size, crc, len(name))
        + name
        + struct.pack("<Q", len(payload))
        + payload
    )
    return struct.pack("<BQ", 0x06, len(body)) + body


def test_damage_the_summary_or_a_resync_recovers(base, tmp_path) -> None:
    data, original = base
    chunks = chunks_of(data)
    episode_chunk = chunks[3]  # steps and end of episode 101 (chunk 2 holds its start)
    # A bit flipped high in the chunk's length field: the walk cannot step over it.
    damaged = bytearray(data)
    damaged[episode_chunk[0] + 8] ^= 0x40
    path = tmp_path / "length.mcap"
    path.write_bytes(bytes(damaged))
    _, columns, report = read_log(path)
    assert set(episodes_of(columns)) == set(original) - {101}
    assert [lost.episode_id for lost in report.lost] == [101] and report.counted
    document_row(
        "a bit flipped in a chunk's length field",
        "1",
        "reading resumes at the next chunk; the rest read through the summary",
        f'the episode in that chunk (id 101), listed: "{report.lost[0].reason}"',
    )
    # Both chunks of episode 101 zeroed: no record names it, the summary still counts it.
    zeroed = bytearray(data)
    for start, end in chunks[2:4]:
        zeroed[start:end] = bytes(end - start)
    path.write_bytes(bytes(zeroed))
    _, columns, report = read_log(path)
    assert set(episodes_of(columns)) == set(original) - {101}
    assert [lost.episode_id for lost in report.lost] == [None]
    document_row(
        "every record of an episode zeroed",
        "1",
        "the summary's message counts show it: listed as lost without an id",
        f'one episode, listed: "{report.lost[0].reason}"',
    )


def test_killed_recording_with_its_first_chunk_damaged(tmp_path) -> None:
    path = write_log(tmp_path / "killed.mcap", EPISODES, finish=False)
    data = bytearray(path.read_bytes())
    start, end = chunks_of(bytes(data))[1]  # episode 100's steps and end
    data[start + 20 : end - 4] = bytes(end - start - 24)
    path.write_bytes(bytes(data))
    _, columns, report = read_log(path)
    assert sorted(columns.episode_id.tolist()) == [eid for eid, _, _ in EPISODES[1:]]
    assert [lost.episode_id for lost in report.lost] == [100]
    document_row(
        "a killed recording (no summary) whose first episode's chunk is damaged",
        "1",
        f"the other {len(EPISODES) - 1} of {len(EPISODES)} episodes read",
        "episode 100, listed (its start record survives)",
    )


BOMB_SCRIPT = """
import sys
from forge_monitors import peak_memory_mib
from smarla_logs.logformat import read_log
_, columns, report = read_log(sys.argv[1])
print(len(columns.episode_id), peak_memory_mib(), *[lost.episode_id for lost in report.lost])
print(report.problems[0])
"""


def test_decompression_bombs_stay_small(base, tmp_path) -> None:
    import zstandard

    data, _ = base
    start, end = chunks_of(data)[1]
    zeros = zstandard.ZstdCompressor().compress(bytes(1 << 30))  # 1 GiB of zeros, ~32 KiB
    outcomes = []
    for declared in (1024, 100 << 30):  # 1 KiB: a lie below the truth; 100 GiB: over the limit
        bomb = data[:start] + chunk_record((0, 0, declared, 0), "zstd", zeros) + data[end:]
        path = tmp_path / "bomb.mcap"
        path.write_bytes(bomb)
        run = subprocess.run(
            [sys.executable, "-c", BOMB_SCRIPT, str(path)],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "PYTHONPATH": str(REPO / "tests")},
        )
        assert run.returncode == 0, run.stderr
        episodes, peak_mib, *lost = map(int, run.stdout.split("\n")[0].split())
        assert episodes == len(EPISODES) - 1 and peak_mib < 400 and lost == [100], run.stdout
        outcomes.append(run.stdout.split("\n")[1])
    assert "does not match" in outcomes[0] and "over the" in outcomes[1], outcomes
    document_row(
        "a zstd bomb chunk (1 GiB of zeros in 32 KiB)",
        "2 (declared 1 KiB; declared 100 GiB)",
        "skipped: decompression stops one byte past the declared size; a declared size over "
        "256 MiB is refused before decompressing; peak memory of the reading process < 400 MiB",
        "the episode in that chunk, listed",
    )


def test_every_bit_flip_in_the_metadata_record(base, tmp_path) -> None:
    data, original = base
    path = base_log(tmp_path, base)
    reference = read_log(path)[0]
    (start, end) = next((s, e) for opcode, s, e in record_spans(data) if opcode == 0x0C)
    refused = same = 0
    for at in range(start, end):
        for bit in range(8):
            damaged = bytearray(data)
            damaged[at] ^= 1 << bit
            path.write_bytes(bytes(damaged))
            try:
                metadata, columns, _ = read_log(path)
            except LogFormatError:
                refused += 1
                continue
            assert metadata == reference, f"flip at byte {at} bit {bit} altered the metadata"
            assert episodes_of(columns) == original
            same += 1
    assert refused
    document_row(
        "a bit flipped in the metadata record (no CRC covers it)",
        f"{refused + same} (every bit)",
        f"{refused} refused with a one-line error (digest mismatch, or no metadata), "
        f"{same} read with the metadata unchanged (length fields that mcap's parser reads "
        "leniently); none altered",
        "nothing altered is read",
    )


def test_flipped_bytes_in_the_digest_key_name(base, tmp_path) -> None:
    """Renaming the digest's key must not switch the digest off: a record of a format that
    writes it (1.1 and later) and lacks it, or holds a key the format does not define, is
    refused; the issue's pair (a case-name byte and a key-name byte flipped) among them."""
    from cli_run import run_cli

    data, _ = base
    path = base_log(tmp_path, base)
    (start, end) = next((s, e) for opcode, s, e in record_spans(data) if opcode == 0x0C)
    key = data.index(b"metadata_sha256", start, end)
    case = data.index(b"case\x09\x00\x00\x00synthetic", start, end) + 8  # its value
    cases = [[(key + i, bit)] for i in range(len("metadata_sha256")) for bit in range(8)]
    cases.append([(case + 8, 1), (key + 14, 0)])
    altered = unreadable = 0
    for flips in cases:
        damaged = bytearray(data)
        for at, bit in flips:
            damaged[at] ^= 1 << bit
        path.write_bytes(bytes(damaged))
        with pytest.raises(LogFormatError) as caught:
            read_log(path)
        if "metadata record was altered" in str(caught.value):
            altered += 1
        else:  # a flip of a top bit: the key is no UTF-8, the record does not parse
            assert "no smarla recording metadata" in str(caught.value), caught.value
            unreadable += 1
    result = run_cli(["inspect", "--check", path], tmp_path)  # the pair, the last written
    assert result.returncode == 1 and "metadata record was altered" in result.stderr, result
    assert len(result.stderr.strip().splitlines()) == 1
    document_row(
        "bits flipped in the metadata digest's key name (each of its 120 bits; and a case-name "
        "byte with a key-name byte)",
        f"{len(cases)}",
        f"each refused with a one-line error: {altered} as altered (metadata lacks its digest, "
        f"or holds an entry the format does not define), {unreadable} as unreadable (the key "
        "is no longer UTF-8); `inspect --check` exits 1",
        "nothing altered is read",
    )


def test_cut_exactly_at_a_chunk_boundary(base, tmp_path) -> None:
    """A file cut between two chunks (an episode boundary among them) holds only whole
    episodes, but nothing counts those after the cut: `inspect --check` says they may be lost
    (exit 3), never "no episode lost" (exit 2)."""
    from cli_run import run_cli

    data, original = base
    path = tmp_path / "cut.mcap"
    ends = [end for _, end in chunks_of(data)]
    boundaries = 0
    for end in ends:
        path.write_bytes(data[:end])
        _, columns, report = read_log(path)
        got = episodes_of(columns)
        assert all(content == original[eid] for eid, content in got.items())
        assert report.loss_uncounted and not report.intact
        boundaries += len(got) < len(original) and not report.lost  # cut between episodes
        result = run_cli(["inspect", "--check", path], tmp_path)
        assert result.returncode == 3, (end, result.stdout)
    assert boundaries  # some cuts fell exactly after an episode's end record
    document_row(
        "log cut exactly at a chunk boundary (every one)",
        f"{len(ends)} (every chunk end)",
        f"the episodes before the cut read whole; `inspect --check` exits 3 (may be lost) for "
        f"every one, the {boundaries} cuts right after an episode's end record included",
        "the episodes after the cut: nothing counts them",
    )


def test_cache_never_answers_for_a_changed_file(base, tmp_path, monkeypatch) -> None:
    from smarla_logs.corpus import read_columns

    monkeypatch.setenv("SMARLA_CACHE_DIR", str(tmp_path / "cache"))
    data, original = base
    path = base_log(tmp_path, base)
    assert read_columns(path)[2].intact  # now cached
    stat = path.stat()
    start, end = chunks_of(data)[3]
    damaged = bytearray(data)
    damaged[end - 3] ^= 0x01  # inside the chunk's compressed data: same size
    path.write_bytes(bytes(damaged))
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))  # and the same mtime
    _, columns, report = read_columns(path)
    assert not report.intact and 101 not in episodes_of(columns)
    command = [sys.executable, "-m", "smarla_logs.cli", "inspect", str(path), "--check"]
    check = subprocess.run(command, capture_output=True, text=True)
    assert check.returncode == 3, check.stdout
    document_row(
        "a bit flipped in a cached log, its size and mtime kept",
        "1",
        "the cache misses (its key holds the file's sha256); the damage is reported, and "
        "`inspect --check` never reads the cache (exit 3)",
        "the episode in the damaged chunk, listed",
    )


def test_replay_of_logs_the_monitor_knows_nothing_of(monitor_file, tmp_path) -> None:
    from smarla_logs.monitors import load_monitor

    monitor = load_monitor(monitor_file)
    corpus = load_corpus([write_log(tmp_path / "t.mcap", [(i, 4, False) for i in range(5)])])
    corpus.q_values[:] += 1e6  # every step in an abstract state the monitor never saw
    curves = monitor.risk_curves(corpus)
    assert (curves.unseen == curves.t + 1).all() and np.ptp(curves.p) == 0
    document_row(
        "replay of logs none of whose abstract states the monitor knows",
        "1",
        "P from the empty prefix at every step, every step counted unseen; `smarla replay` "
        "warns with the share of unseen steps",
        "nothing",
    )


def test_malformed_episodes_are_dropped_with_a_reason(tmp_path) -> None:
    step = step_message

    def end(eid, length, unsafe=False):
        return end_message(eid, length, seed=eid, unsafe=unsafe, termination="time_limit")

    good = [step(1, 0), step(1, 1), end(1, 2)]
    cases = {
        "an episode without its end record": (
            [*good, start_message(2, seed=2), step(2, 0)],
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


def test_episode_id_above_int64(tmp_path) -> None:
    huge = 2**64 - 5  # a valid uint64 in the schema; no smarla recorder writes one
    messages = []
    for eid in (1, huge):
        messages.append(start_message(eid, seed=3))
        messages += [step_message(eid, t, state=[0.0] * 3) for t in range(2)]
        messages.append(end_message(eid, 2, seed=3, termination="x"))
    _, columns, report = read_log(write_messages(tmp_path / "ids.mcap", messages))
    assert columns.episode_id.tolist() == [1]
    assert [lost.episode_id for lost in report.lost] == [huge]
    document_row(
        "an episode id above 2^63-1 (another writer; `record --seed` refuses one)",
        "1",
        f'the other episodes read; that one listed: "{report.lost[0].reason}"',
        "that episode",
    )


def test_corpus_level_faults(tmp_path) -> None:
    a = write_log(tmp_path / "a.mcap", [(1, 3, False), (2, 3, True)])
    b = write_log(tmp_path / "b.mcap", [(2, 4, False)])
    with pytest.raises(CorpusError, match="episode 2 also appears in"):
        load_corpus([a, b])
    other_case = write_log(tmp_path / "c.mcap", [(9, 3, False)], case="othercase")
    with pytest.raises(CorpusError, match="case 'othercase' differs"):
        load_corpus([a, other_case])
    other_agent = write_log(tmp_path / "d.mcap", [(8, 3, False)], agent_sha256="f" * 64)
    with pytest.raises(CorpusError, match="a monitor is specific to one agent"):
        load_corpus([a, other_agent])
    other_rule = write_log(tmp_path / "e.mcap", [(7, 3, True)], safety_rule="unsafe when ended")
    for corpus in ([a, other_rule], [other_rule, a]):  # refused whichever comes first
        with pytest.raises(CorpusError) as refused:
            load_corpus(corpus)
        said = str(refused.value)
        assert "\n" not in said and str(a) in said and str(other_rule) in said, said
        assert "'unsafe when told'" in said and "'unsafe when ended'" in said, said
    with pytest.raises(CorpusError, match="safety rule"):  # even where agents may differ
        load_corpus([a, other_rule], allow_mixed_agents=True)
    for fault, cases, happened in (
        ("duplicate episode ids across files", "1", "one-line error naming both files"),
        (
            "a corpus mixing cases, safety rules, or agents",
            "3",
            "one-line error naming the files (and both rules)",
        ),
    ):
        document_row(fault, cases, happened, "nothing (nothing is read)")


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
record("cartpole", CallableAgent(q, inner.n_actions, name="hanging"), 10, 0, out_dir=sys.argv[2],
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
    (clean,) = record("cartpole", cartpole_agent, 3, 0, out_dir=tmp_path / "clean")
    assert episodes_of(columns) == episodes_of(read_log(clean)[1])
    assert [lost.episode_id for lost in report.lost] == [3] and not report.footer_found
    document_row(
        "recording killed with SIGKILL mid-episode",
        "1",
        "finished episodes byte-identical to a clean recording; the open one reported",
        "the episode in flight (id 3)",
    )


def session_processes(session: int) -> list[str]:
    listing = subprocess.run(
        ["ps", "-e", "-o", "sid=,pid=,args="], capture_output=True, text=True, check=True
    ).stdout
    return [line for line in listing.splitlines() if line.split()[0] == str(session)]


@pytest.mark.slow
def test_sigkill_of_a_parallel_recording_leaves_no_process(tmp_path, cartpole_agent) -> None:
    out = tmp_path / "parallel"
    command = [sys.executable, "-m", "smarla_logs.cli", "record", "cartpole", "--agent",
               str(cartpole_agent), "--episodes", "4000", "--shard-size", "500", "--jobs", "2",
               "--out", str(out)]  # fmt: skip
    process = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL)
    deadline = time.time() + 180
    while len(session_processes(process.pid)) < 3:  # the parent and both workers are up
        assert process.poll() is None and time.time() < deadline, "recording did not start"
        time.sleep(0.2)
    time.sleep(2)  # the workers are recording
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    deadline = time.time() + 15
    while session_processes(process.pid) and time.time() < deadline:
        time.sleep(0.2)
    left = session_processes(process.pid)
    assert not left, left
    document_row(
        "`smarla record --jobs 2` killed with SIGKILL",
        "1",
        "workers and every helper process exit within seconds (no Manager, no orphan)",
        "the episodes in flight; finished ones stay intact in their shards",
    )


@pytest.mark.slow
def test_resume_keeps_complete_files_and_records_the_rest(
    tmp_path: Path, cartpole_agent: Path
) -> None:
    import dataclasses

    from recorders.recorder import record, recording_metadata
    from recorders.resume import complete_shard

    whole = record("cartpole", cartpole_agent, 8, 5, out_dir=tmp_path / "whole", shard_size=2)
    out = tmp_path / "resumed"
    first = record("cartpole", cartpole_agent, 8, 5, out_dir=out, shard_size=2)
    # What a killed run and stray edits leave: file 1 without its scene, file 2 of other
    # seeds, file 3 cut short. Only file 0 is what this recording would write.
    (no_scene,) = record("cartpole", cartpole_agent, 2, 7, out_dir=tmp_path / "n", scenes=False)
    no_scene.replace(first[1])
    (other_seeds,) = record("cartpole", cartpole_agent, 2, 40, out_dir=tmp_path / "o")
    other_seeds.replace(first[2])
    first[3].write_bytes(first[3].read_bytes()[: first[3].stat().st_size // 2])
    kept_stamp = first[0].stat().st_mtime_ns
    seen, notes = [], []
    files = record(
        "cartpole", cartpole_agent, 8, 5, out_dir=out, shard_size=2, resume=True,
        on_episode=seen.append, on_note=notes.append,
    )  # fmt: skip
    assert [p.read_bytes() for p in files] == [p.read_bytes() for p in whole]
    assert first[0].stat().st_mtime_ns == kept_stamp, "a complete file is kept, not rewritten"
    assert notes == ["kept 1 complete file(s) of an earlier run (2 episodes)"]
    assert len(seen) == 8 and sum(seen) == int(load_corpus([out]).unsafe.sum())
    # Another agent's file at the same seeds is not kept either.
    from recorders.agents import load_agent
    from recorders.cases import get_case
    from recorders.recorder import plan_shards

    case = get_case("cartpole")
    shard = plan_shards(case, 2, 5, out, shard_size=2)[0]
    expected = recording_metadata(case, load_agent(cartpole_agent))
    assert complete_shard(shard, expected, logs_scene=True) is not None
    other_agent = dataclasses.replace(expected, agent_sha256="0" * 64)
    assert complete_shard(shard, other_agent, logs_scene=True) is None
    document_row(
        "a killed recording rerun with `--resume` (files: one complete, one cut short, one of "
        "other seeds, one without its scene)",
        "1",
        "the complete file kept as it was (not rewritten), the three others recorded again; "
        "the folder byte-identical to an uninterrupted recording; another agent's file is "
        "never kept",
        "nothing",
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

    (reference,) = record("cartpole", cartpole_agent, 6, 0, out_dir=tmp_path / "ref")
    expected = episodes_of(read_log(reference)[1])
    budget = reference.stat().st_size // 2
    monkeypatch.setattr(
        writer_module, "open", lambda path, mode: FullDisk(path, budget), raising=False
    )
    with pytest.raises(OutputError, match="No space left on device"):
        record("cartpole", cartpole_agent, 6, 0, out_dir=tmp_path / "full")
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
        record("cartpole", CallableAgent(q, 2), 5, 0, out_dir=tmp_path)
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
    from smarla_logs.monitors.smarla.model import SafetyMonitor

    corpus = load_corpus(
        [
            write_log(
                tmp_path_factory.mktemp("m") / "t.mcap", [(i, 4, i % 2 == 0) for i in range(20)]
            )
        ]
    )
    path = tmp_path_factory.mktemp("m") / "monitor.npz"
    SafetyMonitor.fit(corpus, d=2.0, trees=5, holdout=0).save(path)
    return path


def test_monitor_file_with_a_pickle_payload_is_refused(tmp_path, monitor_file) -> None:
    import io
    import zipfile

    from smarla_logs.monitors.smarla.model import SafetyMonitor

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

    from smarla_logs.monitors.smarla.model import SafetyMonitor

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


@pytest.mark.slow  # subprocesses
def test_forged_and_damaged_monitor_files_in_a_subprocess(tmp_path, monitor_file) -> None:
    import json

    damaged_cases = 300
    run = subprocess.run(
        [sys.executable, str(REPO / "tests" / "forge_monitors.py"), str(monitor_file),
         str(tmp_path), str(damaged_cases)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    # A crash (SIGSEGV: rc -11), a hang (the timeout) or any other exception fails here.
    assert run.returncode == 0, run.stderr[-2000:]
    results = [json.loads(line) for line in run.stdout.splitlines()]
    peak_mib = results.pop()["outcome"]
    assert peak_mib < 400, peak_mib
    damaged = [r["outcome"] for r in results if r["case"] == "cut or flipped"]
    assert len(damaged) == damaged_cases
    for result in results:
        if result["case"] == "cut or flipped":
            continue
        assert result["outcome"].startswith("refused"), result
        if "layout" in result["case"]:
            assert "scikit-learn" in result["outcome"] and "retrain" in result["outcome"]
        said = result["outcome"].removeprefix("refused: ")[:90]
        if "layout" in result["case"]:  # the message names this installation's versions
            said = "not in this scikit-learn's node layout (written with ... read with ...; retrain"
        document_row(
            f"monitor file forged (checksum recomputed): {result['case']}",
            "1",
            f'refused: "{said}"',
            "-",
        )
    refused = sum(outcome.startswith("refused") for outcome in damaged)
    assert refused + damaged.count("loaded") == damaged_cases and refused
    print(f"{refused} refused, {damaged_cases - refused} loaded")  # varies with the zip's dates
    document_row(
        "monitor file cut or with 1-4 bits flipped, loaded in a subprocess",
        f"{damaged_cases} generated",
        "each refused with a one-line error, or loaded unchanged (the checksum holds: bytes "
        "the archive does not use); no crash, hang or other exception; peak memory < 400 MiB",
        "-",
    )


def test_signed_monitor_files(tmp_path, monitor_file, monkeypatch) -> None:
    from forge_monitors import arrays_of, rewrite

    from smarla_logs.monitors import load_monitor

    unsigned = monitor_file
    monkeypatch.setenv("SMARLA_MONITOR_KEY", "a secret of the user's")
    with pytest.raises(MonitorError, match="not signed with the key"):
        load_monitor(unsigned)
    signed = tmp_path / "signed.npz"
    monkeypatch.delenv("SMARLA_MONITOR_KEY")
    monitor = load_monitor(unsigned)
    monkeypatch.setenv("SMARLA_MONITOR_KEY", "a secret of the user's")
    monitor.save(signed)
    assert load_monitor(signed).info == monitor.info
    header, arrays = arrays_of(signed)
    header["info"]["alarm_rule"]["threshold"] = 1e9  # disarmed, checksum recomputed
    forged = tmp_path / "forged.npz"
    rewrite(forged, header, arrays)
    with pytest.raises(MonitorError, match="not signed with the key"):
        load_monitor(forged)
    document_row(
        "SMARLA_MONITOR_KEY set: a file without its HMAC, or edited with the checksum redone",
        "2",
        'both refused: "not signed with the key in SMARLA_MONITOR_KEY"; a file signed with the '
        "key loads",
        "-",
    )


@pytest.fixture(scope="module")
def boosted_files(tmp_path_factory) -> tuple[Path, Path, Path]:
    """(a hybrid monitor on the hybrid features with a calibrated rule, a step model combined
    with -q_gap as the default design makes one, the log both were fitted on)."""
    from dataclasses import replace

    from smarla_logs.monitors.boosted.design import COMBINED, Combination
    from smarla_logs.monitors.boosted.model import BoostedMonitor
    from smarla_logs.monitors.boosted.step_features import q_statistics
    from smarla_logs.monitors.rule.calibration import calibrate

    folder = tmp_path_factory.mktemp("boosted")
    log = write_log(folder / "t.mcap", [(i, 5 + i % 7, i % 2 == 0) for i in range(40)])
    corpus = load_corpus([log])
    hybrid = BoostedMonitor.fit(corpus, d=0.5, choose=False, false_alarm_rate=0.2)
    hybrid.save(folder / "hybrid.npz")
    step = BoostedMonitor.fit(corpus, feature_set="step", false_alarm_rate=None)
    p = step.risk_curves(corpus).p
    step.combination = Combination.fit(p, q_statistics(corpus.q_values)["-q_gap"], "-q_gap", corpus)
    values = step.risk_curves(corpus).value(COMBINED)
    rule = calibrate(values, corpus.offsets, corpus.unsafe, 0.2, statistic=COMBINED)
    step.info = replace(step.info, alarm_rule=rule.to_dict())
    step.save(folder / "combined.npz")
    return folder / "hybrid.npz", folder / "combined.npz", log


BOOSTED_GROUPS = {
    "structure": "nodes out of range, self-loops, cycles, shared or unreached nodes, values off "
    "the leaves, non-finite numbers, overflowing sums, a false depth, a chain deeper than the "
    "fit's max_depth, more trees than its rounds, a vocabulary out of order",
    "dtype and shape": "every array as each other dtype, NaN-filled, flattened, with an extra "
    "axis, empty and removed; an array the design does not hold added",
    "combination arrays": "the combination's two arrays, each changed the same ways",
    "header": "every alarm-rule field of a wrong type or value, or removed; model, features, "
    "training rows, action count and names, tree count, level, feature count, feature "
    "importance and hold-out report wrong",
    "combined header": "the combined design's statistic, level and combined_with wrong",
}


@pytest.mark.slow  # a subprocess forging ~300 files, two of them 1M- and 20M-node chains
def test_forged_boosted_monitor_files_in_a_subprocess(tmp_path, boosted_files) -> None:
    import json

    run = subprocess.run(
        [sys.executable, "-W", "error::RuntimeWarning", str(REPO / "tests" / "forge_boosted.py"),
         *map(str, boosted_files), str(tmp_path)],
        capture_output=True, text=True, timeout=600, cwd=REPO / "tests",
    )  # fmt: skip
    # A crash, a hang (the timeout), a RuntimeWarning or any other exception fails here.
    assert run.returncode == 0, run.stderr[-2000:]
    results = [json.loads(line) for line in run.stdout.splitlines()]
    peak_mib = results.pop()["outcome"]
    assert peak_mib < 400, peak_mib
    by_group: dict[str, list[dict]] = {}
    for result in results:
        by_group.setdefault(result["group"], []).append(result)
    for result in by_group.pop("control"):
        assert result["outcome"].startswith("loaded; replays"), result
    for result in by_group.pop("issue"):
        assert result["outcome"].startswith("refused: malformed monitor file ("), result
        said = result["outcome"].removeprefix("refused: ")
        print(result["case"], f"{result.get('seconds', 0):.3f} s")  # the chains: milliseconds
        document_row(
            f"boosted monitor file forged (checksum recomputed): {result['case']}",
            "1",
            f'refused: "{said[:110]}"',
            "-",
        )
    for group, cases in by_group.items():
        for result in cases:
            if result["case"] == "info.model = 'bogus'":  # a model no package here registers
                assert result["outcome"].startswith(
                    "refused: model 'bogus' is provided by a plug-in package that is not installed"
                ), result
                continue
            assert result["outcome"].startswith("refused: malformed monitor file ("), result
        document_row(
            f"boosted monitor files forged (checksum recomputed): {BOOSTED_GROUPS[group]}",
            f"{len(cases)} generated",
            'each refused with one line ("PATH: malformed monitor file (...)"), in one process '
            "with RuntimeWarnings as errors: no traceback, hang or warning; peak memory < 400 MiB",
            "-",
        )
    document_row(
        "boosted monitor file forged consistently: alarm threshold 0.999, inside [0, 1]",
        "1",
        "loaded and replayed (it never alarms): nothing in the file can tell it from a fit's; "
        "only SMARLA_MONITOR_KEY catches it (the next row)",
        "-",
    )


def test_signed_boosted_file_forged_consistently(tmp_path, boosted_files, monkeypatch) -> None:
    from forge_monitors import arrays_of, rewrite

    from smarla_logs.monitors import load_monitor

    monitor = load_monitor(boosted_files[0])
    monkeypatch.setenv("SMARLA_MONITOR_KEY", "a secret of the user's")
    signed = tmp_path / "signed.npz"
    monitor.save(signed)
    assert load_monitor(signed).info == monitor.info
    header, arrays = arrays_of(signed)
    header["info"]["alarm_rule"]["threshold"] = 0.999  # in range: the checks cannot tell
    forged = tmp_path / "forged.npz"
    rewrite(forged, header, arrays)
    with pytest.raises(MonitorError, match="not signed with the key"):
        load_monitor(forged)
    monkeypatch.delenv("SMARLA_MONITOR_KEY")
    assert load_monitor(forged).rule.threshold == 0.999  # without the key it loads
    document_row(
        "SMARLA_MONITOR_KEY set: that boosted file forged consistently, checksum redone",
        "1",
        'refused: "not signed with the key in SMARLA_MONITOR_KEY"; without the key it loads',
        "-",
    )


@pytest.fixture
def small_disk(tmp_path):
    """A 4 MiB tmpfs, where the machine lets tests mount one (root in a container here)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)],
                          capture_output=True, text=True)  # fmt: skip
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {made.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=False)


def fill(disk: Path) -> None:
    with contextlib.suppress(OSError), open(disk / "filler", "wb", buffering=0) as stream:
        while True:
            stream.write(bytes(512))


def test_real_full_disk_keeps_previous_outputs(small_disk, monitor_file, tmp_path) -> None:
    from smarla_logs.monitors import load_monitor

    # Episodes the monitor never saw (its own are refused as test logs)
    logs = write_log(tmp_path / "logs.mcap", [(100 + i, 4, i % 2 == 0) for i in range(20)])
    monitor_path = small_disk / "monitor.npz"
    monitor = load_monitor(monitor_file)
    monitor.save(monitor_path)
    replay = small_disk / "replay"
    smarla = [sys.executable, "-m", "smarla_logs.cli"]
    first = subprocess.run([*smarla, "replay", str(monitor_path), str(logs), "--out", str(replay)],
                           capture_output=True, text=True)  # fmt: skip
    assert first.returncode == 0, first.stderr
    kept = lambda: {  # noqa: E731 - the results, not the lock (a failed run releases it)
        p.name: p.read_bytes() for p in [monitor_path, *replay.iterdir()] if p.name != LOCK_NAME
    }
    before = kept()
    fill(small_disk)
    with pytest.raises(OSError):
        monitor.save(monitor_path)
    second = subprocess.run([*smarla, "replay", str(monitor_path), str(logs), "--out", str(replay),
                             "--overwrite"], capture_output=True, text=True)  # fmt: skip
    message = second.stderr.strip()
    assert second.returncode == 1 and len(message.splitlines()) == 1, message
    assert message.startswith(f"error: {replay}") and "No space left" in message, message
    assert ".smarla-" not in message, message  # the user's path, not the staging folder's
    after = kept()
    assert after == before  # every previous file whole, no temporary left behind
    assert not (replay / LOCK_NAME).exists()
    assert not [p for p in small_disk.rglob(".*tmp*")]
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler", "monitor.npz", "replay"]
    document_row(
        "a real full disk (4 MiB tmpfs) under `SafetyMonitor.save` and `smarla replay`",
        "2",
        'one-line error ("FOLDER: cannot write results (... No space left on device)"), exit 1; '
        "the previous monitor and replay files byte-identical, no temporary file left",
        "nothing",
    )


@pytest.mark.slow  # subprocesses
def test_concurrent_replays_into_one_folder(monitor_file, tmp_path) -> None:
    logs = write_log(tmp_path / "logs.mcap", [(i, 40, i % 2 == 0) for i in range(300)])
    smarla = [
        sys.executable,
        "-m",
        "smarla_logs.cli",
        "replay",
        str(monitor_file),
        str(logs),
        "--csv",
    ]
    outcomes = []
    for trial in range(3):
        out = tmp_path / f"replay{trial}"
        runs = [subprocess.Popen([*smarla, "--out", str(out)], stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True) for _ in range(2)]  # fmt: skip
        results = [(run.wait(), run.stderr.read()) for run in runs]
        assert sorted(code for code, _ in results) == [0, 1], results  # one succeeds, alone
        for code, err in results:
            refused = "another smarla run" in err or "results of an earlier" in err
            assert code == 0 or (code == 1 and refused), (code, err)
        outcomes += [code for code, _ in results]
        risk = pd.read_parquet(out / "risk.parquet")
        assert len(risk) == 300 * 40 and len(pd.read_csv(out / "risk.csv")) == 300 * 40
    document_row(
        "two `smarla replay` runs into one folder at once",
        "3 trials",
        "one succeeds, the other is refused: while the first holds the output's lock "
        '("another smarla run is writing it"), or after it ("holds the results of an earlier '
        '`smarla replay`"; two successes need --overwrite); outputs complete every time',
        "nothing",
    )
    assert outcomes.count(1) == 3
