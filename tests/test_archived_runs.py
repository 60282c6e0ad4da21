"""Runs recorded long ago or by other tools: `smarla annotate` gives logs another agent's
Q-values, Minari datasets go both ways, and a dataset recorded with minari.DataCollector becomes
logs a monitor trains and replays on."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_cli

from smarla_logs import api
from smarla_logs.base.errors import RecordingError
from smarla_logs.corpus import load_corpus

pytestmark = pytest.mark.slow  # runs agents (torch) and records Minari datasets

TESTS = Path(__file__).resolve().parent
FORMATS = TESTS / "data" / "formats"
AGENTS = TESTS.parent / "recorders" / "shipped_agents"
COLUMNS = (
    "states", "actions", "q_values", "rewards", "offsets", "episode_id", "seed", "unsafe",
    "termination", "episode_return", "final_state", "reset",
)  # fmt: skip


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def minari_home(tmp_path, monkeypatch):
    import minari  # noqa: F401 - the minari extra is part of the README's test install

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "minari"


# -- annotate ---------------------------------------------------------------------------------
@pytest.mark.parametrize("version", ["1.0", "1.2"])
def test_annotating_with_the_recording_agent_gives_back_its_q_values(version, tmp_path) -> None:
    from recorders.annotate import annotate

    source = FORMATS / version / "cartpole.mcap"
    before = digest(source)
    (done,) = annotate([source], AGENTS / "cartpole.zip", tmp_path / "out")
    assert digest(source) == before  # the original untouched
    original, annotated = load_corpus([source]), load_corpus([done.written])
    assert np.allclose(annotated.q_values, original.q_values, rtol=1e-6, atol=1e-6)
    for column in set(COLUMNS) - {"q_values", "reset"}:
        assert np.array_equal(getattr(annotated, column), getattr(original, column)), column
    meta = annotated.metadata[0]
    provenance = meta.extra["annotation"]
    assert provenance["source_sha256"] == before and provenance["source_format"] in ("1", "1.2")
    assert meta.agent_sha256 == digest(AGENTS / "cartpole.zip") and meta.format_version == "1.3"
    # An annotation keeps the source's times: its start, 0 for the 1970-based formats.
    assert meta.start_time_ns == load_corpus([source]).metadata[0].start_time_ns


def test_a_wrong_observation_size_is_one_line_naming_both_and_writes_nothing(tmp_path) -> None:
    logs = [FORMATS / "1.2" / "cartpole.mcap", FORMATS / "1.2" / "highway.mcap"]
    args = ["annotate", *logs, "--agent", AGENTS / "cartpole.zip", "--out", tmp_path / "out"]
    result = run_cli(args, tmp_path)
    assert result.returncode == 1
    assert "highway.mcap: logged states have 25 numbers" in result.stderr
    assert "expects 4" in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not list((tmp_path / "out").glob("*.mcap"))  # checked before any log is written


def test_a_wrong_action_count_names_both_numbers(tmp_path, monkeypatch) -> None:
    from recorders.annotate import annotate

    (tmp_path / "three_actions.py").write_text(
        "import numpy as np\ndef q(obs):\n    return np.zeros(3)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(RecordingError, match="the log has 2 actions, .* gives 3 Q-values"):
        annotate([FORMATS / "1.2" / "cartpole.mcap"], "three_actions:q", tmp_path / "out")


def test_annotate_refuses_to_write_over_a_source(tmp_path) -> None:
    from recorders.annotate import annotate

    copy = tmp_path / "cartpole.mcap"
    copy.write_bytes((FORMATS / "1.2" / "cartpole.mcap").read_bytes())
    with pytest.raises(RecordingError, match="is one of the logs to annotate"):
        annotate([copy], AGENTS / "cartpole.zip", tmp_path)


# -- Minari -----------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["cartpole", "highway"])
def test_logs_to_minari_and_back_give_the_same_episodes(case, minari_home, tmp_path) -> None:
    import minari

    from recorders.minari_io import export_minari, import_minari

    source = FORMATS / "1.2" / f"{case}.mcap"
    export_minari([source], f"smarla/{case}-test-v0")
    dataset = minari.load_dataset(f"smarla/{case}-test-v0")  # as any offline-RL user would
    episode = next(dataset.iterate_episodes())
    assert len(episode.observations) == len(episode.actions) + 1 == len(episode.rewards) + 1
    assert dataset.total_episodes == 3
    imported = import_minari(f"smarla/{case}-test-v0", tmp_path / "back")
    original, back = load_corpus([source]), load_corpus(imported.files)
    for column in COLUMNS:
        assert np.array_equal(getattr(back, column), getattr(original, column)), column
    assert back.metadata[0].case == case and back.metadata[0].action_names == (
        original.metadata[0].action_names
    )


def test_import_without_q_values_or_a_label_says_what_is_missing(minari_home, tmp_path) -> None:
    dataset_id = collect_cartpole_dataset("test/cartpole-noq-v0", episodes=4)
    result = run_cli(["import", "minari", dataset_id, "--out", tmp_path / "a"], tmp_path)
    assert result.returncode == 1 and "--unsafe-when" in result.stderr
    args = ["import", "minari", dataset_id, "--unsafe-when", "terminated", "--out", tmp_path / "b"]
    result = run_cli(args, tmp_path)
    assert result.returncode == 1
    assert "a monitor needs an agent's Q-values" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    result = run_cli(["import", "minari", "nobody/nothing-v0", "--out", tmp_path / "c"], tmp_path)
    assert result.returncode == 1 and "no such local Minari dataset" in result.stderr


def collect_cartpole_dataset(dataset_id: str, episodes: int) -> str:
    """A dataset as a user would have recorded it: minari.DataCollector around a gymnasium env,
    the shipped agent driving (every third episode with random actions, which fall)."""
    import gymnasium as gym
    from minari import DataCollector

    from recorders.agents import load_agent

    agent = load_agent(AGENTS / "cartpole.zip")
    env = DataCollector(gym.make("CartPole-v1", max_episode_steps=120))
    rng = np.random.default_rng(0)
    for seed in range(episodes):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            greedy = int(np.argmax(agent.q_values(obs)))
            action = int(rng.integers(2)) if seed % 3 == 2 else greedy
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    env.create_dataset(dataset_id=dataset_id, algorithm_name="shipped DQN, some random")
    env.close()
    return dataset_id


def test_a_datacollector_dataset_imports_trains_and_replays(minari_home, tmp_path) -> None:
    dataset_id = collect_cartpole_dataset("test/cartpole-collected-v0", episodes=60)
    args = [
        "import", "minari", dataset_id, "--unsafe-when", "terminated",
        "--agent", AGENTS / "cartpole.zip", "--out", tmp_path / "logs",
    ]  # fmt: skip
    result = run_cli(args, tmp_path)
    assert result.returncode == 0, result.stderr
    corpus = load_corpus([tmp_path / "logs"])
    assert corpus.n_episodes == 60 and 10 <= corpus.unsafe.sum() <= 50
    assert corpus.metadata[0].extra["import"]["minari_dataset"] == dataset_id
    # 60 episodes calibrate a 20% budget (a 5% one needs 19 safe calibration episodes)
    fitted = api.fit(corpus, settings=api.FitSettings(false_alarm_rate=0.2))
    decisions = api.replay(fitted.monitor, corpus, allow_training_episodes=True).decisions
    alarmed, unsafe = decisions["alarm"].notna(), decisions["unsafe"].astype(bool)
    assert (alarmed & unsafe).sum() >= unsafe.sum() // 4  # falls are seen coming
    assert (alarmed & ~unsafe).sum() <= 0.3 * (~unsafe).sum()


def test_the_cli_exports_a_dataset_minari_loads(minari_home, tmp_path) -> None:
    import minari

    args = ["export", "minari", FORMATS / "1.2", "--dataset-id", "smarla/formats-v0"]
    result = run_cli(args, tmp_path)
    assert result.returncode == 1  # three cases in one folder: one dataset is one case
    assert "case" in result.stderr and len(result.stderr.strip().splitlines()) == 1
    args = [
        "export",
        "minari",
        FORMATS / "1.2" / "mountaincar.mcap",
        "--dataset-id",
        "smarla/mountaincar-v0",
    ]
    result = run_cli(args, tmp_path)
    assert result.returncode == 0, result.stderr
    assert minari.load_dataset("smarla/mountaincar-v0").total_episodes == 3
