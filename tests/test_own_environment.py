"""A case the project does not ship (tests/acrobot_plugin.py: Acrobot-v1, a numpy agent, a speed
limit), through each way in: the generic CLI route, a plug-in case, and the recording wrapper in
a user's own loop. Trained, replayed, evaluated and visualised with no package change: the run of
docs/your-own-environment.md (tests/test_your_own_environment_doc.py) does that on Acrobot."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rrd_print import rrd_print

from smarla_logs.base.errors import RecordingError
from smarla_logs.corpus import load_corpus

TESTS = Path(__file__).resolve().parent
N_EPISODES = 24


def smarla(*args: str, cwd: Path = TESTS, check: bool = True) -> subprocess.CompletedProcess:
    """`smarla ARGS` in this process (cli_run.py)."""
    from cli_run import run_cli

    result = run_cli(args, cwd, columns=200)
    if check:
        assert result.returncode == 0, result.stderr + result.stdout
    return result


def columns_of(folder: Path):
    corpus = load_corpus([folder], use_cache=False)
    order = np.argsort(corpus.episode_id)
    return corpus, order


def assert_same_episodes(a: Path, b: Path) -> None:
    (ca, oa), (cb, ob) = columns_of(a), columns_of(b)
    assert ca.n_episodes == cb.n_episodes == N_EPISODES
    for name in ("episode_id", "unsafe", "termination", "seed"):
        np.testing.assert_array_equal(getattr(ca, name)[oa], getattr(cb, name)[ob], err_msg=name)
    for index_a, index_b in zip(oa, ob, strict=True):
        part_a, part_b = ca.episode_slice(index_a), cb.episode_slice(index_b)
        np.testing.assert_array_equal(ca.states[part_a], cb.states[part_b])
        np.testing.assert_array_equal(ca.q_values[part_a], cb.q_values[part_b])
        np.testing.assert_array_equal(ca.actions[part_a], cb.actions[part_b])


@pytest.fixture(scope="module")
def three_routes(tmp_path_factory) -> dict[str, Path]:
    """The same 24 episodes recorded three ways."""
    import gymnasium as gym

    from recorders.wrapper import RecordEpisodes

    root = tmp_path_factory.mktemp("routes")
    agent_and_size = ("--agent", "acrobot_plugin:q_values", "--episodes", str(N_EPISODES),
                      "--shard-size", "12", "--jobs", "2")  # fmt: skip
    rule = ("--env", "Acrobot-v1", "--unsafe-when", "acrobot_plugin:overspeed")
    generic = smarla("record", *rule, *agent_and_size, "--out", str(root / "generic"))
    plugin = smarla("record", "acrobot_plugin:CASE", *agent_and_size, "--out", str(root / "plugin"))
    for result in (generic, plugin):  # both could run in parallel: no fallback warning
        assert "one process" not in result.stderr
    sys.path.insert(0, str(TESTS))
    try:
        import acrobot_plugin
    finally:
        sys.path.remove(str(TESTS))
    (root / "wrapper").mkdir()
    env = RecordEpisodes(
        gym.make("Acrobot-v1"),
        acrobot_plugin.q_values,
        root / "wrapper" / "mine.mcap",
        case=acrobot_plugin.CASE,
    )
    for seed in range(N_EPISODES):  # the user's own loop
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            action = int(np.argmax(acrobot_plugin.q_values(obs)))
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    env.close()
    assert env.episodes_written == N_EPISODES
    return {"generic": root / "generic", "plugin": root / "plugin", "wrapper": root / "wrapper"}


@pytest.mark.slow
def test_the_three_routes_log_the_same_episodes(three_routes) -> None:
    from smarla_logs.logformat.scene_reader import read_scenes

    assert_same_episodes(three_routes["generic"], three_routes["plugin"])
    assert_same_episodes(three_routes["plugin"], three_routes["wrapper"])
    generic, _ = columns_of(three_routes["generic"])
    meta = generic.metadata[0]
    assert meta.env_id == "Acrobot-v1" and meta.n_actions == 3
    assert meta.state_fields == tuple(f"obs_{i}" for i in range(6))
    assert 0 < generic.unsafe.sum() < N_EPISODES
    assert set(generic.termination[generic.unsafe]) == {"overspeed"}
    # The plug-in's scene is in its logs and the wrapper's, alike; the generic route has none.
    (plugin_file,) = sorted(three_routes["plugin"].glob("*-000.mcap"))
    from_plugin = read_scenes(plugin_file)
    from_wrapper = read_scenes(three_routes["wrapper"] / "mine.mcap")
    np.testing.assert_allclose(from_plugin.static.view, (-2.2, 2.2, -2.2, 2.2), rtol=1e-6)
    assert [len(f.lines[0].points) for f in from_plugin.frames[0]] == [3] * len(
        from_wrapper.frames[0]
    )
    assert from_plugin.frames[0][5] == from_wrapper.frames[0][5]
    assert read_scenes(sorted(three_routes["generic"].glob("*.mcap"))[0]).empty


# -- checks before the first step -------------------------------------------------------------
def acrobot_case(**changes):
    from dataclasses import replace

    sys.path.insert(0, str(TESTS))
    try:
        import acrobot_plugin
    finally:
        sys.path.remove(str(TESTS))
    return replace(acrobot_plugin.CASE, **changes), acrobot_plugin


def test_counts_that_differ_from_the_spaces_are_refused_naming_both(tmp_path) -> None:
    from recorders.agents import CallableAgent
    from recorders.recorder import record

    case, plugin = acrobot_case(state_fields=("a", "b", "c"))
    with pytest.raises(RecordingError, match="names 3 state fields but .* have 6 values"):
        record(case, CallableAgent(plugin.q_values), 1, 0, out_dir=tmp_path)
    case, _ = acrobot_case(action_names=("left", "right"))
    with pytest.raises(RecordingError, match="names 2 actions but its env has 3"):
        record(case, CallableAgent(plugin.q_values), 1, 0, out_dir=tmp_path)
    case, _ = acrobot_case()
    four = CallableAgent(lambda obs: np.zeros(4), name="four")
    with pytest.raises(RecordingError, match="gives 4 Q-values but .* has 3 actions"):
        record(case, four, 1, 0, out_dir=tmp_path)
    assert not list(tmp_path.iterdir())  # refused before any file was made


def test_an_unpicklable_case_records_in_one_process_with_a_warning(tmp_path) -> None:
    from recorders.agents import CallableAgent
    from recorders.cases.base import outcome_of
    from recorders.recorder import record

    case, plugin = acrobot_case(classify=lambda env, o, te, tr, info, t: outcome_of(te, tr, False))
    warnings = []
    files = record(
        case, CallableAgent(plugin.q_values), 4, 0, out_dir=tmp_path, shard_size=2, jobs=2,
        on_warning=warnings.append,
    )  # fmt: skip
    assert len(files) == 2 and len(warnings) == 1 and "one process" in warnings[0]
    assert load_corpus([tmp_path], use_cache=False).n_episodes == 4


def test_start_states_start_the_episodes_and_are_logged(tmp_path) -> None:
    from recorders.agents import CallableAgent
    from recorders.recorder import record
    from smarla_logs.logformat.reader import read_log

    case, plugin = acrobot_case()
    starts = [{"state": [0.1 * i, 0.0, 0.0, 0.0]} for i in range(3)]
    (path,) = record(case, CallableAgent(plugin.q_values), 3, 0, out_dir=tmp_path, starts=starts)
    _, columns, _ = read_log(path)
    for i in range(3):  # obs = cos/sin of the set angles
        first = columns.states[columns.offsets[i]]
        np.testing.assert_allclose(first[:2], [np.cos(0.1 * i), np.sin(0.1 * i)])
    with pytest.raises(RecordingError, match="3 start states for 4 episodes"):
        record(case, CallableAgent(plugin.q_values), 4, 0, out_dir=tmp_path / "more", starts=starts)


def test_the_cli_says_what_is_wrong_with_a_generic_route(tmp_path) -> None:
    cases = [
        (["--env", "Acrobot-v1", "--agent", "x:y"], "--env needs --unsafe-when"),
        (["--env", "Acrobot-v1", "--unsafe-when", "bogus", "--agent", "acrobot_plugin:q_values"],
         "--unsafe-when 'bogus'"),
        (["--env", "NoSuchEnv-v9", "--unsafe-when", "terminated",
          "--agent", "acrobot_plugin:q_values"], "NoSuchEnv"),
        (["--env", "MountainCarContinuous-v0", "--unsafe-when", "terminated",
          "--agent", "acrobot_plugin:q_values"], "discrete action space"),
        (["nosuchcase"], "unknown case 'nosuchcase'; known cases: cartpole, highway, mountaincar"),
        (["acrobot_plugin:NOPE", "--agent", "acrobot_plugin:q_values"], "has no 'NOPE'"),
        (["cartpole", "--env", "Acrobot-v1"], "not both"),
    ]  # fmt: skip
    for args, message in cases:
        result = smarla("record", *args, "--out", str(tmp_path / "o"), check=False)
        assert result.returncode in (1, 2), (args, result.stderr)
        assert message in " ".join(result.stderr.split()), (args, result.stderr)
        assert "Traceback" not in result.stderr


# -- the analyser knows no case ---------------------------------------------------------------
SHIPPED_NAMES = re.compile(r"cart.?pole|mountain.?car|highway", re.I)


def test_no_shipped_case_is_named_in_the_analyser_outside_the_papers_data() -> None:
    package = TESTS.parent / "smarla_logs"
    paper_data = package / "evaluation" / "paper.py"
    named = [
        f"{path.relative_to(package)}:{number}: {line.strip()}"
        for path in sorted(package.rglob("*.py"))
        if path != paper_data
        for number, line in enumerate(path.read_text().splitlines(), start=1)
        if SHIPPED_NAMES.search(line)
    ]
    assert not named, "\n".join(named)


def synthetic_samples(root: Path) -> Path:
    """SAMPLES/good/{train,test} of hand-made logs, and SAMPLES/broken whose train is not MCAP."""
    from synthetic import write_log

    rng = np.random.default_rng(0)
    for split, first, n in (("train", 0, 160), ("test", 10_000, 60)):
        folder = root / "good" / split
        folder.mkdir(parents=True)
        episodes = [(first + i, int(rng.integers(8, 20)), bool(i % 5 == 0)) for i in range(n)]
        write_log(folder / "a.mcap", episodes, case="toy")
    for split in ("train", "test"):
        (root / "broken" / split).mkdir(parents=True)
        (root / "broken" / split / "x.mcap").write_bytes(b"not an mcap file at all")
    return root


def test_analyse_reports_a_failed_case_and_finishes_the_others(tmp_path) -> None:
    samples = synthetic_samples(tmp_path / "samples")
    out = tmp_path / "out"
    result = smarla(
        "analyse", str(samples), "--out", str(out), "--model", "smarla", "--trees", "10",
        check=False,
    )  # fmt: skip
    assert result.returncode == 1, result.stderr
    assert "broken failed" in result.stderr and "x.mcap" in result.stderr
    assert (out / "good" / "report" / "index.md").is_file()
    assert (out / "good" / "good.rrd").stat().st_size > 0
    index = (out / "index.md").read_text()
    assert "**broken failed**" in index and "[good report]" in index


def test_viz_of_a_log_without_a_scene_draws_none(tmp_path) -> None:
    """A format-1 log (no scene topics) or a case without a scene: a recording without one."""
    from dataclasses import replace

    from synthetic import metadata

    from smarla_logs import api
    from smarla_logs.logformat import LogWriter

    samples = synthetic_samples(tmp_path / "samples")
    old = tmp_path / "old.mcap"
    rng = np.random.default_rng(1)
    with LogWriter(old, replace(metadata(case="toy"), format_version="1")) as writer:
        for episode in range(6):
            writer.begin_episode(episode, episode)
            for t in range(10):
                writer.write_step(t, rng.normal(size=3), 0, rng.normal(size=2) * 10, reward=1.0)
            writer.end_episode(episode % 2 == 0, "x", 10.0, rng.normal(size=3))
    fitted = api.fit(
        [samples / "good" / "train"], settings=api.FitSettings(d=1.0, model="smarla", trees=10)
    )
    shown = api.viz(fitted.monitor, [old], tmp_path / "old.rrd", pictures=tmp_path / "pictures")
    assert shown.views and all(view.static_scene is None for view in shown.views)
    assert not any(view.scene_frames for view in shown.views)
    assert len(shown.pictures) == len(shown.views)
    printed = rrd_print(tmp_path / "old.rrd")
    assert "risk/p" in printed and "scene/" not in printed


@pytest.mark.slow
def test_the_sb3_callback_records_evaluation_episodes_during_learn(tmp_path) -> None:
    from stable_baselines3 import DQN

    from recorders.cases import get_case
    from recorders.wrapper import record_evaluations_callback

    case = get_case("cartpole")
    callback = record_evaluations_callback(case, tmp_path, every=300, n_episodes=2, seed=7)
    model = DQN("MlpPolicy", case.training_env(), learning_starts=100, seed=0, device="cpu")
    model.learn(600, callback=callback)
    assert [p.name for p in callback.files] == ["cartpole-step300.mcap", "cartpole-step600.mcap"]
    for steps, path in zip((300, 600), callback.files, strict=True):
        corpus = load_corpus([path], use_cache=False)  # each checkpoint: a corpus of its own
        assert corpus.seed.tolist() == [7, 8] and corpus.metadata[0].agent_name == f"step {steps}"


def test_the_wrapper_keeps_an_abandoned_episode_and_starts_from_a_state(tmp_path) -> None:
    import gymnasium as gym

    from recorders.wrapper import RecordEpisodes

    case, plugin = acrobot_case()
    env = RecordEpisodes(gym.make("Acrobot-v1"), plugin.q_values, tmp_path / "w.mcap", case=case)
    obs, _ = env.reset(seed=3, options={"state": [0.5, 0.0, 0.0, 0.0]})
    np.testing.assert_allclose(obs[:2], [np.cos(0.5), np.sin(0.5)])
    for _ in range(5):
        env.step(1)
    env.reset(seed=4)  # the loop gives up on the first episode
    env.step(0)
    env.close()
    corpus = load_corpus([tmp_path], use_cache=False)
    assert corpus.lengths.tolist() == [5, 1]
    assert corpus.termination.tolist() == ["abandoned", "abandoned"]
    assert not corpus.unsafe.any() and corpus.seed.tolist() == [3, 4]


def test_scenes_can_be_left_out(tmp_path) -> None:
    from recorders.agents import CallableAgent
    from recorders.recorder import record
    from smarla_logs.logformat.scene_reader import read_scenes

    case, plugin = acrobot_case()
    (with_scene,) = record(case, CallableAgent(plugin.q_values), 2, 0, out_dir=tmp_path / "a")
    (without,) = record(
        case, CallableAgent(plugin.q_values), 2, 0, out_dir=tmp_path / "b", scenes=False
    )
    assert not read_scenes(with_scene).empty and read_scenes(without).empty
    assert load_corpus([tmp_path / "b"], use_cache=False).n_episodes == 2
