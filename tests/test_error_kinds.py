"""Errors of one kind are one class (issue 40): each refusal below is of its kind's class, and
the base SmarlaError is raised only where no kind fits. Cheap: no fit, no recording."""

from __future__ import annotations

import ast
import fcntl
import os
from pathlib import Path

import pytest
from repo_paths import REPO

from smarla_logs.base.errors import (
    CorpusError,
    LogFormatError,
    MonitorError,
    OutputError,
    RecordingError,
    SettingsError,
)


def _file(tmp: Path, name: str = "afile", text: str = "not what it should be") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


def _output_folder_is_a_file(tmp: Path):
    from smarla_logs.cli.common import fresh_output_folder

    fresh_output_folder(_file(tmp))


def _output_file_is_a_folder(tmp: Path):
    from smarla_logs.pipeline.preflight import check_output_file

    check_output_file(tmp, ".npz")


def _output_file_under_a_file(tmp: Path):
    from smarla_logs.pipeline.preflight import check_output_file

    check_output_file(_file(tmp) / "monitor.npz", ".npz")


def _folder_locked_by_another_run(tmp: Path):
    from smarla_logs.io.atomic import LOCK_NAME, lock_output_folder

    folder = tmp / "out"
    folder.mkdir()
    # An flock on its own open file stands for another process's run.
    other = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        lock_output_folder(folder)
    finally:
        os.close(other)


def _recording_over_a_log(tmp: Path):
    from recorders.recorder import refuse_existing

    refuse_existing(tmp, [_file(tmp, "cartpole-seed0-000.mcap")], overwrite=False)


def _recording_folder_under_a_file(tmp: Path):
    from recorders.recorder import prepare_output

    prepare_output(_file(tmp) / "sub", [], overwrite=False)


def _start_states_missing(tmp: Path):
    from smarla_logs.cli.record_commands import load_starts

    load_starts(tmp / "starts.json")


def _start_states_not_json(tmp: Path):
    from smarla_logs.cli.record_commands import load_starts

    load_starts(_file(tmp, "starts.json", "[1, 2"))


def _unknown_model(tmp: Path):
    from smarla_logs.monitors import params_for

    params_for("forest")


def _no_trees(tmp: Path):
    from smarla_logs.monitors import params_for

    params_for("smarla", trees=0)


def _not_a_monitor(tmp: Path):
    from smarla_logs.monitors import load_monitor

    load_monitor(_file(tmp, "monitor.npz"))


def _not_a_log(tmp: Path):
    from smarla_logs.logformat.reader import read_log

    read_log(_file(tmp, "episodes.mcap"))


def _no_logs(tmp: Path):
    from smarla_logs.corpus import load_corpus

    load_corpus([tmp])


# Each kind's refusals, by the call that makes them and the words it says.
REFUSALS_BY_KIND = {
    OutputError: {
        _output_folder_is_a_file: "exists and is not a folder",
        _output_file_is_a_folder: "is a folder",
        _output_file_under_a_file: "exists and is not a folder",
        _folder_locked_by_another_run: "another smarla run",
        _recording_over_a_log: "already exists",
        _recording_folder_under_a_file: "cannot create output folder",
    },
    RecordingError: {_start_states_missing: "not found", _start_states_not_json: "not JSON"},
    SettingsError: {_unknown_model: "model must be one of", _no_trees: "trees"},
    MonitorError: {_not_a_monitor: "not a smarla monitor file"},
    LogFormatError: {_not_a_log: "not an MCAP file"},
    CorpusError: {_no_logs: "no .mcap logs"},
}
REFUSALS = [
    (kind, refusal, words)
    for kind, refusals in REFUSALS_BY_KIND.items()
    for refusal, words in refusals.items()
]


@pytest.mark.parametrize(
    ("kind", "refusal", "words"), REFUSALS, ids=[r.__name__.strip("_") for _, r, _ in REFUSALS]
)
def test_a_refusal_is_of_its_kinds_class(tmp_path, kind, refusal, words) -> None:
    with pytest.raises(kind, match=words) as refused:
        refusal(tmp_path)
    assert type(refused.value) is kind  # the kind's own class, not a subclass nor the base


# The base class is for what has no kind here: an external program (the Rerun viewer, on the
# desktop, in a browser, headless) and a URL that no file system reaches (read or write alike).
BASE_ONLY_IN = {
    "smarla_logs/viz/viewer.py",
    "smarla_logs/viz/web.py",
    "smarla_logs/viz/screenshot.py",
    "smarla_logs/io/storage.py",
}


def test_the_base_error_is_raised_only_where_no_kind_fits() -> None:
    raised = set()
    for package in ("smarla_logs", "recorders"):
        for path in sorted((REPO / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if (
                    isinstance(node, ast.Raise)
                    and isinstance(node.exc, ast.Call)
                    and getattr(node.exc.func, "id", None) == "SmarlaError"
                ):
                    raised.add(path.relative_to(REPO).as_posix())
    assert raised <= BASE_ONLY_IN, (
        f"SmarlaError raised where a kind exists: {raised - BASE_ONLY_IN}"
    )
