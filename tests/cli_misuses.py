"""Misuses of the `smarla` command and what each must give, read from the table of
tests/data/cli_misuses.txt: the source of docs/cli.md's table (written by
`python tools/cli_doc.py`) and of tests/test_cli.py."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "cli.md"
TABLE = REPO / "tests" / "data" / "cli_misuses.txt"


@dataclass(frozen=True)
class Misuse:
    args: str  # {tmp}: a scratch folder holding afile, bad.npz, starts.json, logs.mcap, monitor.npz
    exit_code: int
    says: str  # must appear in what it prints


def read_table(path: Path) -> list[Misuse]:
    """The misuses of tests/data/cli_misuses.txt, in its order: `EXIT ARGS => SAYS` a line."""
    misuses = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        if " => " not in line:
            raise ValueError(f"{path}:{number}: no ' => ' between the arguments and the text")
        left, says = line.split(" => ", 1)
        code, _, args = left.partition(" ")
        misuses.append(Misuse(args, int(code), says))
    return misuses


MISUSES = read_table(TABLE)


def smarla_command() -> list[str]:
    """The installed console script beside this Python (the real entry point)."""
    script = Path(sys.executable).parent / "smarla"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "smarla_logs.cli"]


def prepare(folder: Path) -> None:
    """afile (not a log), bad.npz (not a monitor), starts.json (one Cart-Pole start),
    logs.mcap (a small synthetic corpus) and monitor.npz (fitted on it); for calibrate and
    check: other.mcap (more of the same source), wide.mcap (observations of size 5),
    three.mcap (3 actions), empty.mcap (no episodes), unsafe.mcap (no safe episode); for record:
    held/, a folder holding another recording's log."""
    sys.path.insert(0, str(REPO / "tests"))
    from synthetic import write_log

    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors.smarla.model import SafetyMonitor

    (folder / "afile").write_text("not a log")
    (folder / "bad.npz").write_text("not a monitor")
    (folder / "starts.json").write_text("[[0.0, 0.0, 0.0, 0.0]]")
    logs = write_log(folder / "logs.mcap", [(i, 5, i % 3 == 0) for i in range(12)])
    SafetyMonitor.fit(load_corpus([logs]), d=5.0, trees=3, holdout=0).save(folder / "monitor.npz")
    episodes = [(100 + i, 5, i % 3 == 0) for i in range(12)]
    write_log(folder / "other.mcap", episodes)
    write_log(folder / "wide.mcap", episodes, state_dim=5)
    write_log(folder / "three.mcap", episodes, n_actions=3)
    write_log(folder / "empty.mcap", [])
    write_log(folder / "unsafe.mcap", [(200 + i, 5, True) for i in range(4)])
    (folder / "held").mkdir()  # a folder holding another recording's logs (seeds 0-4)
    write_log(folder / "held" / "earlier.mcap", [(i, 5, False) for i in range(5)])


def run(misuse: Misuse, folder: Path) -> subprocess.CompletedProcess:
    """The misuse through the `smarla` entry point in this process (cli_run.py), from the
    repository's folder."""
    from cli_run import run_cli

    return run_cli(misuse.args.format(tmp=folder).split(), REPO)


def message(result: subprocess.CompletedProcess, folder: Path) -> str:
    """The line a user reads: a usage error's message (piped: click's `Error: ` line; in a
    terminal, typer's box), else the first line."""
    printed = result.stderr if result.stderr.strip() else result.stdout  # help: stdout
    lines = printed.replace(str(folder), "TMP").splitlines()
    error = next((i for i, line in enumerate(lines) if line.startswith("Error: ")), None)
    if error is not None:
        return " ".join(line.strip() for line in lines[error:] if line.strip())[len("Error: ") :]
    start = next((i for i, line in enumerate(lines) if line.startswith("╭─ Error")), None)
    if start is not None:
        box = []
        for line in lines[start + 1 :]:
            if line.startswith("╰"):
                break
            box.append(line.strip("│ "))
        return " ".join(part for part in box if part)
    return next((line.strip() for line in lines if line.strip()), "")


def row_line(misuse: Misuse, said: str) -> str:
    command = f"smarla {misuse.args.replace('{tmp}', 'TMP')}".strip()
    return f"| `{command}` | {said.replace('|', '/')} | {misuse.exit_code} |"
