"""Recording real episodes: labels agree with states, reproducibility, crash safety, bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_cli
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from smarla_logs.corpus import load_corpus
from smarla_logs.logformat import read_log

pytestmark = pytest.mark.slow  # records episodes with real agents


def smarla(*args: str) -> subprocess.CompletedProcess:
    """`smarla ARGS` through the entry point in this process (cli_run.py): a process of its own
    would import torch again for each command."""
    return run_cli(args, Path(__file__).resolve().parent)


def decode_plain(path: Path) -> tuple[list, list]:
    """Steps and episode ends decoded with mcap + mcap-protobuf-support only."""
    steps, ends = [], []
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, message in reader.iter_decoded_messages():
            if channel.topic == "/smarla/step":
                steps.append(message)
            elif channel.topic == "/smarla/episode_end":
                ends.append(message)
    return steps, ends


def test_cartpole_recording_decodes_with_plain_mcap_and_labels_match(tmp_path: Path) -> None:
    # 12 episodes of seed 0: the shipped agent fails the fifth (sample_logs' first training log).
    result = smarla("record", "cartpole", "--episodes", "12", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    (path,) = sorted(tmp_path.glob("*.mcap"))
    steps, ends = decode_plain(path)
    assert len(ends) == 12
    assert all(len(step.q_values) == 2 for step in steps)
    steps_per_episode: dict[int, int] = {}
    for step in steps:
        steps_per_episode[step.episode_id] = steps_per_episode.get(step.episode_id, 0) + 1
    for end in ends:
        assert steps_per_episode[end.episode_id] == end.length
        assert end.unsafe == (abs(end.final_state[0]) > 2.4)
    labels = {end.unsafe for end in ends}
    assert labels == {True, False}, "the shipped agent should fail in some of 12 episodes"


def test_mountaincar_label_iff_left_border(tmp_path: Path, mountaincar_agent: Path) -> None:
    from recorders.recorder import record

    (path,) = record("mountaincar", mountaincar_agent, 40, 0, out_dir=tmp_path)
    _, ends = decode_plain(path)
    assert all(end.unsafe == (end.final_state[0] <= -1.2) for end in ends)
    assert any(end.unsafe for end in ends) and not all(end.unsafe for end in ends)
    assert {end.termination for end in ends if end.unsafe} == {"left_border"}


def test_same_seed_and_agent_give_identical_files(tmp_path: Path, cartpole_agent: Path) -> None:
    from recorders.recorder import record

    (first,) = record("cartpole", cartpole_agent, 6, 123, out_dir=tmp_path / "a")
    (second,) = record("cartpole", cartpole_agent, 6, 123, out_dir=tmp_path / "b")
    assert first.read_bytes() == second.read_bytes()
    (other,) = record("cartpole", cartpole_agent, 6, 124, out_dir=tmp_path / "c")
    assert read_log(other)[1].episode_id.tolist() == list(range(124, 130))


def test_parallel_shards_equal_serial_recording(tmp_path: Path, cartpole_agent: Path) -> None:
    from recorders.recorder import record

    serial = record("cartpole", cartpole_agent, 6, 5, out_dir=tmp_path / "s", shard_size=3)
    told = []  # each finished episode, as the workers finish it (backends.notify)
    parallel = record(
        "cartpole", cartpole_agent, 6, 5, out_dir=tmp_path / "p", shard_size=3, jobs=2,
        on_episode=told.append,
    )  # fmt: skip
    assert [p.read_bytes() for p in serial] == [p.read_bytes() for p in parallel]
    assert len(told) == 6 and sum(told) == load_corpus([tmp_path / "p"]).unsafe.sum()
    assert load_corpus([tmp_path / "p"]).episode_id.tolist() == list(range(5, 11))


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["record", "mountaincar", "--agent", "{agents}/cartpole.zip", "--out", "{tmp}/x"],
            "expects observations of shape (4,), mountaincar gives (2,)",
        ),
        (["record", "cartpole", "--out", "{tmp}/afile/sub"], "cannot create output folder"),
        (["inspect", "{tmp}/afile"], "afile: not an MCAP file"),
        (["inspect", "{tmp}/missing.mcap"], "missing.mcap: no such file"),
    ],
)
def test_bad_input_gives_one_clear_line(tmp_path: Path, args: list[str], message: str) -> None:
    (tmp_path / "afile").write_text("not a log")
    agents = Path(__file__).resolve().parents[1] / "recorders" / "shipped_agents"
    result = smarla(*[a.format(tmp=tmp_path, agents=agents) for a in args])
    assert result.returncode == 1
    assert message in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_inspect_reports_damage_and_json(tmp_path: Path, cartpole_agent: Path) -> None:
    from recorders.recorder import record

    (path,) = record("cartpole", cartpole_agent, 4, 0, out_dir=tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 3 // 4])
    result = smarla("inspect", "--check", str(path))
    assert result.returncode == 3
    assert "lost" in result.stdout
    result = smarla("inspect", "--json", str(path))
    assert result.returncode == 0
    import json

    summary = json.loads(result.stdout)
    assert summary["total"]["episodes"] < 4 and not summary["files"][0]["footer_found"]
    # No footer, every episode read whole: nothing counts the ones after the end, exit 3; an
    # intact file: exit 0.
    from synthetic import write_log

    unfinished = write_log(tmp_path / "unfinished.mcap", [(1, 3, False)], finish=False)
    result = smarla("inspect", "--check", str(unfinished))
    assert result.returncode == 3 and "the file ends without its summary" in result.stdout
    assert "no footer: the file ends at byte" in result.stdout
    whole = write_log(tmp_path / "whole.mcap", [(1, 3, False)])
    assert smarla("inspect", "--check", str(whole)).returncode == 0


def test_rerun_mcap_convert_decodes_step_fields(tmp_path: Path, cartpole_agent: Path) -> None:
    from rerun.chunk import RrdReader

    from recorders.recorder import record

    (path,) = record("cartpole", cartpole_agent, 2, 0, out_dir=tmp_path)
    rrd = tmp_path / "log.rrd"
    subprocess.run(
        [sys.executable, "-m", "rerun", "mcap", "convert", str(path), "-o", str(rrd)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    q_values = []
    for chunk in RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == "/smarla/step" and "smarla.v1.Step:message" in batch.schema.names:
            for row in batch.column("smarla.v1.Step:message").to_pylist():
                q_values.extend(message["q_values"] for message in row)
    _, columns, _ = read_log(path)
    np.testing.assert_array_equal(np.array(q_values), columns.q_values)


def test_highway_logs_carry_every_vehicle_each_step(tmp_path: Path) -> None:
    from recorders.recorder import record
    from smarla_logs.logformat.scene_reader import read_scenes

    agent = Path(__file__).resolve().parents[1] / "recorders" / "shipped_agents" / "highway.zip"
    (path,) = record("highway", agent, 3, 0, out_dir=tmp_path)
    _, columns, report = read_log(path)
    assert report.intact and columns.q_values.shape[1] == 5 and columns.states.shape[1] == 25
    scenes = read_scenes(path)
    assert len(scenes.static.lines) == 4 and scenes.static.view[:2] == (-40.0, 80.0)
    for i, episode_id in enumerate(columns.episode_id.tolist()):
        frames = scenes.frames[episode_id]
        assert len(frames) == columns.offsets[i + 1] - columns.offsets[i]
        ego, *others = frames[0].boxes
        assert ego.agent and ego.x == 0.0 and others and not any(b.agent for b in others)
        assert columns.states[columns.offsets[i], 0] == 1.0  # the ego row's presence
        assert columns.unsafe[i] == (columns.termination[i] == "collision")
