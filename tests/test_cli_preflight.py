"""Errors before the work, pointing the right way, as a user meets them: Ctrl-C, help at 80
columns, progress lines in a log, `python -m smarla_logs`. (The refusals of outputs, suffixes
and swapped arguments are rows of tests/data/cli_misuses.txt.)"""

from __future__ import annotations

import io
import os
import runpy
import signal
import sys
import time

import pytest
import typer
from cli_misuses import REPO
from cli_run import run_cli
from rich.console import Console

from smarla_logs import api, cli
from smarla_logs.cli.log_progress import LogProgress


def test_ctrl_c_prints_interrupted_and_exits_130(monkeypatch, tmp_path) -> None:
    def interrupted(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)  # the signal arrives first

    monkeypatch.setattr(api, "load_logs", interrupted)
    # Python's own Ctrl-C handler: a test run started in the background of a script (`cmd &`)
    # inherits SIGINT ignored, Python then installs none, and the sleep would end unbroken.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        ran = run_cli(["train", tmp_path, "--out", tmp_path / "m.npz"], REPO)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert ran.returncode == cli.EXIT_INTERRUPTED == 130, ran.stderr
    assert ran.stderr.strip().splitlines()[-1] == "interrupted"


def _commands(command, names=()):
    yield names, command
    for name, sub in getattr(command, "commands", {}).items():
        yield from _commands(sub, (*names, name))


@pytest.mark.parametrize("columns", [80])
def test_help_is_readable_at_80_columns(columns) -> None:
    """Every option name of every command whole, and no line wider than the terminal."""
    for names, command in _commands(typer.main.get_command(cli.app)):
        shown = run_cli([*names, "--help"], REPO, columns=columns)
        assert shown.returncode == 0, names
        assert all(len(line) <= columns for line in shown.stdout.splitlines()), names
        for param in command.get_params(command.context_class(command)):
            for option in [*param.opts, *param.secondary_opts]:
                if option.startswith("--") and not getattr(param, "hidden", False):
                    assert option in shown.stdout, (names, option)


def test_progress_in_a_log_is_lines_at_a_steady_rate_with_the_time_left() -> None:
    out = io.StringIO()
    console = Console(file=out, markup=False, width=200)
    with LogProgress(console=console, interval=0.05) as progress:
        task = progress.add_task("recording toy", total=4, note="")
        for done in range(1, 4):
            time.sleep(0.12)  # slower than the interval: a line between reports
            progress.update(task, completed=done, note=f"{done} unsafe")
    lines = out.getvalue().splitlines()
    assert len(lines) >= 4, lines  # a line as the work moves, at most one per tick
    assert all(line.startswith("recording toy ") and "-:--:--" not in line for line in lines)
    counts = [line.split(",")[0] for line in lines]
    assert len(set(counts)) == len(counts), lines  # each count once: no line twice
    assert "0/4 (0%)" in lines[0] and "left" not in lines[0]  # no time left before a unit
    assert all(", about 0:00:0" in line for line in lines[1:]), lines  # at the rate so far
    assert "3/4 (75%)" in lines[-1]


def test_python_m_smarla_logs_runs_the_command(monkeypatch, capsys) -> None:
    monkeypatch.setattr(sys, "argv", ["python -m smarla_logs", "--version"])
    with pytest.raises(SystemExit) as exited:
        runpy.run_module("smarla_logs", run_name="__main__")
    assert exited.value.code in (0, None) and capsys.readouterr().out.startswith("smarla ")
