"""A monitor knows the episodes it was fitted or calibrated on, by content: every verb that
judges it on logs refuses them as test results (a copied, renamed or rewritten log alike)
unless --allow-training-episodes, and then counts and marks them in every output."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest
from cli_misuses import REPO
from cli_run import run_cli
from synthetic import metadata, write_log

from smarla_logs import api
from smarla_logs.base.errors import MonitorError
from smarla_logs.corpus import load_corpus
from smarla_logs.logformat import LogWriter
from smarla_logs.monitors import TrainingEpisodesError
from smarla_logs.monitors.smarla import SafetyMonitor

REFUSED = "are ones the monitor was fitted or calibrated on (by content"


def rewrite(source, target, id_offset: int):
    """`source`'s episodes written anew: other ids and seeds, another agent name, the same
    steps (what a re-export or a conversion makes of a log)."""
    corpus = load_corpus([source])
    writer = LogWriter(target, metadata(n_actions=2, state_dim=3))
    for i in range(corpus.n_episodes):
        steps = corpus.episode_slice(i)
        states, q = corpus.states[steps], corpus.q_values[steps]
        episode = int(corpus.episode_id[i]) + id_offset
        writer.begin_episode(episode, seed=episode)
        for t in range(len(states)):
            writer.write_step(t, states[t], int(corpus.actions[steps][t]), q[t], reward=1.0)
        writer.end_episode(bool(corpus.unsafe[i]), "time_limit", 1.0, states[-1])
    writer.close()
    return target


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A monitor fitted (70%) and calibrated (30%) on train.mcap; fresh.mcap: other episodes;
    renamed.mcap a copy of train.mcap, rewritten.mcap its episodes under other ids."""
    folder = tmp_path_factory.mktemp("seen")
    train = write_log(folder / "train.mcap", [(i, 6, i % 3 == 0) for i in range(60)])
    SafetyMonitor.fit(load_corpus([train]), d=5.0, trees=3).save(folder / "monitor.npz")
    write_log(folder / "fresh.mcap", [(500 + i, 6, i % 3 == 0) for i in range(30)])
    shutil.copy(train, folder / "renamed.mcap")
    rewrite(train, folder / "rewritten.mcap", 10_000)
    return folder


def test_the_file_keeps_a_digest_per_episode_compactly(fitted) -> None:
    monitor = api.load_monitor(fitted / "monitor.npz")
    from smarla_logs.monitors.seen_episodes import decode

    digests = decode(monitor.info.episode_digests)
    assert len(np.unique(digests)) == 60  # the fit part and the calibration part, each once
    assert len(monitor.info.episode_digests) <= 12 * 60  # base64 of 8 bytes an episode


@pytest.mark.parametrize("name", ["train.mcap", "renamed.mcap", "rewritten.mcap"])
def test_every_judging_verb_refuses_training_episodes(fitted, tmp_path, name) -> None:
    monitor, logs = fitted / "monitor.npz", fitted / name
    for args in (
        ["replay", monitor, logs, "--out", tmp_path / "r"],
        ["evaluate", monitor, logs, "--out", tmp_path / "e"],
        ["check", monitor, logs],
    ):
        ran = run_cli(args, REPO)
        assert ran.returncode == 1, (args, ran.stdout, ran.stderr)
        assert f"60 of the 60 episodes given to {args[0]} {REFUSED}" in ran.stderr
        assert "--allow-training-episodes" in ran.stderr
    assert not (tmp_path / "r").exists() and not (tmp_path / "e").exists()
    for verb in (api.replay, api.check):  # the api refuses them alike
        with pytest.raises(TrainingEpisodesError, match="fitted or calibrated on"):
            verb(monitor, [logs])


def test_calibrate_refuses_a_rewritten_training_log_by_content(fitted, tmp_path) -> None:
    ran = run_cli(
        [
            "calibrate",
            fitted / "monitor.npz",
            fitted / "rewritten.mcap",
            "--out",
            tmp_path / "n.npz",
        ],
        REPO,
    )
    assert (
        ran.returncode == 1 and "60 of the 60 episodes are ones the monitor's model" in ran.stderr
    )
    with pytest.raises(MonitorError, match="by content"):
        api.calibrate(fitted / "monitor.npz", [fitted / "rewritten.mcap"])


def test_allowed_they_are_counted_and_marked_in_every_output(fitted, tmp_path) -> None:
    monitor = fitted / "monitor.npz"
    mixed = [fitted / "rewritten.mcap", fitted / "fresh.mcap"]
    allow = "--allow-training-episodes"
    replayed = run_cli(["replay", monitor, *mixed, "--out", tmp_path / "r", allow], REPO)
    assert replayed.returncode == 0, replayed.stderr
    assert "60 of 90 episodes are ones the monitor was fitted or calibrated on" in replayed.stderr
    decisions = pd.read_csv(tmp_path / "r" / "decisions.csv")
    rewritten = decisions.episode_id >= 10_000
    assert decisions.training_episode[rewritten].all() and rewritten.sum() == 60
    assert not decisions.training_episode[~rewritten].any()
    as_json = json.loads(
        run_cli(["replay", monitor, *mixed, "--out", tmp_path / "j", allow, "--json"], REPO).stdout
    )
    assert as_json["training_episodes"] == 60

    evaluated = run_cli(["evaluate", monitor, *mixed, "--out", tmp_path / "e", allow], REPO)
    assert evaluated.returncode == 0, evaluated.stderr
    summary = json.loads((tmp_path / "e" / "summary.json").read_text())
    assert summary["training_episodes"]["count"] == 60 and summary["training_episodes"]["of"] == 90
    assert sorted(summary["training_episodes"]["episode_ids"]) == list(range(10_000, 10_060))
    for page in ("index.md", "index.html"):
        assert "60 of 90 episodes are ones the monitor" in (tmp_path / "e" / page).read_text()

    checked = run_cli(["check", monitor, *mixed, allow, "--json"], REPO)
    assert checked.returncode in (0, 4, 5), checked.stderr
    assert json.loads(checked.stdout)["training_episodes"] == {
        "checked": True,
        "count": 60,
        "of": 90,
    }
    shown = run_cli(["check", monitor, *mixed, allow], REPO)
    assert "training episodes among them: 60 of 90" in shown.stdout


def test_fresh_episodes_are_judged_and_marked_false(fitted, tmp_path) -> None:
    replayed = api.replay(fitted / "monitor.npz", [fitted / "fresh.mcap"], tmp_path / "r")
    assert replayed.training_episodes == 0 and not replayed.warnings
    assert not replayed.decisions["training_episode"].any()


def test_an_old_monitor_file_loads_and_says_it_cannot_check(fitted, tmp_path) -> None:
    from forge_monitors import arrays_of
    from forge_monitors import rewrite as rewrite_monitor

    header, arrays = arrays_of(fitted / "monitor.npz")
    del header["info"]["episode_digests"]  # as files written before they were kept: no
    del header["episode_record"]  # record, and no mark that the fit wrote one
    rewrite_monitor(tmp_path / "old.npz", header, arrays)
    replayed = api.replay(tmp_path / "old.npz", [fitted / "train.mcap"])
    assert replayed.training_episodes is None
    assert any("cannot be checked" in warning for warning in replayed.warnings)
    assert replayed.decisions["training_episode"].isna().all()


def test_a_replay_by_file_refuses_counts_and_marks_them_as_one_process_does(
    fitted, tmp_path
) -> None:
    """By file (--jobs 2) each task finds its own log's seen episodes (the caller reads no
    log): the same refusal, in the same words, naming the same file; allowed, the same marks,
    count and warnings; for a file that records no digests, the same "cannot be checked"."""
    monitor, mixed = fitted / "monitor.npz", [fitted / "fresh.mcap", fitted / "rewritten.mcap"]
    here = run_cli(["replay", monitor, *mixed, "--out", tmp_path / "one"], REPO)
    there = run_cli(["replay", monitor, *mixed, "--out", tmp_path / "two", "--jobs", "2"], REPO)
    assert here.returncode == there.returncode == 1, there.stderr
    assert f"60 of the 90 episodes given to replay {REFUSED}" in there.stderr
    assert there.stderr == here.stderr and str(fitted / "rewritten.mcap") in there.stderr
    assert not (tmp_path / "two" / "decisions.csv").exists()

    from forge_monitors import arrays_of
    from forge_monitors import rewrite as rewrite_monitor

    header, arrays = arrays_of(monitor)
    del header["info"]["episode_digests"], header["episode_record"]  # as an old file
    rewrite_monitor(tmp_path / "old.npz", header, arrays)
    for given, count in ((monitor, 60), (tmp_path / "old.npz", None)):
        one = api.replay(given, mixed, tmp_path / f"a{count}", allow_training_episodes=True)
        with api.open_backend(None, 2):
            by_file = api.replay(given, mixed, tmp_path / f"b{count}", allow_training_episodes=True)
        assert by_file.partitions and not one.partitions  # by file, and in one process
        pd.testing.assert_frame_equal(by_file.decisions, one.decisions)
        assert by_file.training_episodes == one.training_episodes == count
        assert by_file.warnings == one.warnings and len(by_file.warnings) == 1


def test_a_comparison_refuses_test_logs_that_hold_its_training_episodes(fitted, tmp_path) -> None:
    # The training logs given hold the test episodes: said so, not that a monitor saw them.
    with pytest.raises(TrainingEpisodesError, match="these are the test episodes given as test"):
        api.compare([fitted / "train.mcap"], [fitted / "rewritten.mcap"], tmp_path / "c")
    assert not (tmp_path / "c").exists()


def toy_samples(tmp_path):
    """samples/toy/{train,test}: test/ holds train/'s 120 episodes, rewritten."""
    case = tmp_path / "samples" / "toy"
    (case / "train").mkdir(parents=True)
    (case / "test").mkdir()
    write_log(case / "train" / "a.mcap", [(i, 6, i % 3 == 0) for i in range(120)])
    rewrite(case / "train" / "a.mcap", case / "test" / "b.mcap", 1000)


def test_analyse_refuses_a_test_folder_holding_training_episodes_before_any_fit(tmp_path) -> None:
    toy_samples(tmp_path)
    ran = run_cli(["analyse", "samples", "--out", "out"], tmp_path)
    assert ran.returncode == 1 and "the monitor" not in ran.stderr  # no monitor yet
    assert "samples/toy/test: 120 of its 120 episodes are episodes of samples/toy/train" in (
        ran.stderr
    )
    assert not (tmp_path / "out").exists()  # refused before the work: nothing written


@pytest.mark.slow  # a whole analysis (fit, level search, report, recording): ~10 s
def test_analyse_allowed_marks_them_in_every_output(tmp_path) -> None:
    toy_samples(tmp_path)
    allowed = run_cli(
        [
            "analyse",
            "samples",
            "--out",
            "out",
            "--allow-training-episodes",
            "--model",
            "smarla",
            "--trees",
            "3",
        ],
        tmp_path,
    )
    assert allowed.returncode == 0, allowed.stderr
    assert (
        "toy**: 120 of its 120 test episodes are training episodes"
        in (tmp_path / "out" / "index.md").read_text()
    )
    decisions = pd.read_csv(tmp_path / "out" / "toy" / "replay" / "decisions.csv")
    assert decisions.training_episode.all()
    summary = json.loads((tmp_path / "out" / "toy" / "report" / "summary.json").read_text())
    assert summary["training_episodes"]["count"] == 120
