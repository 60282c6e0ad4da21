"""A failed command leaves no output folder it made (its files were staged: staged_outputs; the
entry point's atomic.remove_folders_left_empty and release_locks for the commands that lock a
folder they add to), and never deletes what is in a folder."""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_run import run_cli

import smarla_logs.api
from smarla_logs.base.errors import SmarlaError
from smarla_logs.cli import EXIT_BUG


def test_a_failed_command_leaves_no_folder_it_made(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    result = run_cli(["analyse", "empty", "--out", "made/for/it"], tmp_path)
    assert result.returncode == 1 and "no CASE/train and CASE/test folders" in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1  # one error line (beside the progress bar's)
    assert not (tmp_path / "made").exists()  # nor the parents made for it


def test_a_folder_that_was_there_stays_with_its_files(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    there = tmp_path / "there"
    there.mkdir()
    (there / "notes.txt").write_text("mine")
    assert run_cli(["analyse", "empty", "--out", there], tmp_path).returncode == 1
    assert (there / "notes.txt").read_text() == "mine"


def raising(error: BaseException):
    def analyse(samples, out, **_):
        raise error

    return analyse


def writing_then_failing(samples, out, **_):
    from smarla_logs.io.staged_outputs import output_folder

    with output_folder(out, verb="analyse") as output:
        (output.folder / "part.md").write_text("half of it")
        raise SmarlaError("failed after writing")


@pytest.mark.parametrize(
    "analyse, code",
    [
        (raising(ZeroDivisionError("a bug")), EXIT_BUG),
        (raising(KeyboardInterrupt()), 130),
        (writing_then_failing, 1),  # what it wrote was staged, and goes with the run (issue 42)
    ],
)
def test_any_failure_leaves_no_folder_and_no_lock(tmp_path: Path, monkeypatch, analyse, code):
    monkeypatch.setattr(smarla_logs.api, "analyse", analyse)
    monkeypatch.delenv("SMARLA_DEBUG", raising=False)
    result = run_cli(["analyse", "anything", "--out", "out"], tmp_path)
    assert result.returncode == code, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [], list(tmp_path.iterdir())
