"""The command line through the real `smarla` entry point: every misuse of docs/cli.md gives its
exit code and message, never a traceback; bugs give one line; outputs are strict."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from cli_misuses import DOC, MISUSES, message, prepare, row_line, run

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli")
    prepare(folder)
    outcomes = [run(misuse, folder) for misuse in MISUSES]  # in this process, one by one
    return folder, dict(zip(MISUSES, outcomes, strict=True))


@pytest.mark.parametrize("misuse", MISUSES, ids=[m.args or "(nothing)" for m in MISUSES])
def test_misuse(results, misuse) -> None:
    folder, outcomes = results
    result = outcomes[misuse]
    printed = result.stdout + result.stderr
    assert result.returncode == misuse.exit_code, printed
    assert "Traceback" not in printed
    said = message(result, folder)
    assert misuse.says in said.replace("TMP", str(folder)) or misuse.says in said, printed
    if misuse.exit_code == 1:  # a project error is one line on stderr
        assert len(result.stderr.strip().splitlines()) == 1 and not result.stdout, printed
    else:
        assert "Usage: smarla" in printed
    assert row_line(misuse, said) in DOC.read_text().splitlines(), (
        "docs/cli.md is stale: run `python tools/cli_doc.py`"
    )


def installed(*args, timeout=600, env=None):
    """`smarla ARGS` by the installed command in a subprocess, `env` added to this one's;
    `timeout` only guards against a hang."""
    from cli_misuses import REPO, smarla_command

    env = {**os.environ, "COLUMNS": "400", **(env or {})}
    return subprocess.run(
        smarla_command() + [str(a) for a in args],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=timeout,
    )


def smarla(*args):
    """`smarla ARGS` through the entry point in this process (cli_run.py)."""
    from cli_misuses import REPO
    from cli_run import run_cli

    return run_cli(args, REPO)


def strict_json(text: str):
    def refuse(constant):
        raise AssertionError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def synthetic_logs(tmp_path_factory):
    from synthetic import write_log

    folder = tmp_path_factory.mktemp("logs")
    write_log(folder / "train.mcap", [(i, 6 + i % 5, i % 4 == 0) for i in range(60)])
    write_log(folder / "test.mcap", [(1000 + i, 6 + i % 5, i % 4 == 0) for i in range(20)])
    return folder


def test_version() -> None:
    from smarla_logs import __version__

    result = installed("--version")
    assert result.returncode == 0 and result.stdout.strip() == f"smarla {__version__}"


def test_select_level_json_prints_only_json(synthetic_logs) -> None:
    result = smarla("select-level", synthetic_logs / "train.mcap", "--trees", "3", "--json")
    assert result.returncode == 0, result.stderr
    search = strict_json(result.stdout)
    assert search["chosen_d"] > 0 and len(search["trials"]) >= 2


def test_train_without_d_chooses_a_level_and_replay_alarms_on_unseen(
    synthetic_logs, tmp_path
) -> None:
    import numpy as np
    import pandas as pd

    monitor = tmp_path / "m.npz"
    result = smarla(
        "train",
        synthetic_logs / "train.mcap",
        "--out",
        monitor,
        "--trees",
        "5",
        "--model",
        "smarla",
    )
    assert result.returncode == 0, result.stderr
    assert "chose d=" in result.stdout
    fine = tmp_path / "fine.npz"  # a fine level: the test logs visit states training never saw
    result = smarla(  # SMARLA: its vocabulary is what --alarm-on-unseen reads
        "train",
        synthetic_logs / "train.mcap",
        "--out",
        fine,
        "--trees",
        "5",
        "--d",
        "0.5",
        "--model",
        "smarla",
    )
    assert result.returncode == 0, result.stderr
    out = tmp_path / "r"
    result = smarla("replay", fine, synthetic_logs / "test.mcap", "--out", out, "--alarm-on-unseen")
    assert result.returncode == 0, result.stderr
    risk = pd.read_parquet(out / "risk.parquet")
    # Random synthetic Q-values: the test logs visit abstract states training never saw.
    assert (risk.unseen > 0).any()
    assert np.all(risk.loc[risk.unseen > 0, "alarm_upper"]) and np.all(
        risk.loc[risk.unseen > 0, "alarm"]
    )


def test_evaluate_summary_json_is_strict(synthetic_logs, tmp_path) -> None:
    monitor = tmp_path / "m.npz"
    assert (
        smarla(
            "train",
            synthetic_logs / "train.mcap",
            "--out",
            monitor,
            "--d",
            "5",
            "--model",
            "smarla",
            "--trees",
            "3",
        ).returncode
        == 0
    )
    result = smarla("evaluate", monitor, synthetic_logs / "test.mcap", "--out", tmp_path / "e")
    assert result.returncode == 0, result.stderr
    summary = strict_json((tmp_path / "e" / "summary.json").read_text())
    rows = summary["decision_table"]
    # A criterion with no true positive has no decision step: null, never NaN.
    assert all(row["decision_avg"] is None for row in rows if row["TP"] == 0)


def test_readme_main_command_on_the_sample_logs(tmp_path) -> None:
    """The README's main job, `smarla analyse SAMPLES --out DIR`, by the installed command, on
    a samples folder of the same layout holding one file of each shipped split."""
    import pandas as pd
    from cli_misuses import REPO

    samples = tmp_path / "samples"
    for split in sorted((REPO / "sample_logs").glob("*/t*")):
        folder = samples / split.parent.name / split.name
        folder.mkdir(parents=True)
        first = sorted(split.glob("*.mcap"))[0]
        (folder / first.name).symlink_to(first)
    out = tmp_path / "analysis"
    result = installed("analyse", samples, "--out", out)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary.case) == {"cartpole", "mountaincar", "highway"}
    for case in ("cartpole", "mountaincar", "highway"):
        assert (out / case / "monitor.npz").is_file() and (out / case / f"{case}.rrd").is_file()
        assert (out / case / "report" / "index.md").is_file()
    assert (out / "index.md").read_text().startswith("# smarla analysis")
    assert summary.criterion.tolist() == ["rule"] * 3  # hybrids: their own rule, once each
    assert (out / "index.html").is_file()
    for case in ("cartpole", "mountaincar", "highway"):  # each report folder travels alone
        assert (out / case / "report" / "assets" / "plotly-basic.min.js").is_file()
    # What each case's fit was doing: at least its last line ("design: all 7 done"); the lines
    # before it come every 10 s, so a fast machine may print none of them.
    for case in ("cartpole", "mountaincar", "highway"):
        assert re.search(rf"^{case}: (design|level)\b", result.stderr, re.M), result.stderr


def test_select_level_paper_method_json(synthetic_logs) -> None:
    result = smarla(
        "select-level", synthetic_logs / "train.mcap", "--method", "paper", "--trees", "3", "--json"
    )
    assert result.returncode == 0, result.stderr
    search = strict_json(result.stdout)
    assert search["method"] == "paper" and search["chosen_d"] > 0


def test_hybrid_train_replay_and_evaluate_with_the_comparison(tmp_path) -> None:
    """`train --model hybrid` writes a hybrid monitor; replay, online-equal columns and the
    side-by-side comparison of `evaluate --train` all run on it."""
    import pandas as pd
    from test_calibration import write_shared_prefix_corpus

    train = write_shared_prefix_corpus(tmp_path / "train.mcap", 160, 1)
    test = write_shared_prefix_corpus(tmp_path / "test.mcap", 60, 2)
    monitor = tmp_path / "hybrid.npz"
    result = smarla("train", train, "--out", monitor, "--model", "hybrid", "--d", "0.5")
    assert result.returncode == 0, result.stderr
    assert "hybrid model" in result.stdout and "alarm rule:" in result.stdout
    out = tmp_path / "r"
    result = smarla("replay", monitor, test, "--out", out)
    assert result.returncode == 0, result.stderr
    risk = pd.read_parquet(out / "risk.parquet")
    # No spread, no paper's criteria for a boosted model: those columns are absent, not 0.
    assert "score" in risk.columns and not {"sigma", "low", "up", "alarm_upper"} & set(risk.columns)
    assert not (out / "risk.csv").exists()  # Parquet is the format; --csv writes the other
    result = smarla("replay", monitor, test, "--out", tmp_path / "csv", "--csv")
    assert result.returncode == 0, result.stderr
    assert "risk.parquet, risk.csv" in result.stdout
    as_csv = pd.read_csv(tmp_path / "csv" / "risk.csv")
    pd.testing.assert_frame_equal(as_csv, risk, check_dtype=False)
    report = tmp_path / "e"
    result = smarla("evaluate", monitor, test, "--out", report, "--train", train, "--seeds", "1")
    assert result.returncode == 0, result.stderr
    summary = strict_json((report / "summary.json").read_text())
    from smarla_logs.evaluation.comparison import CANDIDATES

    # The shipped models' candidates first, any installed plug-in's (the README's test install
    # has examples/qgap_monitor) before the model-free baseline.
    names = [row["monitor"] for row in summary["comparison"]]
    assert names == list(CANDIDATES) and names[-1] == "q-threshold"
    assert names[:4] == ["smarla", "smarla-prefixes", "hybrid", "step-classifier"]
    assert (report / "roc_auc_by_step.png").is_file()
    assert "Monitors side by side" in (report / "index.md").read_text()


def test_train_shows_its_stage_and_quiet_keeps_the_result_lines(synthetic_logs, tmp_path) -> None:
    train = synthetic_logs / "train.mcap"
    shown = smarla("train", train, "--out", tmp_path / "a.npz", "--d", "5", "--model", "smarla")
    assert shown.returncode == 0, shown.stderr
    # Piped: a line per count, the last saying the phase is done (no time left to tell).
    assert re.search(r"^design: all 1 done, 0:00:\d\d elapsed$", shown.stderr, re.M)
    assert "hold-out" in shown.stdout  # the hold-out table
    quiet = smarla("train", train, "--out", tmp_path / "b.npz", "--d", "5", "--quiet")
    assert quiet.returncode == 0, quiet.stderr
    lines = quiet.stdout.strip().splitlines()
    assert lines[0].startswith("monitor: ") and any(x.startswith("alarm rule: ") for x in lines)
    assert "elapsed" not in quiet.stderr and "hold-out" not in quiet.stdout  # no progress


# -- one scripting surface ---------------------------------------------------------------------
def _commands():
    """Every command of the app, as (names, click command), subcommands of groups included."""
    import typer

    from smarla_logs.cli import app

    found, groups = [], [((), typer.main.get_command(app))]
    while groups:
        names, group = groups.pop()
        for name, command in group.commands.items():
            if hasattr(command, "commands"):
                groups.append(((*names, name), command))
            else:
                found.append(((*names, name), command))
    return sorted(found, key=lambda item: item[0])


COMMANDS = _commands()


@pytest.mark.parametrize(
    "command", [c for _, c in COMMANDS], ids=[" ".join(n) for n, _ in COMMANDS]
)
def test_every_command_has_quiet_and_json(command) -> None:
    options = {opt for param in command.params for opt in param.opts}
    assert {"--quiet", "--json"} <= options


def test_the_command_walk_sees_groups_and_their_commands() -> None:
    names = [n for n, _ in COMMANDS]
    assert ("train",) in names and ("import", "minari") in names and len(names) >= 15


def test_json_is_one_document_on_stdout_and_quiet_drops_the_tables(
    synthetic_logs, tmp_path
) -> None:
    train, test = synthetic_logs / "train.mcap", synthetic_logs / "test.mcap"
    monitor = tmp_path / "m.npz"
    fitted = smarla("train", train, "--out", monitor, "--d", "5", "--model", "smarla", "--json")
    assert fitted.returncode == 0, fitted.stderr
    document = strict_json(fitted.stdout)  # the whole of stdout is the one document
    assert document["monitor"]["model"] == "smarla" and document["file"] == str(monitor)
    assert document["monitor"]["level_d"] == 5.0
    replayed = smarla("replay", monitor, test, "--out", tmp_path / "r", "--json")
    assert replayed.returncode == 0, replayed.stderr
    rows = strict_json(replayed.stdout)["summary"]
    assert rows and all({"criterion", "TP", "FP", "FN"} <= set(row) for row in rows)
    evaluated = smarla("evaluate", monitor, test, "--out", tmp_path / "e", "--json")
    assert evaluated.returncode == 0, evaluated.stderr
    summary = strict_json(evaluated.stdout)
    assert summary["report"].endswith("index.md") and "rule_decisions" in summary
    quiet = smarla("replay", monitor, test, "--out", tmp_path / "q", "--quiet")
    assert quiet.returncode == 0, quiet.stderr
    assert "│" not in quiet.stdout and "wrote " in quiet.stdout  # no table, the result line
    loud = smarla("replay", monitor, test, "--out", tmp_path / "l")
    assert "│" in loud.stdout or "\t" in loud.stdout or "criterion" in loud.stdout


def test_train_agent_json_and_quiet(monkeypatch, tmp_path) -> None:
    """train-agent's document and its quiet mode, the training itself faked (two screens of
    the kind a recipe reports; a real training takes minutes)."""
    from recorders.training import CheckpointScreen, TrainingReport
    from smarla_logs import api
    from smarla_logs.pipeline.record import case

    screens = [CheckpointScreen(2000, 0.5, 40.0, 40.0), CheckpointScreen(4000, 0.1, 180.0, 180.0)]

    def fake_train(case_name, out, *, steps, seed, on_screen, overwrite):
        for screen in screens:
            on_screen(screen)
        report = TrainingReport(case_name, screens[1], True, screens)
        return api.TrainedAgent(case(case_name), report, Path(out).with_suffix(".json"))

    monkeypatch.setattr(api, "train_agent", fake_train)
    out = tmp_path / "agent.zip"
    trained = smarla("train-agent", "cartpole", "--out", out, "--steps", "4000", "--json")
    assert trained.returncode == 0, trained.stderr
    document = strict_json(trained.stdout)  # the whole of stdout is the one document
    assert document["screens"] == [
        {"steps": 2000, "unsafe_rate": 0.5, "mean_length": 40.0, "mean_return": 40.0},
        {"steps": 4000, "unsafe_rate": 0.1, "mean_length": 180.0, "mean_return": 180.0},
    ]
    assert document["kept"]["steps"] == 4000 and document["in_band"] is True
    assert document["band"] == list(case("cartpole").recipe.band)
    assert document["out"] == str(out) and document["report_file"] == str(out.with_suffix(".json"))
    assert "checkpoint" not in trained.stderr  # no progress bar either
    quiet = smarla("train-agent", "cartpole", "--out", out, "--steps", "4000", "--quiet")
    assert quiet.returncode == 0, quiet.stderr
    assert "mean length" not in quiet.stdout and "kept the 4000-step checkpoint" in quiet.stdout
    loud = smarla("train-agent", "cartpole", "--out", out, "--steps", "4000")
    assert "mean length" in loud.stdout  # the table the quiet run left out


def _fake_case_results(folder: Path) -> dict:
    """reproduce_case's results for one case, as its stages return them (smaller)."""
    decisions = {"TP": 8, "FP": 1, "FN": 2, "unsafe": 10, "decision_avg": 30.5}
    decisions |= {"remaining_pct_avg": 61.0}
    digest = {
        "d": 0.25,
        "n_states": 400,
        "holdout": {"f1-score": 0.91},
        "rule_decisions": decisions,
        "decision_table": [
            {"criterion": "upper", "threshold": 0.5, **decisions},
            {"criterion": "upper", "threshold": 0.75, **decisions, "TP": 5},
        ],
    }
    split = {"episodes": 100, "unsafe": 10, "mean_length": 150.0}
    return {
        "agent": {"sha256": "ab" * 32, "source": "cartpole.zip", "training": None},
        "logs": {"train": {**split, "folder": str(folder / "logs" / "train")}},
        "variants": {
            "default": digest
            | {"features": "presence", "lag": False, "train_on": "episodes", "report": "r"}
        },
        "calibrated": {
            "search": {"chosen_d": 0.5, "at_edge": False, "false_alarm_rate": 0.05},
            "summary": digest,
            "report": str(folder / "report-calibrated"),
            "comparison_folder": str(folder / "comparison"),
            "comparison": [{"monitor": "hybrid", "caught": "9 [8-10]"}],
        },
    }


def test_reproduce_json_and_quiet(monkeypatch, tmp_path) -> None:
    """reproduce's document, and where its stage log goes in each mode (the pipeline faked;
    tests/test_evaluation.py runs it for real)."""
    from smarla_logs import api
    from smarla_logs.pipeline.reproduce.stages import Reproduced

    def fake_reproduce(out, cases, scale, train_agents, *, jobs, docs, log, on_progress, overwrite):
        out.mkdir(exist_ok=True)  # as the real one takes its folder before its first line
        log("cartpole/agent: running")
        on_progress("recording cartpole train", 10, 10)
        results = {"cartpole": _fake_case_results(out / "cartpole")}
        return Reproduced(out, out / "results.md", out / "results.json", docs, 1.5, results)

    monkeypatch.setattr(api, "reproduce", fake_reproduce)
    out = tmp_path / "run"
    ran = smarla("reproduce", "--case", "cartpole", "--scale", "tiny", "--out", out, "--json")
    assert ran.returncode == 0, ran.stderr
    document = strict_json(ran.stdout)
    assert document["results_md"] == str(out / "results.md") and document["docs"] is None
    (case,) = document["cases"].values()
    assert case["folder"] == str(out / "cartpole") and case["logs"]["train"]["unsafe"] == 10
    default = case["variants"]["default"]
    assert default["d"] == 0.25 and default["holdout_macro_f1"] == 0.91
    assert [row["TP"] for row in default["paper_rule"]] == [8]  # T = 0.5 only
    assert case["calibrated"]["d"] == 0.5 and case["calibrated"]["rule_decisions"]["FP"] == 1
    assert "cartpole/agent: running" in ran.stderr  # the log on stderr
    assert "cartpole/agent: running" in (out / "run.log").read_text()
    quiet = smarla("reproduce", "--case", "cartpole", "--scale", "tiny", "--out", out, "-q")
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stdout == f"results: {out / 'results.md'}\n"
    assert "running" not in quiet.stderr and "recording" not in quiet.stderr  # nor a bar
    assert (out / "run.log").read_text().count("cartpole/agent: running") == 2


def test_inspect_opens_a_monitor_file(synthetic_logs, tmp_path) -> None:
    monitor = tmp_path / "m.npz"
    result = smarla("train", synthetic_logs / "train.mcap", "--out", monitor, "--d", "5")
    assert result.returncode == 0, result.stderr
    shown = smarla("inspect", monitor)
    assert shown.returncode == 0, shown.stderr
    assert "monitor of synthetic" in shown.stdout and "alarm rule: " in shown.stdout
    assert "written by " in shown.stdout and "smarla_logs" in shown.stdout
    document = strict_json(smarla("inspect", monitor, "--json").stdout)
    (described,) = document["monitors"]
    from smarla_logs import __version__

    assert described["written_by"]["smarla_logs"] == __version__
    assert described["train_episodes"] > 0 and len(described["agent_sha256"]) == 64
    assert described["alarm_rule"]["false_alarm_rate"] == described["false_alarm_budget"] == 0.05
    assert described["model"] in ("smarla", "hybrid") and described["design"]
    both = strict_json(smarla("inspect", monitor, synthetic_logs / "test.mcap", "--json").stdout)
    assert both["total"]["episodes"] == 20 and len(both["monitors"]) == 1


def test_piped_tables_are_never_cut(tmp_path) -> None:
    """Not a terminal (here a pipe, with COLUMNS=80 as CI sets it): a long file name and every
    column print whole, on one line."""
    from synthetic import write_log

    name = "a-log-with-a-long-name-" + "x" * 120 + ".mcap"
    write_log(tmp_path / name, [(i, 5, i % 3 == 0) for i in range(6)])
    from cli_misuses import REPO, smarla_command

    result = subprocess.run(
        [*smarla_command(), "inspect", str(tmp_path / name)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={**os.environ, "COLUMNS": "80"},
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    assert any(name in line for line in result.stdout.splitlines()), result.stdout
    assert "…" not in result.stdout


def test_help_renders_literally_and_flags_show_no_type() -> None:
    shown = smarla("record", "--help")
    assert shown.returncode == 0
    assert '".[ray]"' in shown.stdout and "<bool>" not in shown.stdout
    assert "<bool>" not in smarla("--help").stdout
    assert "[default: presence]" in smarla("train", "--help").stdout


def test_a_command_line_is_parsed_without_loading_a_model() -> None:
    """`--model`'s choices are the registered names (entry points): importing the command, as
    every `smarla` run does, loads no model's class (nor scikit-learn); `train --help` loads
    them to describe each, and a fit the one it fits."""
    from importlib.metadata import entry_points

    from smarla_logs.monitors import DEFAULT_MODEL, model_names, registered

    homes = sorted(registered(name).__module__ for name in model_names())
    code = "import sys, smarla_logs.cli\nprint(' '.join(sorted(sys.modules)))"
    loaded = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=600
    ).stdout.split()
    assert [home for home in homes if home in loaded] == []
    assert [m for m in loaded if m.split(".")[0] == "sklearn"] == []
    names = {ep.name for ep in entry_points(group="smarla.monitors")}
    assert set(model_names()) == names and len(homes) == len(names) >= 3  # the plug-in's too
    from cli_misuses import REPO
    from cli_run import run_cli

    shown = " ".join(run_cli(["train", "--help"], REPO, columns=80).stdout.split())  # plain text
    for name in model_names():
        assert (
            f"{name}{' (default)' * (name == DEFAULT_MODEL)}: {registered(name).description}"
            in (shown)
        )


def test_shell_completion_is_on() -> None:
    # Typer takes the shell named here only with its detection off; with it on, the shell is
    # looked for among the parent processes, and a pytest with no shell above it has none.
    shown = installed(
        "--show-completion", "bash", env={"_TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION": "1"}
    )
    assert shown.returncode == 0, shown.stderr
    assert "_SMARLA_COMPLETE" in shown.stdout and "complete " in shown.stdout
    assert "--install-completion" in smarla("--help").stdout
