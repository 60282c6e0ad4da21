"""Every verb that reads logs says what it could not read (issue 48, item 2): each damaged file
once, in one line (how many episodes it gave, whether more may be lost), on the terminal, in
its JSON, summary.json, pages and the output's manifest (.smarla-output.json `warnings`); with
--strict a damaged input stops the verb before it writes anything, with the exit code `smarla
inspect --check` gives the file. Three damages: a log cut mid-file (a killed recording: no
summary, so the loss is unknown), a chunk damaged (its episode lost, counted by the summary),
the summary damaged (every episode read, nothing counts them: none lost)."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest
from cli_run import run_cli
from synthetic import record_spans, write_log

from smarla_logs.logformat import read_log

REPO = Path(__file__).resolve().parents[1]
MANIFEST = ".smarla-output.json"
INSPECT_EXIT = {"cut": 3, "chunk": 3, "summary": 2}  # what `inspect --check` says of each


def damaged(data: bytes, how: str) -> bytes:
    chunks = [(start, end) for opcode, start, end in record_spans(data) if opcode == 0x06]
    if how == "cut":  # inside a chunk, a little past the middle: no summary, no footer
        start, end = chunks[len(chunks) // 2]
        return data[: (start + end) // 2]
    if how == "chunk":  # a byte of one chunk's compressed data: its CRC fails
        start, end = chunks[3]
        at = (start + end) // 2
        return data[:at] + bytes([data[at] ^ 0xFF]) + data[at + 1 :]
    # the summary: a byte between its start (the footer says where) and the footer
    footer = len(data) - 8 - 29  # opcode, length, summary start, offset start, CRC; magic
    summary_start = struct.unpack_from("<Q", data, footer + 9)[0]
    at = summary_start + 20
    return data[:at] + bytes([data[at] ^ 0xFF]) + data[at + 1 :]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    return prepare(tmp_path_factory.mktemp("damaged"))


def prepare(folder: Path) -> Path:
    """A monitor fitted on train.mcap; per damage, HOW/test.mcap (a 30-episode log of other
    episodes, damaged) and analyse's HOW/samples/synthetic/{train,test}."""
    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors.smarla import SafetyMonitor

    train = write_log(folder / "train.mcap", [(i, 4 + i % 5, i % 3 == 0) for i in range(40)])
    SafetyMonitor.fit(load_corpus([train]), d=5.0, trees=3, holdout=0).save(folder / "m.npz")
    intact = write_log(folder / "test.mcap", [(100 + i, 4 + i % 5, i % 3 == 0) for i in range(30)])
    for how in INSPECT_EXIT:
        (folder / how).mkdir()
        (folder / how / "test.mcap").write_bytes(damaged(intact.read_bytes(), how))
        samples = folder / how / "samples" / "synthetic"
        (samples / "train").mkdir(parents=True)
        (samples / "test").mkdir()
        (samples / "train" / "train.mcap").write_bytes(train.read_bytes())
        (samples / "test" / "test.mcap").write_bytes((folder / how / "test.mcap").read_bytes())
    return folder


def verbs(folder: Path, how: str) -> dict[str, tuple[list, Path | None]]:
    """verb -> (its arguments, the output folder whose manifest it writes, or None)."""
    log, m, out = folder / how / "test.mcap", folder / "m.npz", folder / how / "out"
    return {
        "replay": (["replay", m, log, "--out", out / "r"], out / "r"),
        "replay by file": (["replay", m, log, "--out", out / "rj", "--jobs", "2"], out / "rj"),
        "replay --overlay": (["replay", m, log, "--out", out / "ro", "--overlay"], out / "ro"),
        "evaluate": (["evaluate", m, log, "--out", out / "e"], out / "e"),
        "check": (["check", m, log], None),
        "train": (
            ["train", log, "--out", out / "t.npz", "--model", "smarla", "--d", "5", "--trees", "3"],
            None,
        ),  # fmt: skip
        "calibrate": (
            ["calibrate", m, log, "--out", out / "c.npz", "--false-alarm-rate", "0.2"],
            None,
        ),  # fmt: skip
        "analyse": (
            [
                "analyse",
                folder / how / "samples",
                "--out",
                out / "a",
                "--model",
                "smarla",
                "--trees",
                "3",
            ],
            out / "a",
        ),  # fmt: skip
        "viz": (["viz", m, log, "--out", out / "v.rrd"], None),
        "compare": (
            ["compare", folder / "train.mcap", "--test", log, "--out", out / "cmp", "--seeds", "1"],
            out / "cmp",
        ),  # fmt: skip
    }


SLOW = {"evaluate", "analyse", "viz", "replay by file", "compare", "train", "calibrate"}
CASES = [
    pytest.param(how, verb, marks=[pytest.mark.slow] if verb in SLOW else [])
    for how in INSPECT_EXIT
    for verb in verbs(Path("."), how)
]


def log_of(folder: Path, how: str, verb: str) -> Path:
    """The damaged log the verb reads (analyse: its case's test logs)."""
    if verb == "analyse":
        return folder / how / "samples" / "synthetic" / "test" / "test.mcap"
    return folder / how / "test.mcap"


def damage_lines(text: str, log: Path) -> list[str]:
    return [line for line in text.splitlines() if f"{log}: damaged: " in line]


@pytest.mark.parametrize(("how", "verb"), CASES)
def test_every_verb_says_what_it_could_not_read(logs, how, verb) -> None:
    log = log_of(logs, how, verb)
    assert run_cli(["inspect", "--check", log], logs).returncode == INSPECT_EXIT[how]
    _, columns, report = read_log(log)
    args, output = verbs(logs, how)[verb]
    result = run_cli(args, logs)
    assert result.returncode in ((0, 4, 5) if verb == "check" else (0,)), result.stderr
    said = damage_lines(result.stderr, log)
    assert len(said) == 1 and said[0].startswith("warning: "), result.stderr  # once, one line
    line = said[0].removeprefix("warning: ")
    assert f"{len(columns.episode_id)} episode(s) read" in line, line
    if how == "cut":
        assert "the file ends without its summary" in line and "how many is unknown" in line
    elif how == "chunk":
        assert f"{len(report.lost)} lost" in line and "how many is unknown" not in line, line
    else:
        assert "none lost" in line and "summary" in line, line
    if output is not None:  # the manifest of what it wrote
        assert line in json.loads((output / MANIFEST).read_text())["warnings"]
    if verb == "evaluate":
        summary = json.loads((output / "summary.json").read_text())
        assert line in summary["warnings"]
        assert str(log) in (output / "index.md").read_text()
        assert str(log) in (output / "index.html").read_text()
    if verb in ("analyse", "compare"):
        assert str(log) in (output / "index.md").read_text()
        assert str(log) in (output / "index.html").read_text()
    if verb == "analyse":
        case_report = output / "synthetic" / "report"
        assert line in json.loads((case_report / "summary.json").read_text())["warnings"]


@pytest.mark.parametrize(("how", "verb"), CASES)
def test_strict_stops_on_a_damaged_input_with_inspects_exit_code(logs, how, verb) -> None:
    log = log_of(logs, how, verb)
    args, output = verbs(logs, how)[verb]
    strict_out = [str(a).replace(f"{how}/out", f"{how}/strict") for a in args]
    result = run_cli([*strict_out, "--strict"], logs)
    assert result.returncode == INSPECT_EXIT[how], (result.stdout, result.stderr)
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and str(log) in errors[0] and "--strict" in errors[0], errors
    assert not (logs / how / "strict").exists() or not any((logs / how / "strict").iterdir())


def test_json_carries_the_damage(logs) -> None:
    log = logs / "cut" / "test.mcap"
    out = logs / "cut" / "json"
    for args, key in (
        (["replay", logs / "m.npz", log, "--out", out / "r", "--json"], "warnings"),
        (["check", logs / "m.npz", log, "--json"], "warnings"),
    ):
        result = run_cli(args, logs)
        document = json.loads(result.stdout)
        assert any(f"{log}: damaged: " in warning for warning in document[key]), document


def test_an_intact_log_says_nothing(logs) -> None:
    result = run_cli(["replay", logs / "m.npz", logs / "test.mcap", "--out", logs / "ok"], logs)
    assert result.returncode == 0 and "damaged" not in result.stderr, result.stderr
    assert json.loads((logs / "ok" / MANIFEST).read_text())["warnings"] == []
    strict = run_cli(
        ["replay", logs / "m.npz", logs / "test.mcap", "--out", logs / "ok2", "--strict"], logs
    )
    assert strict.returncode == 0, strict.stderr
