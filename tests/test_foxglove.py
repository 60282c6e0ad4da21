"""Logs robotics tools understand (format 1.3): wall-clock times, Foxglove's own schemas beside
ours, and the replay as an overlay log with a Foxglove layout.

Each Foxglove message is decoded with Foxglove's own classes (foxglove-schemas-protobuf) or,
for the per-log values schema, by mcap-protobuf-support from the schema the file embeds: never
by our code. The 1.3 corpus (tests/data/formats/1.3) is read as written; what records episodes
is marked slow."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_cli
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from smarla_logs import api
from smarla_logs.base.errors import SettingsError
from smarla_logs.logformat import LogWriter, read_log
from smarla_logs.logformat.clock import parse_start, recording_start_ns
from smarla_logs.logformat.layout import channels_of, missing_paths, named_paths
from smarla_logs.logformat.scene import Box, Line, SceneFrame
from smarla_logs.logformat.scene_reader import read_scenes
from smarla_logs.logformat.schema import (
    TOPIC_FOXGLOVE_SCENE,
    TOPIC_FOXGLOVE_STATIC,
    TOPIC_RISK,
    TOPIC_SCENE_FRAMES,
    TOPIC_STEP,
    TOPIC_VALUES,
)

TESTS = Path(__file__).resolve().parent
FORMATS = TESTS / "data" / "formats"
SAMPLES = TESTS.parent / "sample_logs"
LAYOUTS = TESTS.parent / "recorders" / "cases" / "layouts"
CASES = ("cartpole", "mountaincar", "highway")
START = parse_start("2026-12-23T12:00:00Z")  # the 1.3 corpus was recorded with this start


def messages(path: Path, topics: list[str]) -> list[tuple[str, int, bytes]]:
    """(topic, log time, data) in file order."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        return [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(topics=topics)]


def decoded(path: Path, topic: str) -> list[tuple[int, object]]:
    """(log time, message) of a topic, decoded by mcap-protobuf-support from the file's schema."""
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(topics=[topic])]


def boxes_of(update: SceneUpdate) -> np.ndarray:
    (entity,) = update.entities
    return np.array(
        [(c.pose.position.x, c.pose.position.y, c.size.x, c.size.y) for c in entity.cubes]
    ).reshape(-1, 4)


# -- wall-clock times -------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_times_start_at_the_stored_start_and_rise_strictly_within_and_across_episodes(case):
    path = FORMATS / "1.3" / f"{case}.mcap"
    meta, columns, _ = read_log(path)
    assert meta.start_time_ns == START
    steps = messages(path, [TOPIC_STEP])
    times = np.array([log_time for _, log_time, _ in steps], dtype=np.int64)
    assert len(times) == columns.offsets[-1] and times[0] == START
    assert np.all(np.diff(times) > 0)  # in file order: episode after episode
    with open(path, "rb") as stream:
        assert make_reader(stream).get_summary().statistics.message_start_time == START


def test_older_formats_keep_their_1970_times_and_read_with_start_zero():
    for version in ("1.0", "1.1", "1.2"):
        path = FORMATS / version / "cartpole.mcap"
        assert read_log(path)[0].start_time_ns == 0
        assert messages(path, [TOPIC_STEP])[0][1] == 0


def test_the_start_is_the_option_else_source_date_epoch_else_now(monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    assert recording_start_ns() == 1700000000 * 10**9
    assert recording_start_ns("2026-12-23T12:00:00Z") == START == parse_start(str(START // 10**9))
    monkeypatch.delenv("SOURCE_DATE_EPOCH")
    before = time.time_ns()
    assert before - 10**6 <= recording_start_ns() <= time.time_ns()
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    with pytest.raises(SettingsError, match="SOURCE_DATE_EPOCH='yesterday': not an integer"):
        recording_start_ns()
    with pytest.raises(SettingsError, match="time zone"):
        parse_start("2026-12-23T12:00:00")


def test_a_bad_start_time_is_one_line(tmp_path):
    result = run_cli(
        ["record", "cartpole", "--episodes", "1", "--start-time", "soon", "--out", "x"], tmp_path
    )
    assert result.returncode == 2 and "'--start-time'" in result.stderr, result.stderr
    assert "'soon': give seconds since 1970 or an ISO 8601 time" in result.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_one_start_for_every_shard_of_a_recording_and_a_resume_keeps_it(
    tmp_path, cartpole_agent, monkeypatch
):
    from recorders.recorder import record

    monkeypatch.delenv("SOURCE_DATE_EPOCH")  # the start is now: the plan must share it
    before = time.time_ns()
    files = record("cartpole", cartpole_agent, 4, 0, out_dir=tmp_path, shard_size=2, jobs=2)
    starts = {read_log(path)[0].start_time_ns for path in files}
    assert len(starts) == 1 and before - 10**6 <= starts.pop() <= time.time_ns()
    kept_start = read_log(files[0])[0].start_time_ns
    files[1].unlink()  # as a killed run leaves it; the rerun is another moment
    again = record("cartpole", cartpole_agent, 4, 0, out_dir=tmp_path, shard_size=2, resume=True)
    assert [read_log(path)[0].start_time_ns for path in again] == [kept_start] * 2


# -- Foxglove's schemas -----------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_scene_updates_decode_with_foxglove_classes_and_hold_the_logged_scene(case):
    path = FORMATS / "1.3" / f"{case}.mcap"
    _, columns, _ = read_log(path)
    scenes = read_scenes(path)
    step_times = [log_time for _, log_time, _ in messages(path, [TOPIC_STEP])]
    updates = messages(path, [TOPIC_FOXGLOVE_SCENE])
    assert [log_time for _, log_time, _ in updates] == step_times  # one per step, at its time
    frames = [f for e in columns.episode_id.tolist() for f in scenes.frames[e]]
    for (_, log_time, data), frame in zip(updates, frames, strict=True):
        update = SceneUpdate.FromString(data)
        (entity,) = update.entities
        assert entity.timestamp.seconds * 10**9 + entity.timestamp.nanos == log_time
        expected = np.array([(b.x, b.y, b.width, b.height) for b in frame.boxes]).reshape(-1, 4)
        np.testing.assert_allclose(boxes_of(update), expected, rtol=1e-6)
        assert [len(line.points) for line in entity.lines] == [len(x.points) for x in frame.lines]
    ((_, log_time, data),) = messages(path, [TOPIC_FOXGLOVE_STATIC])
    (entity,) = SceneUpdate.FromString(data).entities
    assert log_time == START and len(entity.lines) == len(scenes.static.lines)


def test_a_scene_box_becomes_a_cube_turned_by_its_heading_and_a_labelled_text(tmp_path):
    from synthetic import metadata

    path = tmp_path / "scene.mcap"
    frame = SceneFrame(
        [Box(1.5, -2.0, 4.0, 2.0, heading=0.5, color=0xFF8000, label="ego")],
        [Line([(0.0, 0.0), (3.0, 1.0), (6.0, 0.0)], 0x0000FF)],
    )
    with LogWriter(path, metadata(), with_scene=True, foxglove=True) as writer:
        writer.begin_episode(7, 7)
        writer.write_scene(0, frame)
        writer.write_step(0, np.zeros(3), 0, np.zeros(2), reward=0.0)
        writer.end_episode(False, "x", 0.0, np.zeros(3))
    ((_, _, data),) = messages(path, [TOPIC_FOXGLOVE_SCENE])
    (entity,) = SceneUpdate.FromString(data).entities
    (cube,) = entity.cubes
    assert (cube.pose.position.x, cube.pose.position.y, cube.size.x, cube.size.y) == (
        1.5,
        -2.0,
        4.0,
        2.0,
    )
    assert math.isclose(2 * math.atan2(cube.pose.orientation.z, cube.pose.orientation.w), 0.5)
    assert (cube.color.r, cube.color.g, cube.color.b) == (1.0, 128 / 255, 0.0)
    assert [t.text for t in entity.texts] == ["ego"]
    (line,) = entity.lines
    assert [(p.x, p.y) for p in line.points] == [(0.0, 0.0), (3.0, 1.0), (6.0, 0.0)]


@pytest.mark.parametrize("case", ("cartpole", "highway"))
def test_values_by_name_decode_from_the_embedded_schema_and_hold_the_steps(case):
    path = FORMATS / "1.3" / f"{case}.mcap"
    meta, columns, _ = read_log(path)
    values = decoded(path, TOPIC_VALUES)
    assert len(values) == len(columns.states)
    for row, (_, message) in enumerate(values):
        state = [getattr(message.state, name) for name in meta.state_fields]
        q = [getattr(message.q_values, name) for name in meta.action_names]
        assert state == columns.states[row].tolist() and q == columns.q_values[row].tolist()
        assert message.reward == columns.rewards[row]
        assert message.action == meta.action_names[columns.actions[row]]


def test_odd_names_become_distinct_field_names(tmp_path):
    from synthetic import metadata

    from smarla_logs.logformat.foxglove_channels import value_fields

    assert value_fields(["x pos", "x-pos", "3d", "ok"]) == ["x_pos", "x_pos_2", "_3d", "ok"]
    path = tmp_path / "odd.mcap"
    meta = metadata()
    from dataclasses import replace

    meta = replace(meta, state_fields=("x pos", "x-pos", "3d"), action_names=("go!", "stop"))
    with LogWriter(path, meta, foxglove=True) as writer:
        writer.begin_episode(0, 0)
        writer.write_step(0, np.array([1.0, 2.0, 3.0]), 1, np.array([4.0, 5.0]), reward=0.5)
        writer.end_episode(False, "x", 0.5, np.zeros(3))
    ((_, message),) = decoded(path, TOPIC_VALUES)
    assert (message.state.x_pos, message.state.x_pos_2, message.state._3d) == (1.0, 2.0, 3.0)
    assert (message.q_values.go_, message.action) == (4.0, "stop")


@pytest.mark.slow
def test_no_scene_drops_the_foxglove_channels(tmp_path, cartpole_agent):
    from recorders.recorder import record

    (path,) = record("cartpole", cartpole_agent, 1, 0, out_dir=tmp_path, scenes=False)
    topics = set(channels_of(path))
    assert TOPIC_STEP in topics
    assert not topics & {TOPIC_FOXGLOVE_SCENE, TOPIC_FOXGLOVE_STATIC, TOPIC_VALUES}


@pytest.mark.slow
def test_no_foxglove_keeps_the_scene_and_leaves_out_only_the_foxglove_channels(
    tmp_path, cartpole_agent
):
    from recorders.recorder import record

    arguments = ["record", "cartpole", "--episodes", "2", "--shard-size", "1", "--out", "x"]
    result = run_cli([*arguments, "--no-foxglove", "-q"], tmp_path)
    assert result.returncode == 0, result.stderr
    first, second = sorted((tmp_path / "x").glob("*.mcap"))
    topics = set(channels_of(first))
    assert {TOPIC_STEP, TOPIC_SCENE_FRAMES} <= topics and read_scenes(first).frames  # for viz
    assert not topics & {TOPIC_FOXGLOVE_SCENE, TOPIC_FOXGLOVE_STATIC, TOPIC_VALUES}
    # A resume keeps a file only when it holds the channels this run writes.
    second.unlink()
    notes: list[str] = []
    again = record(
        "cartpole", cartpole_agent, 2, 0, out_dir=tmp_path / "x", shard_size=1, resume=True,
        foxglove=False, on_note=notes.append,
    )  # fmt: skip
    assert notes == ["kept 1 complete file(s) of an earlier run (1 episodes)"]
    assert not any(TOPIC_VALUES in channels_of(path) for path in again)
    again = record(
        "cartpole", cartpole_agent, 2, 0, out_dir=tmp_path / "x", shard_size=1, resume=True
    )
    assert all(TOPIC_VALUES in channels_of(path) for path in again)


# -- the replay overlay and its layout --------------------------------------------------------
@pytest.fixture(scope="module")
def monitors():
    from test_formats import small_monitors

    return small_monitors(("cartpole", "mountaincar"))  # (highway's import alone costs seconds)


@pytest.mark.parametrize("case", ("cartpole", "mountaincar"))
def test_the_overlay_holds_the_risk_on_the_source_times_and_the_layout_names_what_exists(
    case, monitors, tmp_path
):
    source = FORMATS / "1.3" / f"{case}.mcap"
    replayed = api.replay(monitors[case], [source], tmp_path, overlay=True)
    risk, rule = replayed.risk, monitors[case].rule
    steps = [(log_time, data) for _, log_time, data in messages(source, [TOPIC_STEP])]
    overlay = decoded(tmp_path / "risk.mcap", TOPIC_RISK)
    assert [log_time for log_time, _ in overlay] == [log_time for log_time, _ in steps]
    got = [(m.episode_id, m.t, m.score, m.p, m.alarm, m.threshold) for _, m in overlay]
    expected = list(
        zip(
            risk["episode_id"].tolist(),
            risk["t"].tolist(),
            risk["score"].tolist(),
            risk["p"].tolist(),
            risk["alarm"].tolist(),
            [rule.threshold] * len(risk),
            strict=True,
        )
    )
    assert got == expected
    assert {m.statistic for _, m in overlay} == {rule.statistic}
    # Each episode's first alarm as one foxglove.Log line, at that step's time.
    alarms = messages(tmp_path / "risk.mcap", ["/smarla/alarm"])
    first = replayed.decisions.dropna(subset=["alarm"])
    assert len(alarms) == len(first)
    time_of = {(m.episode_id, m.t): log_time for log_time, m in overlay}
    for (_, log_time, data), row in zip(alarms, first.itertuples(), strict=True):
        assert log_time == time_of[(row.episode_id, row.alarm)]
        assert (
            f"episode {row.episode_id}: alarm at step {row.alarm}" in Log.FromString(data).message
        )
    written = json.loads((tmp_path / "foxglove-layout.json").read_text())
    assert written == json.loads((LAYOUTS / f"{case}.json").read_text())  # the case's own
    assert not replayed.warnings


@pytest.mark.parametrize("case", CASES)
def test_each_shipped_layout_names_only_topics_and_fields_the_log_and_overlay_have(case, tmp_path):
    import pandas as pd

    from smarla_logs.logformat.overlay import overlay_bytes

    layout = json.loads((LAYOUTS / f"{case}.json").read_text())
    panels = {panel.split("!")[0] for panel in layout["configById"]}
    assert {"3D", "Plot", "Indicator", "RosOut"} <= panels
    named = named_paths(layout)
    assert (TOPIC_RISK, ("score",)) in named and (TOPIC_FOXGLOVE_SCENE, ()) in named
    assert any(topic == TOPIC_VALUES and fields[0] == "q_values" for topic, fields in named)
    overlay = tmp_path / "overlay.mcap"
    risk = pd.DataFrame(
        {
            "episode_id": [0],
            "t": [0],
            "p": [0.1],
            "score": [0.1],
            "alarm": [False],
            "unsafe": [False],
        }
    )
    overlay.write_bytes(
        overlay_bytes(risk, np.array([0]), statistic="upper", threshold=0.5, about={})
    )
    channels = channels_of(overlay) | channels_of(FORMATS / "1.3" / f"{case}.mcap")
    assert missing_paths(layout, channels) == []
    # The check can fail: a field no schema has, a topic no file has.
    layout["configById"]["Plot!state"]["paths"].append({"value": f"{TOPIC_VALUES}.state.nope"})
    layout["configById"]["3D!scene"]["topics"]["/elsewhere"] = {"visible": True}
    assert sorted(missing_paths(layout, channels)) == ["/elsewhere", f"{TOPIC_VALUES}.state.nope"]


@pytest.mark.parametrize("version", ("1.0", "1.2"))
def test_archived_logs_replay_to_the_same_decisions_and_overlay_on_their_own_times(
    version, monitors, tmp_path
):
    old = api.replay(
        monitors["cartpole"], [FORMATS / version / "cartpole.mcap"], tmp_path, overlay=True
    )
    new = api.replay(monitors["cartpole"], [FORMATS / "1.3" / "cartpole.mcap"])
    assert old.decisions.drop(columns="file").equals(new.decisions.drop(columns="file"))
    steps = [t for _, t, _ in messages(FORMATS / version / "cartpole.mcap", [TOPIC_STEP])]
    assert [t for t, _ in decoded(tmp_path / "risk.mcap", TOPIC_RISK)] == steps  # from 1970
    # No Foxglove channels in an archived log: the layout leaves their panels' paths out, said.
    layout = json.loads((tmp_path / "foxglove-layout.json").read_text())
    assert all(topic != TOPIC_VALUES for topic, _ in named_paths(layout))
    assert any("not in the logs" in warning for warning in old.warnings)


def test_the_cli_writes_the_overlay_and_refuses_it_by_file(monitors, tmp_path):
    monitor = tmp_path / "m.npz"
    monitors["cartpole"].save(monitor)
    source = FORMATS / "1.3" / "cartpole.mcap"
    result = run_cli(["replay", monitor, source, "--out", "out", "--overlay"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "out" / "risk.mcap").is_file()
    assert (tmp_path / "out" / "foxglove-layout.json").is_file()
    result = run_cli(
        ["replay", monitor, source, "--out", "by-file", "--overlay", "--jobs", "2"], tmp_path
    )
    assert result.returncode == 2 and "'--overlay'" in result.stderr
