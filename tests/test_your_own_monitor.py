"""A monitor model the project does not ship (examples/qgap_monitor: a logistic regression on the
Q-gap, max Q and t), found by its `smarla.monitors` entry point only: it keeps every duty of
the interface (check_monitor, as its author runs it), and is trained with its own settings,
saved and loaded, replayed, evaluated (Markdown and HTML), compared, inspected, recalibrated,
checked, visualised and run online in the safety wrapper, with no line of smarla_logs naming
it. The plug-in is installed as the README's test command and .ci/run
install it (`pip install -e examples/qgap_monitor`), as a user would install theirs: an entry
point exists only in an installed distribution's metadata, so an honest test of finding one
needs it installed, not put on sys.path."""

from __future__ import annotations

import json
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest
from synthetic import metadata

from smarla_logs.corpus import load_corpus
from smarla_logs.logformat import LogWriter

NAME = "qgap"
N_ACTIONS, LENGTH = 3, 30


def gap_episode(rng, unsafe: bool) -> np.ndarray:
    """(LENGTH, N_ACTIONS) Q-values whose gap closes over the second half of an unsafe episode
    (a signal the Q-gap model can learn; a safe episode keeps its gap)."""
    q = rng.normal(size=(LENGTH, N_ACTIONS))
    gap = np.full(LENGTH, 2.0) + rng.normal(scale=0.3, size=LENGTH)
    if unsafe:
        gap[LENGTH // 2 :] = np.linspace(1.0, 0.0, LENGTH - LENGTH // 2)
    q[:, 0] = q[:, 1:].max(axis=1) + np.abs(gap)
    return q


def write_gap_log(path: Path, first_id: int, n: int, seed: int) -> Path:
    rng = np.random.default_rng(seed)
    writer = LogWriter(path, metadata(n_actions=N_ACTIONS, case="gap"))
    for k in range(n):
        unsafe = k % 3 == 0
        q = gap_episode(rng, unsafe)
        writer.begin_episode(first_id + k, seed=first_id + k)
        for t in range(LENGTH):
            writer.write_step(t, np.zeros(3), int(np.argmax(q[t])), q[t], reward=1.0)
        writer.end_episode(unsafe, "violation" if unsafe else "time_limit", 1.0, np.zeros(3))
    writer.close()
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("gap")
    return {
        "train": write_gap_log(root / "train.mcap", 0, 60, seed=1),
        "test": write_gap_log(root / "test.mcap", 1000, 30, seed=2),
        "new": write_gap_log(root / "new.mcap", 2000, 45, seed=3),
    }


def smarla(*args, cwd: Path, check: bool = True):
    from cli_run import run_cli

    result = run_cli(args, cwd, columns=200)
    if check:
        assert result.returncode == 0, result.stderr + result.stdout
    return result


@pytest.fixture(scope="module")
def trained(logs, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("monitor") / "qgap.npz"
    # A 20% budget: the few safe calibration episodes of a tiny corpus can set its threshold.
    smarla("train", logs["train"], "--model", NAME, "--set", "c=0.5", "--false-alarm-rate", "0.2",
           "--out", out, cwd=out.parent)  # fmt: skip
    return out


def test_the_plugin_is_found_by_its_entry_point_only() -> None:
    from smarla_logs.monitors import model_names, registered

    (entry,) = [ep for ep in entry_points(group="smarla.monitors") if ep.name == NAME]
    assert entry.dist.name == "qgap-monitor"  # its own distribution, not smarla-logs
    assert NAME in model_names()
    assert registered(NAME).__module__ == "qgap_monitor"


def test_it_keeps_every_duty_of_the_interface() -> None:
    from smarla_logs.monitors import DUTIES, check_monitor, registered

    assert check_monitor(registered(NAME)) == list(DUTIES)


def test_the_example_is_short_and_uses_the_public_surface_only() -> None:
    """At most 120 non-blank lines; of smarla_logs it imports smarla_logs.monitors only, and
    names nothing private (no `_name`) anywhere."""
    import ast

    import qgap_monitor

    source = Path(qgap_monitor.__file__).read_text()
    assert len([line for line in source.splitlines() if line.strip()]) <= 120
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom | ast.Import):
            modules = [node.module] if isinstance(node, ast.ImportFrom) else []
            modules += [alias.name for alias in getattr(node, "names", [])]
            taken = [m for m in modules if m and m.startswith("smarla_logs")]
            assert all(m == "smarla_logs.monitors" for m in taken), taken
        name = getattr(node, "id", None) or getattr(node, "attr", None) or ""
        assert not (name.startswith("_") and not name.startswith("__")), name


def test_no_line_of_smarla_logs_names_it() -> None:
    root = Path(__file__).resolve().parent.parent / "smarla_logs"
    named = [p for p in root.rglob("*") if p.is_file() and b"qgap" in p.read_bytes().lower()]
    assert named == []


def test_it_trains_with_its_own_settings_saves_and_loads(trained) -> None:
    from smarla_logs.monitors import Monitor

    monitor = Monitor.load(trained)
    assert monitor.info.model == NAME and type(monitor).__name__ == "QGapMonitor"
    assert monitor.params.c == 0.5  # --set c=0.5, through its settings record
    assert monitor.rule.kind == "calibrated" and monitor.rule.statistic == "probability"


def test_its_settings_are_checked_by_its_record(logs, tmp_path) -> None:
    out = tmp_path / "m.npz"
    for given, says in (
        (["--set", "c=-1"], "c must be a number > 0"),
        (["--set", "gamma=1"], "gamma=1 is not a setting of the qgap model"),
        (["--trees", "5"], "not a setting of the qgap model"),
        (["--d", "0.5"], "the qgap model reads no abstract states: it has no level d"),
    ):
        result = smarla("train", logs["train"], "--model", NAME, *given, "--out", out,
                        cwd=tmp_path, check=False)  # fmt: skip
        assert result.returncode == 2 and says in " ".join(result.stderr.split()), result.stderr
    assert not out.exists()


def test_replay_evaluate_and_inspect(trained, logs, tmp_path) -> None:
    replay = smarla("replay", trained, logs["test"], "--out", tmp_path / "r", cwd=tmp_path)
    decisions = (tmp_path / "r" / "decisions.csv").read_text()
    assert "rule" in replay.stdout and decisions.count("\n") == 31  # a header, 30 episodes
    smarla("evaluate", trained, logs["test"], "--out", tmp_path / "e", "--quiet", cwd=tmp_path)
    summary = json.loads((tmp_path / "e" / "summary.json").read_text())
    assert (tmp_path / "e" / "index.html").stat().st_size > 0
    assert "qgap monitor" in (tmp_path / "e" / "index.md").read_text()
    # On logs whose unsafe episodes close their Q-gap, it catches most of them.
    decisions = summary["rule_decisions"]
    assert decisions["TP"] >= 0.8 * decisions["unsafe"]
    inspected = json.loads(smarla("inspect", trained, "--json", cwd=tmp_path).stdout)
    (record,) = inspected["monitors"]
    assert record["model"] == NAME and record["alarm_rule"]["statistic"] == "probability"
    # No forest, no level: nothing of SMARLA's vocabulary is said of it, nor written for it.
    assert record["trees"] is None and record["level_d"] is None
    said = smarla("inspect", trained, cwd=tmp_path).stdout
    assert "no abstract states" in said and "trees" not in said
    from smarla_logs.monitors.monitor_file import read_monitor_file

    header, _ = read_monitor_file(trained)
    assert not {"d", "trees", "features", "train_on"} & set(header["info"])


def test_its_settings_help_shows_in_train_help(tmp_path) -> None:
    shown = " ".join(smarla("train", "--help", cwd=tmp_path).stdout.split())
    shown = shown.replace("│", "").replace("  ", " ")
    assert "qgap: c=1.0 (inverse regularisation strength, > 0)" in " ".join(shown.split())


def test_the_api_takes_its_own_settings_in_a_fit_settings_record(logs) -> None:
    from smarla_logs import api

    settings = api.FitSettings(model=NAME, own={"c": 0.5}, false_alarm_rate=0.2)
    fitted = api.fit([logs["train"]], settings=settings)
    assert fitted.monitor.params.c == 0.5 and fitted.monitor.info.model == NAME


def test_the_comparison_fits_its_candidate_beside_the_others(logs) -> None:
    """Its `candidates` join the comparison's (what `smarla evaluate --train` fits); here beside
    the Q-value baseline only, to stay cheap: the shipped candidates have tests of their own."""
    from smarla_logs.evaluation import comparison

    assert NAME in comparison.CANDIDATES
    train, test = load_corpus([logs["train"]]), load_corpus([logs["test"]])
    rows, aucs, gains = comparison.compare(
        train, test, 1.0, seeds=(0, 1), rate=0.2, candidates=(NAME, "q-threshold")
    )
    assert list(rows.candidate) == [NAME, "q-threshold"] * 2
    mine = rows[rows.candidate == NAME]
    assert (mine.recall > 0.5).all() and set(gains.candidate) == {NAME}
    table = comparison.summarise(rows)
    assert list(table.monitor) == [NAME, "q-threshold"]


def test_calibrate_check_and_viz(trained, logs, tmp_path) -> None:
    out = tmp_path / "recalibrated.npz"
    smarla("calibrate", trained, logs["new"], "--out", out, cwd=tmp_path)
    from smarla_logs.monitors import Monitor

    recalibrated = Monitor.load(out)
    assert recalibrated.info.recalibrations and recalibrated.info.model == NAME
    check = smarla("check", trained, logs["new"], cwd=tmp_path)
    assert "verdict:" in check.stdout
    smarla("viz", trained, logs["test"], "--out", tmp_path / "v.rrd", cwd=tmp_path)
    assert (tmp_path / "v.rrd").stat().st_size > 0


def test_online_in_the_safety_wrapper_equals_replay(trained, tmp_path) -> None:
    gym = pytest.importorskip("gymnasium")
    from recorders.safety_wrapper import SafetyMonitorWrapper, stop_on_alarm
    from smarla_logs.monitors import Monitor

    monitor = Monitor.load(trained)
    rng = np.random.default_rng(7)
    script = gap_episode(rng, unsafe=True)  # the env's states are steps: Q-values by step
    env = gym.wrappers.TimeLimit(_Steps(gym), LENGTH)
    wrapped = SafetyMonitorWrapper(env, monitor, lambda obs: script[int(obs[0])])
    wrapped.reset()
    live, done = [], False
    while not done:
        _, _, terminated, truncated, info = wrapped.step(0)
        live.append(info["smarla_risk"])
        done = terminated or truncated
    log = tmp_path / "live.mcap"
    writer = LogWriter(log, metadata(n_actions=N_ACTIONS, case="gap"))
    writer.begin_episode(0, seed=0)
    for t in range(LENGTH):
        writer.write_step(t, np.zeros(3), 0, script[t], reward=1.0)
    writer.end_episode(True, "violation", 1.0, np.zeros(3))
    writer.close()
    curves = monitor.risk_curves(load_corpus([log], use_cache=False))
    np.testing.assert_allclose([r.p for r in live], curves.p, atol=1e-12)
    first = [r.first_alarm_step for r in live][-1]
    assert first is not None  # the closing gap alarms
    stopping = SafetyMonitorWrapper(
        gym.wrappers.TimeLimit(_Steps(gym), LENGTH), monitor, lambda obs: script[int(obs[0])],
        mechanism=stop_on_alarm(),
    )  # fmt: skip
    stopping.reset()
    for _ in range(first + 1):
        _, _, _, truncated, info = stopping.step(0)
    assert info["smarla_stopped"] and truncated and info["smarla_risk"].t == first


def _Steps(gym):
    """An env whose observation is the step number (the test scripts the Q-values by step)."""

    class Steps(gym.Env):
        observation_space = gym.spaces.Box(0, LENGTH, shape=(1,))
        action_space = gym.spaces.Discrete(N_ACTIONS)

        def reset(self, *, seed=None, options=None):
            self.t = 0
            return np.array([0.0]), {}

        def step(self, action):
            self.t += 1
            return np.array([float(self.t)]), 1.0, False, False, {}

    return Steps()
