"""Every refusal the `smarla` command makes, the api makes too, in the same words (issue 40):
each case is one misuse as an api call and as a command line. The api's SettingsError names the
setting; the command shows the same message as a usage error (exit 2) against its option. And
the verbs' outputs have one writer each: evaluate writes its report once, a monitor that cannot
be written is one error class whichever verb writes it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cli_misuses import message
from cli_run import run_cli
from synthetic import write_log

from smarla_logs import api
from smarla_logs.base.errors import OutputError, SettingsError
from smarla_logs.base.words import in_words
from smarla_logs.cli.words import option_words

REPO = Path(__file__).resolve().parents[1]
BIG_SEED = 2**63 - 8  # ten episodes from it pass the largest episode id a log holds


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors.smarla import SafetyMonitor

    folder = tmp_path_factory.mktemp("refusals")
    logs = write_log(folder / "logs.mcap", [(i, 5, i % 3 == 0) for i in range(12)])
    SafetyMonitor.fit(load_corpus([logs]), d=5.0, trees=3, holdout=0).save(folder / "m.npz")
    write_log(folder / "other.mcap", [(100 + i, 5, i % 3 == 0) for i in range(12)])
    return folder


def _replay_csv_by_file(t: Path) -> None:
    with api.open_backend(None, 2):  # as --jobs 2: a replay by file
        api.replay(t / "m.npz", [t / "logs.mcap"], t / "r", csv=True)


SMARLA = {"model": "smarla"}
CASES = {
    "a test corpus for the calibrated search": (
        lambda t: api.select_level([t / "logs.mcap"], test=[t / "logs.mcap"]),
        "test",
        "select-level {t}/logs.mcap --test {t}/logs.mcap",
    ),
    "a budget for the paper's search": (
        lambda t: api.select_level(
            [t / "logs.mcap"],
            method="paper",
            settings=api.FitSettings(**SMARLA, false_alarm_rate=0.1),
        ),
        "false_alarm_rate",
        "select-level {t}/logs.mcap --method paper --false-alarm-rate 0.1",
    ),
    "prefixes for the paper's search": (
        lambda t: api.select_level(
            [t / "logs.mcap"],
            method="paper",
            settings=api.FitSettings(**SMARLA, train_on="prefixes"),
        ),
        "train_on",
        "select-level {t}/logs.mcap --method paper --train-on prefixes",
    ),
    "risk.csv from a replay by file": (
        _replay_csv_by_file,
        "csv",
        "replay {t}/m.npz {t}/logs.mcap --out {t}/r --csv --jobs 2",
    ),
    "resume with overwrite": (
        lambda t: api.record("cartpole", "agent.zip", 3, t / "x", resume=True, overwrite=True),
        "resume",
        "record cartpole --out {t}/x --resume --overwrite",
    ),
    "a last seed past the largest episode id": (
        lambda t: api.record("cartpole", "agent.zip", 10, t / "x", seed=BIG_SEED),
        "seed",
        f"record cartpole --out {{t}}/x --seed {BIG_SEED} --episodes 10",
    ),
    "a case not of the paper": (
        lambda t: api.reproduce(t / "p", ["nosuch"]),
        "cases",
        "reproduce --out {t}/p --case nosuch",
    ),
}
OPTIONS = {"cases": "--case"}  # where the command names a setting otherwise


def command_of(line: str):
    """The click command a command line runs."""
    import typer

    from smarla_logs.cli import app

    return typer.main.get_command(app).commands[line.split()[0]]


@pytest.mark.parametrize("case", CASES)
def test_the_api_refuses_what_the_command_refuses_in_the_same_words(scratch, case) -> None:
    call, setting, command = CASES[case]
    with pytest.raises(SettingsError) as raised:
        call(scratch)
    assert raised.value.setting == setting
    result = run_cli(command.format(t=scratch).split(), REPO)
    option = OPTIONS.get(setting, "--" + setting.replace("_", "-"))
    said = message(result, scratch)
    assert result.returncode == 2, result.stdout + result.stderr
    # The same refusal, each in its own words: the api's settings, the command's options.
    words = in_words(
        raised.value.args[0], lambda named: option_words(named, command=command_of(command))
    )
    assert said == f"Invalid value for '{option}': {words}".replace(str(scratch), "TMP")
    assert "--" not in str(raised.value)  # no option of the command in the api's words


def test_a_monitor_that_cannot_be_written_is_an_output_error_from_any_verb(scratch) -> None:
    folder = scratch / "a-folder.npz"
    folder.mkdir(exist_ok=True)  # a monitor file cannot replace a folder: said before the work
    with pytest.raises(OutputError, match="is a folder; give a file name"):
        api.calibrate(scratch / "m.npz", [scratch / "other.mcap"], folder, false_alarm_rate=0.25)
    with pytest.raises(OutputError, match="is a folder; give a file name"):
        settings = api.FitSettings(**SMARLA, d=5.0, trees=3)
        api.fit([scratch / "logs.mcap"], folder, settings=settings)


def test_evaluate_with_training_logs_writes_its_report_once(scratch, monkeypatch) -> None:
    # The comparison's fits are not what is tested (tests/test_comparison.py): a stand-in
    # gives its result, and the report's two files must each be written once, holding it.
    from smarla_logs.evaluation import report
    from smarla_logs.pipeline import evaluate as verb

    comparison = {"table": [{"monitor": "stand-in"}], "markdown": "## Comparison\n\nstand-in\n"}
    monkeypatch.setattr(verb, "compare_into", lambda *args, **kwargs: comparison)
    written = []
    real = report.atomic_write_text
    monkeypatch.setattr(
        report,
        "atomic_write_text",
        lambda path, text: (written.append(path.name), real(path, text)),
    )
    out = scratch / "e"
    evaluated = api.evaluate(
        scratch / "m.npz", [scratch / "other.mcap"], out, train=[scratch / "logs.mcap"]
    )
    assert sorted(written) == ["index.md", "summary.json"]  # each once, the comparison in it
    assert evaluated.comparison is comparison
    assert evaluated.summary["comparison"] == comparison["table"]
    assert json.loads((out / "summary.json").read_text())["comparison"] == comparison["table"]
    assert (out / "index.md").read_text().endswith("\n" + comparison["markdown"])
