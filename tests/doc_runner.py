"""Runs a doc's blocks in order, as a stranger would, in an empty folder: ```python file=NAME
blocks are written as files, ```bash lines are run, ```python run blocks are run; any other
block is shown, not run. A step that fails fails the test, so the doc cannot drift from the tool."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

BLOCK = re.compile(r"```(\w+)([^\n]*)\n(.*?)```", re.S)


def doc_blocks(doc: Path) -> list[tuple[str, str, str]]:
    return [(kind, info.strip(), body) for kind, info, body in BLOCK.findall(doc.read_text())]


def shell_lines(body: str) -> list[str]:
    """A bash block's commands: its lines but blank and comment ones."""
    return [line for line in body.splitlines() if line.strip() and line[0] != "#"]


def run_command(
    command: str | list[str],
    folder: Path,
    env: dict[str, str] | None = None,
    *,
    check: bool = True,
) -> subprocess.CompletedProcess:
    """One step in `folder` with the venv running the tests on PATH; it must succeed (unless
    not `check`: the caller judges its exit status)."""
    environment = (
        os.environ
        | {
            "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
            "COLUMNS": "200",
        }
        | (env or {})
    )
    environment.pop("PYTHONPATH", None)  # the doc's modules import from the working folder alone
    result = subprocess.run(
        command,
        shell=isinstance(command, str),
        cwd=folder,
        env=environment,
        capture_output=True,
        text=True,
        timeout=600,
    )
    shown = command if isinstance(command, str) else command[-1][:80]
    assert result.returncode == 0 or not check, f"{shown}\n{result.stderr}\n{result.stdout}"
    return result


def run_doc(doc: Path, folder: Path, env: dict[str, str] | None = None) -> None:
    for kind, info, body in doc_blocks(doc):
        if kind == "python" and info.startswith("file="):
            (folder / info.split("=", 1)[1]).write_text(body)
        elif kind == "bash":
            for line in shell_lines(body):
                run_command(line, folder, env)
        elif kind == "python" and info == "run":
            run_command([sys.executable, "-c", body], folder, env)
        # any other block is configuration shown, not run
