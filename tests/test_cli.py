"""The command line through the real `smarla` entry point: every misuse of docs/cli.md gives its
exit code and message, never a traceback; bugs give one line; outputs are strict."""

from __future__ import annotations

import json
import os
import re
import subprocess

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


def installed(*args, timeout=600):
    """`smarla ARGS` by the installed command in a subprocess; `timeout` only guards against
    a hang."""
    from cli_misuses import REPO, smarla_command

    env = {**os.environ, "COLUMNS": "400"}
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
    assert (out / "index.html").is_file() and (out / "assets" / "plotly.min.js").is_file()
    assert re.search(r"(design|level) \d+ of \d+", result.stderr)  # what the fit was doing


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
    assert [row["monitor"] for row in summary["comparison"]] == [
        "smarla",
        "smarla-prefixes",
        "hybrid",
        "step-classifier",
        "q-threshold",
    ]
    assert (report / "roc_auc_by_step.png").is_file()
    assert "Monitors side by side" in (report / "index.md").read_text()


def test_train_shows_its_stage_and_quiet_keeps_the_result_lines(synthetic_logs, tmp_path) -> None:
    train = synthetic_logs / "train.mcap"
    shown = smarla("train", train, "--out", tmp_path / "a.npz", "--d", "5", "--model", "smarla")
    assert shown.returncode == 0, shown.stderr
    assert re.search(r"design 1 of 1 .*fitting the forest", shown.stderr)
    assert "elapsed" in shown.stderr and "left" in shown.stderr
    assert "hold-out" in shown.stdout  # the hold-out table
    quiet = smarla("train", train, "--out", tmp_path / "b.npz", "--d", "5", "--quiet")
    assert quiet.returncode == 0, quiet.stderr
    lines = quiet.stdout.strip().splitlines()
    assert lines[0].startswith("monitor: ") and any(x.startswith("alarm rule: ") for x in lines)
    assert "design" not in quiet.stderr and "hold-out" not in quiet.stdout
