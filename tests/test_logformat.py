"""The log format: round trip, decoding without project code, recovery, the documented schema."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from synthetic import episode_arrays, write_log

from smarla_logs.base.errors import LogFormatError
from smarla_logs.logformat import read_log
from smarla_logs.logformat.scene import Box, Line, SceneFrame
from smarla_logs.logformat.schema import proto_text

EPISODES = [(10, 5, False), (11, 7, True), (12, 3, False)]


def test_round_trip_returns_every_episode_exactly(tmp_path: Path) -> None:
    path = write_log(tmp_path / "a.mcap", EPISODES)
    meta, columns, report = read_log(path)
    assert report.intact and report.episodes == 3 and report.steps == 15
    assert meta.case == "synthetic" and meta.n_actions == 2 and meta.state_dim == 3
    assert columns.episode_id.tolist() == [10, 11, 12]
    assert columns.unsafe.tolist() == [False, True, False]
    assert columns.offsets.tolist() == [0, 5, 12, 15]
    for i, (episode_id, length, _) in enumerate(EPISODES):
        states, q_values = episode_arrays(episode_id, length, 2, 3)
        part = slice(columns.offsets[i], columns.offsets[i + 1])
        np.testing.assert_array_equal(columns.q_values[part], q_values)
        np.testing.assert_array_equal(columns.states[part], states)
        np.testing.assert_array_equal(columns.final_state[i], states[-1])


def test_plain_mcap_protobuf_decodes_without_project_code(tmp_path: Path) -> None:
    path = write_log(tmp_path / "a.mcap", EPISODES)
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        topics: dict[str, int] = {}
        for _, channel, _, decoded in reader.iter_decoded_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if channel.topic == "/smarla/step":
                assert len(decoded.q_values) == 2
    assert topics == {"/smarla/episode_start": 3, "/smarla/step": 15, "/smarla/episode_end": 3}


@pytest.mark.parametrize("steps_in_file", [0, 4])
def test_unfinished_episode_is_reported_not_returned(tmp_path: Path, steps_in_file: int) -> None:
    path = write_log(tmp_path / "a.mcap", EPISODES, finish=False, open_episode=(13, steps_in_file))
    _, columns, report = read_log(path)
    assert columns.episode_id.tolist() == [10, 11, 12]
    assert [(lost.episode_id, lost.steps_found) for lost in report.lost] == [(13, steps_in_file)]
    assert not report.footer_found and not report.intact


def test_truncated_file_keeps_every_complete_episode(tmp_path: Path) -> None:
    full = write_log(tmp_path / "full.mcap", EPISODES)
    data = full.read_bytes()
    _, whole, _ = read_log(full)
    for cut in range(200, len(data), 97):
        part = tmp_path / "cut.mcap"
        part.write_bytes(data[:cut])
        try:
            _, columns, report = read_log(part)
        except LogFormatError:
            continue  # cut before the metadata record: nothing to recover, clear error
        kept = columns.episode_id.tolist()
        assert kept == whole.episode_id.tolist()[: len(kept)]
        np.testing.assert_array_equal(columns.q_values, whole.q_values[: columns.offsets[-1]])


def test_not_mcap_is_a_clear_error(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.mcap"
    bogus.write_text("hello, not a log")
    with pytest.raises(LogFormatError, match="bogus.mcap: not an MCAP file"):
        read_log(bogus)


def test_docs_show_the_embedded_schema() -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "log-format.md").read_text()
    block = re.search(r"```proto\n(.*?)```", doc, re.S)
    assert block and block.group(1) == proto_text()


def _frame(t: int):
    # Values a 32-bit float holds exactly (the scene's columns are floats); 0, 1 or 2 boxes.
    boxes = [
        Box(0.5 * i + t, -1.0, 1.5, 0.25, 0.125 * i, 0x102030 + i, f"b{i}", i == 0)
        for i in range(t % 3)
    ]
    lines = [Line([(t, 0.0), (t + 1.0, 2.5), (t, 3.0)], 0xFF0000)] if t % 2 else []
    return SceneFrame(boxes, lines)


def test_scene_frames_of_an_episode_round_trip_as_one_message(tmp_path: Path) -> None:
    from synthetic import metadata

    from smarla_logs.logformat import LogWriter
    from smarla_logs.logformat.scene_reader import read_scenes
    from smarla_logs.logformat.schema import TOPIC_SCENE_FRAMES

    static = SceneFrame(view=(-1.0, 1.0, 0.0, 2.0), equal_aspect=True)
    path = tmp_path / "scene.mcap"
    writer = LogWriter(path, metadata(2, 3), static, with_scene=True)
    for episode_id, length in ((4, 7), (5, 3)):
        states, q_values = episode_arrays(episode_id, length, 2, 3)
        writer.begin_episode(episode_id, seed=episode_id)
        for t in range(length):
            writer.write_scene(t, _frame(t))
            writer.write_step(t, states[t], 0, q_values[t], reward=0.0)
            if episode_id == 4 and t == 2:
                writer.flush_open_episode()  # the episode's frames then span two messages
        writer.end_episode(False, "time_limit", 0.0, states[-1])
    writer.close()
    scenes = read_scenes(path)
    assert scenes.static == static
    for episode_id, length in ((4, 7), (5, 3)):
        assert scenes.frames[episode_id] == [_frame(t) for t in range(length)]
    assert read_scenes(path, {5}).frames.keys() == {5}
    with open(path, "rb") as stream:  # one message per episode (two for the flushed one)
        topics = [c.topic for _, c, _ in make_reader(stream).iter_messages()]
    assert topics.count(TOPIC_SCENE_FRAMES) == 3
    assert read_log(path)[2].intact


def test_format_1_1_scene_messages_per_step_still_read() -> None:
    from smarla_logs.logformat.scene_reader import read_scenes

    archived = Path(__file__).parent / "data" / "formats" / "1.1" / "highway.mcap"  # by 1.1
    meta, columns, _ = read_log(archived)
    assert meta.format_version == "1.1"
    scenes = read_scenes(archived, {int(columns.episode_id[0])})
    frames = scenes.frames[int(columns.episode_id[0])]
    assert len(frames) == columns.offsets[1] and all(frame.boxes for frame in frames)


@pytest.mark.parametrize("chunk_size", [4 << 20, 700])  # one chunk; chunks split mid-batch
def test_batched_messages_write_the_bytes_add_message_writes(chunk_size: int) -> None:
    import io

    from mcap.writer import CompressionType, Writer

    from smarla_logs.logformat.batch import add_messages

    rng = np.random.default_rng(5)
    batches = [
        (channel, [int(t) for t in np.sort(rng.integers(0, 10**12, n))],
         [rng.bytes(int(k)) for k in rng.integers(0, 90, n)])
        for channel, n in ((0, 40), (1, 1), (0, 25), (1, 0), (1, 33))
    ]  # fmt: skip
    files = []
    for batched in (False, True):
        stream = io.BytesIO()
        writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="p", library="l")
        schema = writer.register_schema(name="s", encoding="protobuf", data=b"")
        ids = [
            writer.register_channel(topic=topic, message_encoding="protobuf", schema_id=schema)
            for topic in ("/a", "/b")
        ]
        for channel, log_times, payloads in batches:
            if batched:
                add_messages(writer, ids[channel], log_times, payloads)
            else:
                for log_time, data in zip(log_times, payloads, strict=True):
                    writer.add_message(ids[channel], log_time, data, log_time)
            if channel == 1:  # a chunk finished between batches, as at an episode's end
                writer.flush()
        writer.finish()
        files.append(stream.getvalue())
    assert files[1] == files[0]
    chunks = list(make_reader(io.BytesIO(files[1])).get_summary().chunk_indexes)
    assert (len(chunks) > 5) == (chunk_size == 700)


def _shapes(x, y) -> SceneFrame:
    """One step's frame from floats x, y, or every step's at once from arrays of them (as a
    case's scene_of_states draws an episode)."""
    return SceneFrame(
        [Box(x, y, 0.5, 0.2, heading=y, label="agent", agent=True), Box(1.0, x, 2.0, 1.0)],
        [Line([(x, 0.0), (x + 1.0, y)], 0x00FF00), Line([(0.0, 0.0), (0.0, 1.0), (y, 1.0)])],
    )


def _frames_of_states(states: np.ndarray) -> SceneFrame:
    return _shapes(states[:, 0], states[:, 1])


def test_scenes_drawn_from_states_equal_scenes_drawn_step_by_step(tmp_path: Path) -> None:
    from synthetic import metadata

    from smarla_logs.logformat import LogWriter
    from smarla_logs.logformat.scene_reader import read_scenes

    paths = {route: tmp_path / f"{route}.mcap" for route in ("steps", "states")}
    for route, path in paths.items():
        of_states = _frames_of_states if route == "states" else None
        writer = LogWriter(path, metadata(2, 3), with_scene=True, scene_of_states=of_states)
        for episode_id, length in ((4, 7), (5, 1)):
            states, q_values = episode_arrays(episode_id, length, 2, 3)
            writer.begin_episode(episode_id, seed=episode_id)
            for t in range(length):
                if of_states is None:
                    writer.write_scene(t, _shapes(float(states[t, 0]), float(states[t, 1])))
                writer.write_step(t, states[t], 0, q_values[t], reward=0.0)
                if episode_id == 4 and t == 2:
                    writer.flush_open_episode()
            writer.end_episode(False, "time_limit", 0.0, states[-1])
        writer.close()
    by_steps, by_states = (read_scenes(path).frames for path in paths.values())
    assert by_states == by_steps and [len(by_states[e]) for e in (4, 5)] == [7, 1]


def test_scene_of_states_with_a_wrong_length_names_the_shape(tmp_path: Path) -> None:
    from synthetic import metadata

    from smarla_logs.logformat import LogWriter

    def too_short(states: np.ndarray) -> SceneFrame:
        return SceneFrame([Box(states[1:, 0], 0.0, 1.0, 1.0)])

    writer = LogWriter(tmp_path / "a.mcap", metadata(2, 3), scene_of_states=too_short)
    states, q_values = episode_arrays(1, 4, 2, 3)
    writer.begin_episode(1, seed=1)
    for t in range(4):
        writer.write_step(t, states[t], 0, q_values[t], reward=0.0)
    with pytest.raises(ValueError, match=r"box 0's x has shape \(3,\), not one value per step"):
        writer.end_episode(False, "time_limit", 0.0, states[-1])


def test_damage_inside_a_file_whose_summary_is_damaged_too_never_says_nothing_was_lost(
    tmp_path,
) -> None:
    """A chunk and the summary both damaged: how many episodes the chunk held cannot be known,
    so `inspect --check` must not exit 2 ("damaged, no episode lost")."""
    from cli_run import run_cli
    from mcap.reader import make_reader
    from synthetic import write_log

    from smarla_logs.logformat.reader import read_log

    path = write_log(tmp_path / "twelve.mcap", [(i, 20, i % 4 == 0) for i in range(12)])
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    # Chunks close after every episode start and end: an episode's start chunk, then its steps
    # and end. Both damaged: no surviving record names the episode.
    chunks = sorted(summary.chunk_indexes, key=lambda index: index.chunk_start_offset)
    steps = max(range(1, len(chunks)), key=lambda i: chunks[i].chunk_length)
    data = bytearray(path.read_bytes())
    for chunk in (chunks[steps - 1], chunks[steps]):
        data[chunk.chunk_start_offset + chunk.chunk_length - 8] ^= 0x10  # in its data
    # The footer (20 bytes, then the magic) starts with the summary's offset.
    summary_start = int.from_bytes(data[-28:-20], "little")
    data[summary_start + 10] ^= 0x10
    path.write_bytes(bytes(data))
    _, columns, report = read_log(path)
    assert len(columns.episode_id) == 11 and not report.lost  # nothing names the lost one
    assert report.loss_uncounted and not report.counted
    result = run_cli(["inspect", "--check", path], tmp_path)
    assert result.returncode == 3, result.stdout
    assert "episodes may be lost, how many is unknown" in result.stdout


@pytest.mark.parametrize(
    "version, edit, refused",
    [
        ("1.2", "drop the digest", "lacks its metadata_sha256"),
        ("1.1", "drop the digest", "lacks its metadata_sha256"),
        ("1", "drop the digest", None),  # format 1 logs from before the digest read as before
        ("1.2", "rename the digest", "is not one the format defines"),
        ("1", "rename the digest", "is not one the format defines"),
    ],
)
def test_the_metadata_digest_cannot_be_switched_off(version, edit, refused) -> None:
    from synthetic import metadata

    from smarla_logs.logformat.metadata import DIGEST_KEY, RecordingMetadata

    record = dict(metadata().to_record(), format_version=version)
    record.pop(DIGEST_KEY)
    if edit == "rename the digest":  # what one flipped bit in the key's name does
        record["metadata_sha257"] = "0" * 64
    if refused is None:
        assert RecordingMetadata.from_record(record, "a.mcap").format_version == version
    else:
        with pytest.raises(LogFormatError, match=f"a.mcap: metadata .*{refused}"):
            RecordingMetadata.from_record(record, "a.mcap")


def test_a_file_without_its_summary_may_have_lost_episodes(tmp_path: Path) -> None:
    """Killed between two episodes: every episode whole, nothing lost that a record names, but
    nothing counts the ones that may have followed."""
    path = write_log(tmp_path / "a.mcap", EPISODES, finish=False)
    _, columns, report = read_log(path)
    assert columns.episode_id.tolist() == [10, 11, 12] and not report.lost
    assert report.loss_uncounted and not report.counted and not report.footer_found
    assert not read_log(write_log(tmp_path / "b.mcap", EPISODES))[2].loss_uncounted
