"""The fit's memory bound (issue 50): logs holding more steps than --max-steps are fitted on an
episode-stratified sample of them, read without the rest, said in one line and recorded in the
monitor file; the sample is split and calibrated as any logs, on whole episodes."""

from __future__ import annotations

import numpy as np
import pytest
from cli_run import run_cli
from repo_paths import SAMPLES

import smarla_logs.corpus as corpus_module
from smarla_logs import api
from smarla_logs.base.errors import CorpusError, SettingsError
from smarla_logs.corpus import CorpusSample, load_corpus, stratified_episodes
from smarla_logs.monitors import load_monitor, seen_by

HIGHWAY = SAMPLES / "highway" / "train"  # 800 episodes, 23,076 steps, 58 unsafe
BUDGET = 8000


@pytest.fixture(scope="module")
def highway():
    return load_corpus([HIGHWAY])


def test_a_sample_keeps_both_labels_in_proportion_within_the_budget() -> None:
    rng = np.random.default_rng(0)
    unsafe = rng.random(5000) < 0.06
    lengths = np.where(unsafe, rng.integers(5, 60, 5000), rng.integers(50, 200, 5000))
    for budget in (3000, 40_000, 200_000):
        chosen = stratified_episodes(unsafe, lengths, budget, seed=3)
        assert lengths[chosen].sum() <= budget
        assert np.array_equal(chosen, np.unique(chosen))  # sorted, each episode once
        kept = unsafe[chosen]
        assert kept.sum() >= 2 and (~kept).sum() >= 2
        share = len(chosen) / len(unsafe)  # the same share of each label, to an episode
        assert abs(kept.sum() - share * unsafe.sum()) <= 2
        assert abs((~kept).sum() - share * (~unsafe).sum()) <= 2
    assert np.array_equal(stratified_episodes(unsafe, lengths, 40_000, 3), chosen_again(3))
    assert not np.array_equal(chosen_again(3), chosen_again(4))
    everything = stratified_episodes(unsafe, lengths, int(lengths.sum()), seed=3)
    assert np.array_equal(everything, np.arange(5000))
    with pytest.raises(CorpusError, match="cannot hold 2 episodes of each label"):
        stratified_episodes(unsafe, lengths, 10, seed=3)


def chosen_again(seed: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    unsafe = rng.random(5000) < 0.06
    lengths = np.where(unsafe, rng.integers(5, 60, 5000), rng.integers(50, 200, 5000))
    return stratified_episodes(unsafe, lengths, 40_000, seed)


def test_logs_over_the_budget_are_read_as_a_sample_of_whole_episodes(highway, monkeypatch) -> None:
    returned = []
    selected = corpus_module._selected_task

    def spied(item):
        part = selected(item)
        returned.append(part[1].offsets[-1])  # the steps a file's task hands back
        return part

    monkeypatch.setattr(corpus_module, "_selected_task", spied)
    sample = load_corpus([HIGHWAY], max_steps=BUDGET, seed=1)
    assert sample.n_steps <= BUDGET and sum(returned) == sample.n_steps  # nothing more read in
    assert sample.sample == CorpusSample(
        max_steps=BUDGET, seed=1, episodes=sample.n_episodes, steps=sample.n_steps,
        unsafe=int(sample.unsafe.sum()), of_episodes=800, of_steps=highway.n_steps,
        of_unsafe=int(highway.unsafe.sum()),
    )  # fmt: skip
    index = {int(e): i for i, e in enumerate(highway.episode_id)}
    for k, episode_id in enumerate(sample.episode_id):
        whole = highway.episode_slice(index[int(episode_id)])
        assert np.array_equal(sample.q_values[sample.episode_slice(k)], highway.q_values[whole])
    in_memory = highway.within(BUDGET, seed=1)  # a corpus given whole: the same sample
    assert np.array_equal(in_memory.episode_id, sample.episode_id)
    assert in_memory.sample == sample.sample
    assert load_corpus([HIGHWAY], max_steps=highway.n_steps).sample is None  # within: all


def test_the_sample_is_fitted_and_calibrated_on_whole_episodes(highway) -> None:
    fitted = api.fit([HIGHWAY], settings=api.FitSettings(max_steps=BUDGET, seed=2))
    monitor, sample = fitted.monitor, fitted.corpus
    assert sample.sample is not None and monitor.info.sample == sample.sample.to_record()
    report = monitor.info.holdout_report
    assert report.n_train + report.n_test == sample.n_episodes
    assert monitor.info.train_episodes == report.n_train
    calibration = sample.subset(report.test_episodes)
    assert monitor.rule.calibration_episodes == calibration.n_episodes
    index = {int(e): i for i, e in enumerate(highway.episode_id)}
    lengths = highway.lengths[[index[int(e)] for e in calibration.episode_id]]
    assert np.array_equal(calibration.lengths, lengths)  # every step of each
    seen = seen_by(monitor.info, highway)  # fitted or calibrated on: the sample, no more
    assert seen.count == sample.n_episodes


def test_the_budget_is_said_in_one_line_and_kept_in_the_monitor_file(tmp_path) -> None:
    result = run_cli(
        ["train", HIGHWAY, "--out", tmp_path / "m.npz", "--max-steps", BUDGET, "-q"], tmp_path
    )
    assert result.returncode == 0, result.stderr
    notes = [line for line in result.stderr.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and "more than --max-steps 8000: " in notes[0]  # as it is typed
    assert "of their 800 episodes" in notes[0] and "calibrated on whole episodes" in notes[0]
    record = load_monitor(tmp_path / "m.npz").info.sample
    assert record["max_steps"] == BUDGET and record["of_episodes"] == 800
    assert record["steps"] <= BUDGET
    shown = run_cli(["inspect", tmp_path / "m.npz"], tmp_path)
    assert f"{record['episodes']:,} of the logs' 800 episodes" in shown.stdout
    whole = run_cli(["train", HIGHWAY, "--out", tmp_path / "w.npz", "-q"], tmp_path)
    assert "note:" not in whole.stderr and load_monitor(tmp_path / "w.npz").info.sample is None


def test_the_budget_is_a_setting_checked_when_made() -> None:
    with pytest.raises(SettingsError, match="max_steps"):
        api.FitSettings(max_steps=0)
    assert api.FitSettings(max_steps=None).params() == api.FitSettings().params()
    with pytest.raises(ValueError, match="sample record"):
        CorpusSample.from_record({"max_steps": 1})


@pytest.mark.slow  # starts two worker processes
def test_the_sample_is_drawn_in_the_tasks_that_read_the_logs() -> None:
    """By file tasks (local processes here, Ray alike): each returns its file's sampled
    episodes only, and the sample is the one drawn in this process."""
    from smarla_logs.io import backends

    here = load_corpus([HIGHWAY], max_steps=BUDGET, seed=4)
    with backends.opened("processes", jobs=2):
        there = load_corpus([HIGHWAY], max_steps=BUDGET, seed=4)
    assert there.sample == here.sample
    assert np.array_equal(there.episode_id, here.episode_id)
    assert np.array_equal(there.q_values, here.q_values)
