"""Issue 49: each error in the words of the surface that was used, naming the real mistake,
and progress that informs. The command names options (`--allow-training-episodes`), the api
its parameters (`allow_training_episodes=True`), from one message (base/words.py, cli/words.py);
the parser's complaints without click's wording; training logs that hold the test logs
said as that, not as episodes a monitor saw; a monitor file of a plug-in not installed said
as such; a level d the fitted design does not read said; and piped progress as plain lines,
one count each, never a blank time left, never wrapped. Every refusal raised below the command
(an output's, a damaged log's under --strict, the fit's budget, a Ray address, a start time)
and the rule's promise in each door's words; a piped usage error on one line, whole."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from cli_misuses import message
from cli_run import run_cli, run_process
from synthetic import write_log

from smarla_logs import api
from smarla_logs.base.errors import MonitorError, SettingsError, SmarlaError
from smarla_logs.cli.options import MAX_FOREST_SEED
from smarla_logs.monitors import TrainingEpisodesError

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    """train.mcap (60 episodes), test.mcap (20 others), part.mcap (5 of test's and 20 more),
    and m.npz, a small SMARLA monitor fitted on train.mcap."""
    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors.smarla import SafetyMonitor

    folder = tmp_path_factory.mktemp("words")
    train = write_log(folder / "train.mcap", [(i, 6 + i % 5, i % 4 == 0) for i in range(60)])
    write_log(folder / "test.mcap", [(1000 + i, 6 + i % 5, i % 4 == 0) for i in range(20)])
    shared = [(1000 + i, 6 + i % 5, i % 4 == 0) for i in range(5)]  # test's own episodes
    others = [(3000 + i, 6 + i % 5, i % 4 == 0) for i in range(20)]
    write_log(folder / "part.mcap", shared + others)
    SafetyMonitor.fit(load_corpus([train]), d=5.0, trees=3, holdout=0).save(folder / "m.npz")
    return folder


def said(args, folder: Path):
    ran = run_cli(args, REPO)
    return ran, message(ran, folder)


# -- the parser's own complaints ------------------------------------------------------------
@pytest.mark.parametrize(
    ("given", "says"),
    [
        (
            ["--features", "q"],
            "Invalid value for '--features': 'q' is not one of: presence, frequency",
        ),
        (["--model", "nope"], "Invalid value for '--model': 'nope' is not one of: smarla"),
        (["--trees", "x"], "Invalid value for '--trees': 'x' is not a whole number"),
        (["--trees", "0"], "Invalid value for '--trees': must be >= 1, got 0"),
        (["--d", "abc"], "Invalid value for '--d': 'abc' is not a number"),
        (["--seed", "-1"], "Invalid value for '--seed': must be >= 0, got -1"),
        (["--seed", "1e99"], "Invalid value for '--seed': '1e99' is not a whole number"),
        (
            ["--seed", str(MAX_FOREST_SEED + 1)],
            f"Invalid value for '--seed': must be <= {MAX_FOREST_SEED}, got {MAX_FOREST_SEED + 1}",
        ),
    ],
)
def test_a_value_the_parser_refuses_is_said_in_plain_words(logs, given, says) -> None:
    ran, text = said(["train", logs / "train.mcap", "--out", logs / "x.npz", *given], logs)
    assert ran.returncode == 2 and text.startswith(says), text
    assert "is not a valid" not in text and "is not in the range" not in text


# -- one message, two vocabularies ----------------------------------------------------------
def test_training_episodes_are_refused_in_each_surfaces_words(logs, tmp_path) -> None:
    ran = run_cli(["replay", logs / "m.npz", logs / "train.mcap", "--out", tmp_path / "r"], REPO)
    assert ran.returncode == 1
    assert "or pass --allow-training-episodes to report them" in ran.stderr
    assert "allow_training_episodes" not in ran.stderr
    with pytest.raises(TrainingEpisodesError) as raised:
        api.replay(logs / "m.npz", [logs / "train.mcap"])
    assert "or pass allow_training_episodes=True to report them" in str(raised.value)
    assert "--" not in str(raised.value)


def test_a_model_setting_is_named_as_it_was_given(logs) -> None:
    train = logs / "train.mcap"
    _, by_option = said(["train", train, "--out", logs / "x.npz", "--features", "presence"], logs)
    assert by_option == "Invalid value for '--features': the hybrid model has its own features"
    _, by_set = said(["train", train, "--out", logs / "x.npz", "--set", "trees=3"], logs)
    assert by_set.startswith("Invalid value for '--set': --set trees=3 is a setting of the smarla")
    assert by_set.endswith("(leave it out, or use --model smarla)"), by_set
    with pytest.raises(SettingsError) as raised:
        api.FitSettings(trees=3)
    assert str(raised.value).startswith("trees=3 is a setting of the smarla model")
    assert str(raised.value).endswith("(leave it out, or use model='smarla')")


# -- the real mistake -----------------------------------------------------------------------
def test_evaluate_given_its_test_logs_as_train_says_so(logs, tmp_path) -> None:
    test = logs / "test.mcap"
    ran = run_cli(
        ["evaluate", logs / "m.npz", test, "--train", test, "--out", tmp_path / "e"], REPO
    )
    assert ran.returncode == 1, ran.stdout + ran.stderr
    line = ran.stderr.strip()
    assert line.startswith(f"error: --train {test}: these are the test episodes given as LOGS")
    assert "--train takes the training logs" in line
    assert "monitor was fitted" not in line  # the monitor never saw them
    with pytest.raises(TrainingEpisodesError) as raised:
        api.evaluate(logs / "m.npz", [test], tmp_path / "a", train=[test])
    assert str(raised.value).startswith(f"train {test}: these are the test episodes given as logs")
    assert not (tmp_path / "e").exists() and not (tmp_path / "a").exists()


def test_evaluate_with_training_logs_sharing_some_test_episodes(logs, tmp_path) -> None:
    test, part = logs / "test.mcap", logs / "part.mcap"
    ran = run_cli(
        ["evaluate", logs / "m.npz", test, "--train", part, "--out", tmp_path / "e"], REPO
    )
    assert ran.returncode == 1
    assert f"{test}: 5 of the 20 episodes of LOGS are also in --train {part}" in ran.stderr
    assert "pass --allow-training-episodes" in ran.stderr and "monitor was" not in ran.stderr


# -- a plug-in's monitor file where the plug-in is not installed ---------------------------
@pytest.fixture
def qgap_file(logs, tmp_path, monkeypatch):
    """A function: a qgap monitor file (the example plug-in), written with its package recorded
    or not; then the plug-in is as if uninstalled."""
    pytest.importorskip("qgap_monitor")
    from smarla_logs.monitors import interface, registry

    def written(recorded: bool) -> Path:
        out = tmp_path / ("recorded.npz" if recorded else "bare.npz")
        with monkeypatch.context() as patch:
            if not recorded:  # a file written before the record was kept
                patch.setattr(interface, "model_package", lambda name: None)
            api.fit([logs / "train.mcap"], out, settings=api.FitSettings(model="qgap"))
        every = registry._entries()
        monkeypatch.setattr(
            registry, "_entries", lambda: {k: v for k, v in every.items() if k != "qgap"}
        )
        registry._load.cache_clear()
        return out

    yield written
    registry._load.cache_clear()


def test_a_monitor_of_a_plugin_not_installed_names_the_package(qgap_file) -> None:
    from importlib.metadata import version

    path = qgap_file(recorded=True)
    ran = run_cli(["inspect", path], REPO)
    assert ran.returncode == 1
    wanted = f"qgap-monitor=={version('qgap-monitor')}"
    assert ran.stderr.strip() == (
        f"error: {path}: model 'qgap' is provided by the plug-in package 'qgap-monitor', "
        f"which is not installed here (pip install {wanted})"
    )
    with pytest.raises(MonitorError, match="not installed here"):
        api.load_monitor(path)


def test_without_its_package_recorded_it_names_the_entry_point(qgap_file) -> None:
    path = qgap_file(recorded=False)
    with pytest.raises(MonitorError) as raised:
        api.load_monitor(path)
    text = str(raised.value)
    assert "malformed" not in text and "unknown monitor model" not in text
    assert "the package providing the smarla.monitors entry point 'qgap'" in text


# -- a setting the fitted design does not read ---------------------------------------------
def test_a_level_the_design_does_not_read_is_said_unused(logs, tmp_path) -> None:
    train = logs / "train.mcap"
    args = ["train", train, "--out", tmp_path / "s.npz", "--d", "0.5", "--set", "feature_set=step"]
    ran = run_cli(args, REPO)
    assert ran.returncode == 0, ran.stderr
    assert "monitor: no abstract states" in ran.stdout
    unused = [line for line in ran.stderr.splitlines() if "not used" in line]
    assert unused == [
        "warning: --d 0.5 not used: the fitted monitor's design reads no abstract states"
    ]
    settings = api.FitSettings(d=0.5, own={"feature_set": "step"})
    fitted = api.fit([train], settings=settings)
    assert "d=0.5 not used: the fitted monitor's design reads no abstract states" in fitted.warnings
    read = api.fit([train], settings=api.FitSettings(model="smarla", d=5.0, trees=3))
    assert read.monitor.n_states and not any("not used" in w for w in read.warnings)


# -- progress, piped ----------------------------------------------------------------------
STDERR_LINE = r"(warning: |note: |design|level)"  # how each line a piped train prints starts
COUNT = re.compile(r"\d+ of \d+|\d+/\d+|all \d+ done|\d+ done")


def progress_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if "elapsed" in line]


def check_progress(stderr: str) -> list[str]:
    """What a piped run's progress must be: one count a line, each count once, no blank time
    left; returns the lines."""
    lines = progress_lines(stderr)
    assert lines, stderr
    assert "-:--:--" not in stderr
    for line in lines:
        assert len(COUNT.findall(line.split(",")[0])) == 1, line  # one count, in the head
    heads = [line.split(",")[0] for line in lines]
    assert len(heads) == len(set(heads)), lines  # no count line twice
    return lines


@pytest.fixture
def often(monkeypatch):
    """Progress lines every 20 ms (in place of 10 s), so a small fit prints several."""
    from smarla_logs.cli import log_progress

    monkeypatch.setattr(log_progress, "LOG_INTERVAL_SECONDS", 0.02)


def test_piped_train_progress_is_one_count_a_line(logs, tmp_path, often) -> None:
    # 80 columns, as rich takes a pipe to be: a long line (the step's note) stays one line.
    ran = run_cli(["train", logs / "train.mcap", "--out", tmp_path / "m.npz"], REPO, columns=80)
    assert ran.returncode == 0, ran.stderr
    lines = check_progress(ran.stderr)
    assert all(re.match(STDERR_LINE, x) for x in ran.stderr.splitlines() if x)
    assert any(len(line) > 80 for line in lines), lines
    assert len(lines) >= 3, lines  # the design's steps as they went, and its end
    assert lines[-1].startswith("design: all ") or any(x.startswith("level") for x in lines)
    assert any(", about " in line for line in lines), lines  # a time left once work was done


@pytest.mark.slow  # a whole analysis of one small case: ~15 s
def test_piped_analyse_progress_is_one_count_a_line(logs, tmp_path, often) -> None:
    case = tmp_path / "samples" / "syn"
    for part in ("train", "test"):
        (case / part).mkdir(parents=True)
        (case / part / f"{part}.mcap").write_bytes((logs / f"{part}.mcap").read_bytes())
    ran = run_cli(["analyse", tmp_path / "samples", "--out", tmp_path / "out"], REPO)
    assert ran.returncode == 0, ran.stderr
    lines = check_progress(ran.stderr)
    assert all(line.startswith("syn: ") for line in lines), lines  # each names its case


def test_piped_output_is_not_wrapped(logs, tmp_path) -> None:
    """A process of its own, stderr a pipe, 80 columns: no progress or warning line cut."""
    ran = run_process(["train", logs / "train.mcap", "--out", tmp_path / "m.npz"], columns=80)
    assert ran.returncode == 0, ran.stderr
    lines = [line for line in ran.stderr.splitlines() if line]
    assert lines and all(re.match(STDERR_LINE, line) for line in lines), lines
    assert any(len(line) > 80 for line in lines), lines  # long lines whole, not wrapped
    check_progress(ran.stderr)


# -- every refusal raised below the command, in each door's words ---------------------------
def _earlier_output(folder: Path) -> Path:
    """A folder holding an earlier smarla output (its manifest alone)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / ".smarla-output.json").write_text('{"written_by": "smarla replay", "files": []}')
    return folder


def _a_log_in(folder: Path, log: Path) -> None:
    folder.mkdir()
    (folder / log.name).write_bytes(log.read_bytes())


def _foreign_pictures(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "mine.txt").write_text("the user's")
    return folder


def _screenshot_refused(logs: Path, tmp: Path) -> None:
    from smarla_logs.pipeline.viz import VizResult

    VizResult(tmp / "v.rrd", None, []).screenshot(tmp / "s.txt")


def _strict_replay(logs: Path, tmp: Path) -> None:
    with api.strict_reading(True):
        api.replay(logs / "m.npz", [logs / "cut.mcap"], tmp / "r")


# name: (make the case in tmp, the command line, what it says, the api call, what it says)
DOORS = {
    "an earlier output folder": (
        lambda logs, tmp: _earlier_output(tmp / "r"),
        "replay {logs}/m.npz {logs}/test.mcap --out {tmp}/r",
        "; give --overwrite to replace it, or another --out",
        lambda logs, tmp: api.replay(logs / "m.npz", [logs / "test.mcap"], tmp / "r"),
        "; give overwrite=True to replace it, or another out",
    ),
    "an output holding an input, with overwrite": (
        lambda logs, tmp: _a_log_in(tmp / "in", logs / "test.mcap"),
        "replay {logs}/m.npz {tmp}/in/test.mcap --out {tmp}/in --overwrite",
        "an input of this command; --overwrite would delete it: give another --out",
        lambda logs, tmp: api.replay(
            logs / "m.npz", [tmp / "in" / "test.mcap"], tmp / "in", overwrite=True
        ),
        "an input of this command; overwrite=True would delete it: give another out",
    ),
    "a monitor file there already": (
        lambda logs, tmp: (tmp / "m.npz").write_bytes(b"earlier"),
        "train {logs}/train.mcap --out {tmp}/m.npz",
        "m.npz: exists; give --overwrite to replace it, or another --out",
        lambda logs, tmp: api.fit([logs / "train.mcap"], tmp / "m.npz"),
        "m.npz: exists; give overwrite=True to replace it, or another out",
    ),
    "an output named as another kind of file": (
        lambda logs, tmp: None,
        "train {logs}/train.mcap --out {tmp}/m.rrd",
        "m.rrd: --out names a Rerun recording, but this writes a monitor file; "
        "give --out {tmp}/m.npz",
        lambda logs, tmp: api.fit([logs / "train.mcap"], tmp / "m.rrd"),
        "m.rrd: out names a Rerun recording, but this writes a monitor file; "
        "give out='{tmp}/m.npz'",
    ),
    "a pictures folder holding the user's files": (
        lambda logs, tmp: _foreign_pictures(tmp / "p"),
        "viz {logs}/m.npz {logs}/test.mcap --out {tmp}/v.rrd --pictures {tmp}/p",
        "(mine.txt); move them or choose another --pictures",
        lambda logs, tmp: api.viz(
            logs / "m.npz", [logs / "test.mcap"], tmp / "v.rrd", pictures=tmp / "p"
        ),
        "(mine.txt); move them or choose another pictures",
    ),
    "a screenshot not named .png": (
        lambda logs, tmp: None,
        "viz {logs}/m.npz {logs}/test.mcap --out {tmp}/v.rrd --screenshot {tmp}/s.txt",
        "s.txt: --screenshot names a .txt file, but this writes a picture; give --screenshot "
        "{tmp}/s.png",
        _screenshot_refused,
        "s.txt: png names a .txt file, but this writes a picture; give png='{tmp}/s.png'",
    ),
    "a damaged log, read strictly": (
        lambda logs, tmp: None,
        "replay {logs}/m.npz {logs}/cut.mcap --out {tmp}/r --strict",
        "; --strict stops on a damaged input",
        _strict_replay,
        "; strict_reading(True) stops on a damaged input",
    ),
    "a budget too small for the labels": (
        lambda logs, tmp: None,
        "train {logs}/train.mcap --out {tmp}/m.npz --max-steps 20",
        "steps): raise --max-steps",
        lambda logs, tmp: api.fit([logs / "train.mcap"], settings=api.FitSettings(max_steps=20)),
        "steps): raise max_steps",
    ),
    "a Ray address without the Ray backend": (
        lambda logs, tmp: None,
        "train {logs}/train.mcap --out {tmp}/m.npz --address ray://nowhere:1",
        "--address needs --backend ray",
        lambda logs, tmp: api.open_backend(None, 1, "ray://nowhere:1").__enter__(),
        "address needs name='ray'",
    ),
    "a start time that does not parse": (
        lambda logs, tmp: None,
        "record cartpole --episodes 1 --start-time soon --out {tmp}/x",
        "--start-time 'soon': give seconds since 1970",
        lambda logs, tmp: api.record("cartpole", "agent.zip", 1, tmp / "x", start_time="soon"),
        "start_time='soon': give seconds since 1970",
    ),
}


@pytest.fixture(scope="module")
def with_cut(logs) -> Path:
    """logs, and cut.mcap: the test episodes in a log that ends without its summary."""
    episodes = [(1000 + i, 6 + i % 5, i % 4 == 0) for i in range(20)]
    write_log(logs / "cut.mcap", episodes, finish=False)
    return logs


@pytest.mark.parametrize("door", DOORS)
def test_a_refusal_names_the_option_to_the_command_and_the_parameter_to_the_api(
    with_cut, tmp_path, door
) -> None:
    make, line, says, call, api_says = DOORS[door]
    logs = with_cut
    cli_tmp, api_tmp = tmp_path / "cli", tmp_path / "api"
    for tmp in (cli_tmp, api_tmp):
        tmp.mkdir()
        make(logs, tmp)
    ran = run_cli(line.format(logs=logs, tmp=cli_tmp).split(), REPO)
    shown = message(ran, tmp_path)
    assert ran.returncode != 0 and says.format(tmp="TMP/cli") in shown, ran.stdout + ran.stderr
    with pytest.raises(SmarlaError) as raised:
        call(logs, api_tmp)
    text = str(raised.value)
    assert api_says.format(tmp=api_tmp) in text, text
    assert not re.search(r"(^|\W)--[a-z]", text), text  # no option of the command in the api's


def test_the_promise_and_the_budget_note_in_each_doors_words(logs, tmp_path) -> None:
    """What train prints names --confidence and --max-steps; the api's rule, its record (the
    monitor file's) and the sample's note name confidence=C and max_steps=."""
    import json

    from smarla_logs.corpus import load_corpus

    out = tmp_path / "m.npz"
    args = ["--max-steps", 400, "--false-alarm-rate", 0.3]  # a sample, a budget it can calibrate
    ran = run_cli(["train", logs / "train.mcap", "--out", out, *args], REPO)
    assert ran.returncode == 0, ran.stderr
    assert "this monitor's own rate may be above it: --confidence C bounds it)" in ran.stdout
    note = next(line for line in ran.stderr.splitlines() if line.startswith("note:"))
    assert "more than --max-steps 400: fitting on an episode-stratified sample" in note
    rule = api.load_monitor(out).rule
    assert "this monitor's own rate may be above it: confidence=C bounds it)" in rule.guarantee()
    record = json.loads(json.dumps(rule.to_dict()))  # as the file and summary.json hold it
    assert record["guarantee"] == str(rule.guarantee()) and "--" not in record["guarantee"]
    sample = load_corpus([logs / "train.mcap"], max_steps=400).sample
    assert "more than max_steps=400: fitting" in sample.describe()


# -- a usage error, piped -------------------------------------------------------------------
def test_a_piped_usage_error_is_one_line_never_broken(logs, tmp_path) -> None:
    """stderr a pipe, 80 columns: click's `Error: ...` line whole, however long (typer's box
    wrapped it at 80 columns, mid-word)."""
    given = "presence" + "x" * 150
    args = ["train", logs / "train.mcap", "--out", tmp_path / "m.npz", "--features", given]
    ran = run_process(args, columns=80)
    assert ran.returncode == 2, ran.stderr
    lines = ran.stderr.splitlines()
    wanted = f"Error: Invalid value for '--features': {given!r} is not one of: presence, frequency"
    assert wanted in lines, ran.stderr
    assert lines[0].startswith("Usage: smarla train ") and "╭" not in ran.stderr
    assert message(ran, tmp_path) == wanted.removeprefix("Error: ")


def test_smarla_alone_prints_its_help(tmp_path) -> None:
    ran = run_process([], columns=80)
    assert ran.returncode == 2
    assert ran.stderr.startswith("Usage: smarla [OPTIONS] COMMAND") and "train-agent" in ran.stderr
