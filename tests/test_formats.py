"""Every released log format reads whole, forever: the committed corpus of each (tests/data/
formats, recorded once by the release that wrote it) is intact, holds the same episodes in every
version, and draws its scene in `smarla viz` as it did when it was written."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_cli

from smarla_logs import api
from smarla_logs.base.errors import LogFormatError
from smarla_logs.corpus import load_corpus
from smarla_logs.logformat import LogWriter
from smarla_logs.logformat.schema import RELEASED_VERSIONS

TESTS = Path(__file__).resolve().parent
DATA = TESTS / "data" / "formats"
SAMPLES = TESTS.parent / "sample_logs"
VERSIONS = ("1.0", "1.1", "1.2", "1.3")
CASES = ("cartpole", "mountaincar", "highway")
COLUMNS = (
    "states", "actions", "q_values", "rewards", "offsets", "episode_id", "seed", "unsafe",
    "termination", "episode_return", "final_state",
)  # fmt: skip


def log(version: str, case: str) -> Path:
    return DATA / version / f"{case}.mcap"


def test_every_released_version_has_its_corpus() -> None:
    assert len(RELEASED_VERSIONS) == len(VERSIONS)  # a new format adds a folder here
    for version in VERSIONS:
        for case in CASES:
            assert log(version, case).is_file()


@pytest.mark.parametrize("version", VERSIONS)
def test_inspect_check_finds_each_intact(version, tmp_path) -> None:
    result = run_cli(["inspect", "--check", DATA / version], tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    # inspect names the version each file was written in (1.0 wrote its format_version as "1").
    files = json.loads(run_cli(["inspect", "--json", DATA / version], tmp_path).stdout)["files"]
    assert {f["format_version"] for f in files} == {"1" if version == "1.0" else version}
    wall_clock = tuple(map(int, version.split("."))) >= (1, 3)  # 1.3 added the start
    assert {f["start_time_ns"] > 0 for f in files} == {wall_clock}


@pytest.mark.parametrize("case", CASES)
def test_every_version_reads_the_same_episodes(case) -> None:
    corpora = {version: load_corpus([log(version, case)]) for version in VERSIONS}
    newest = corpora[VERSIONS[-1]]
    assert newest.n_episodes == 3 and newest.unsafe.sum() == 1
    for version, corpus in corpora.items():
        for column in COLUMNS:
            assert np.array_equal(getattr(corpus, column), getattr(newest, column)), (
                version,
                column,
            )
        old, new = corpus.metadata[0], newest.metadata[0]
        assert (old.case, old.action_names, old.state_fields, old.agent_sha256) == (
            new.case,
            new.action_names,
            new.state_fields,
            new.agent_sha256,
        )


def small_monitors(cases) -> dict:
    """A small monitor per case, from 200 of its sample training episodes (test_foxglove's
    too): none of those the format corpora hold. They were recorded from training seeds, so the
    training logs hold the same episodes, and a monitor fitted on them would refuse to replay
    them as unseen."""
    monitors = {}
    for case in cases:
        train = load_corpus([SAMPLES / case / "train"])
        archived = {int(e) for v in VERSIONS for e in load_corpus([log(v, case)]).episode_id}
        unseen = [i for i, e in enumerate(train.episode_id.tolist()) if e not in archived]
        monitors[case] = api.fit(
            train.subset(unseen[:200]), settings=api.FitSettings(model="smarla", d=1.0, trees=5)
        ).monitor
    return monitors


@pytest.fixture(scope="module")
def monitors():
    return small_monitors(CASES)


def boxes(frame) -> np.ndarray:
    return np.array([(b.x, b.y, b.width, b.height, b.agent) for b in frame.boxes], dtype=float)


@pytest.mark.parametrize("case", CASES)
def test_viz_draws_every_versions_scene(case, monitors, tmp_path) -> None:
    drawn = {}
    for version in VERSIONS:
        ids = load_corpus([log(version, case)]).episode_id.tolist()
        shown = api.viz(monitors[case], [log(version, case)], tmp_path / f"{version}.rrd", ids)
        assert (tmp_path / f"{version}.rrd").stat().st_size > 0
        for view in shown.views:
            assert view.static_scene is not None, (version, view.episode_id)
            assert len(view.scene_frames) == view.length, (version, view.episode_id)
            assert all(frame.boxes for frame in view.scene_frames)
        drawn[version] = shown.views
    newest = drawn[VERSIONS[-1]]
    for version, views in drawn.items():  # the same picture, whichever release wrote the log
        for view, new in zip(views, newest, strict=True):
            for frame, new_frame in zip(view.scene_frames, new.scene_frames, strict=True):
                assert np.allclose(boxes(frame), boxes(new_frame), atol=1e-4), version
            assert len(view.static_scene.lines) == len(new.static_scene.lines)


def test_a_log_newer_than_the_reader_is_one_line_naming_both_versions(tmp_path) -> None:
    from synthetic import metadata

    newer = tmp_path / "newer.mcap"
    with LogWriter(newer, replace(metadata(), format_version="1.9")) as writer:
        writer.begin_episode(0, 0)
        writer.write_step(0, np.zeros(3), 0, np.zeros(2), reward=0.0)
        writer.end_episode(False, "x", 0.0, np.zeros(3))
    with pytest.raises(LogFormatError, match=r"format version 1\.9 is newer .*\(up to 1\.3\)"):
        load_corpus([newer])
    result = run_cli(["inspect", newer], tmp_path)
    assert result.returncode == 1
    assert result.stderr.count("\n") == 1 and "1.9" in result.stderr and "1.3" in result.stderr


@pytest.mark.parametrize("version", VERSIONS)
def test_a_cut_log_keeps_the_scene_of_its_complete_episodes(version, tmp_path) -> None:
    from smarla_logs.logformat.scene_reader import read_scenes

    cut = tmp_path / "cut.mcap"
    data = log(version, "highway").read_bytes()
    cut.write_bytes(data[: len(data) // 2])  # inside the episodes (1.3's summary is larger)
    corpus = load_corpus([cut])
    assert 1 <= corpus.n_episodes < 3  # the reader's complete episodes
    scenes = read_scenes(cut)
    for e, episode_id in enumerate(corpus.episode_id.tolist()):
        assert len(scenes.frames[episode_id]) == corpus.lengths[e]


def test_same_episodes_tells_a_rerecording_from_other_episodes(tmp_path) -> None:
    """tools/same_episodes.py, as sample_logs/README.md runs it: the same episodes in two
    formats are the same; other ids, a flipped action or a Q-value moved past float32 rounding
    are not, each named."""
    import subprocess
    import sys

    tool = TESTS.parent / "tools" / "same_episodes.py"

    def compare(old: Path, new: Path) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, str(tool), str(old), str(new)], capture_output=True, text=True
        )

    same = compare(log("1.2", "cartpole"), log("1.3", "cartpole"))
    assert same.returncode == 0 and "the same episodes" in same.stdout, same.stdout + same.stderr
    assert "q_values: equal, bit for bit" in same.stdout
    other = compare(log("1.3", "cartpole"), log("1.3", "mountaincar"))
    assert other.returncode == 1 and "ids only in old: 3 [3, 4, 5]" in other.stdout, other.stdout
    corpus = load_corpus([log("1.3", "cartpole")])
    meta, episodes = corpus.metadata[0], []
    for e in range(corpus.n_episodes):
        steps = corpus.episode_slice(e)
        q = corpus.q_values[steps].copy()
        actions = corpus.actions[steps].copy()
        if e == 1:
            actions[5] = 1 - actions[5]
        if e == 2:
            q[0] *= 1 + 1e-3
        episodes.append((e, steps, q, actions))
    changed = tmp_path / "changed.mcap"
    with LogWriter(changed, meta) as writer:
        for e, steps, q, actions in episodes:
            writer.begin_episode(int(corpus.episode_id[e]), int(corpus.seed[e]))
            for t, row in enumerate(range(steps.start, steps.stop)):
                writer.write_step(
                    t, corpus.states[row], int(actions[t]), q[t], reward=corpus.rewards[row]
                )
            writer.end_episode(
                bool(corpus.unsafe[e]), str(corpus.termination[e]),
                float(corpus.episode_return[e]), corpus.final_state[e],
            )  # fmt: skip
    differs = compare(log("1.3", "cartpole"), changed)
    assert differs.returncode == 1, differs.stdout + differs.stderr
    assert "actions differ in episode 4: 1 of" in differs.stdout
    assert "the first at t=5" in differs.stdout
    assert "q_values: differ in 1 of" in differs.stdout and "(1 episodes [5])" in differs.stdout


@pytest.mark.parametrize("case", CASES)
def test_the_sample_logs_are_the_current_format_and_their_test_logs_open_in_foxglove(case) -> None:
    """Issue 49: the logs a newcomer opens first are of the current format, and every test log
    carries its scene and the Foxglove channels (replay --overlay's layout, Foxglove's 3D
    panel); training logs carry neither (sample_logs/README.md: nothing draws them)."""
    from smarla_logs.logformat import FORMAT_VERSION
    from smarla_logs.logformat.schema import (
        TOPIC_FOXGLOVE_SCENE,
        TOPIC_FOXGLOVE_STATIC,
        TOPIC_SCENE_FRAMES,
        TOPIC_VALUES,
    )
    from smarla_logs.logformat.timeline import channels_in

    viewing = {TOPIC_FOXGLOVE_SCENE, TOPIC_FOXGLOVE_STATIC, TOPIC_VALUES, TOPIC_SCENE_FRAMES}
    for split in ("train", "test"):
        files = sorted((SAMPLES / case / split).glob("*.mcap"))
        assert files, (case, split)
        for metadata in load_corpus([SAMPLES / case / split]).metadata:
            assert metadata.format_version == FORMAT_VERSION, (case, split)
        for path in files:
            topics = set(channels_in(path))
            if split == "test":
                assert viewing <= topics, (path, viewing - topics)
            else:
                assert not topics & viewing, (path, topics & viewing)
