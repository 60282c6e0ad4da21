"""`smarla ARGS` through its entry point (`smarla_logs.cli.main`) in this process: argv, a plain
terminal of `columns` columns, a working folder; what it printed and its exit code, as
subprocess.run would give them. A subprocess of its own costs ~1.5-2 s of interpreter start-up
and imports per run; the tests keep real runs of the installed command where start-up itself,
signals or several processes are what is tested."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path


def run_cli(args, cwd: Path, columns: int = 400) -> subprocess.CompletedProcess:
    from typer.testing import CliRunner

    from smarla_logs import cli

    args = [str(a) for a in args]
    isolated = CliRunner().isolation(env={"COLUMNS": str(columns), "NO_COLOR": "1"})
    widths = cli.console.width, cli.err_console.width
    with contextlib.chdir(cwd), isolated as (out, err, _):
        cli.console.width = cli.err_console.width = columns  # read from COLUMNS at import only
        try:
            cli.main(args)
            code = 0
        except SystemExit as exit_:
            code = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
        finally:
            cli.console.width, cli.err_console.width = widths
        sys.stdout.flush()
        sys.stderr.flush()
        stdout, stderr = out.getvalue().decode(), err.getvalue().decode()
    return subprocess.CompletedProcess(["smarla", *args], code, stdout, stderr)


def run_process(args, *, columns: int = 400, timeout: float = 600) -> subprocess.CompletedProcess:
    """`smarla ARGS` as `python -m smarla_logs.cli` in a process of its own, `columns` wide (rich
    wraps messages at 80 columns, where a long tmp path splits a phrase in two); `timeout` only
    guards against a hang."""
    return subprocess.run(
        [sys.executable, "-m", "smarla_logs.cli", *(str(a) for a in args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "COLUMNS": str(columns)},
    )
