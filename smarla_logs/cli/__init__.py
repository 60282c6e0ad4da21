"""The `smarla` command. Any SmarlaError becomes one line on stderr and exit code 1.

This package is the only part of smarla_logs that may import `recorders` (lazily, inside the
recording commands), so the analyser installs and runs without torch or gymnasium.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from ..errors import SmarlaError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Record RL episodes to MCAP and monitor them with SMARLA.",
)
console = Console()
err_console = Console(stderr=True)

REPO_ROOT = Path(__file__).resolve().parents[2]
SHIPPED_AGENTS = REPO_ROOT / "sample_logs" / "agents"

LogPaths = Annotated[list[Path], typer.Argument(help="MCAP log files or folders of them")]


def progress_bar() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[note]}"),
        TimeElapsedColumn(),
        console=err_console,
        transient=False,
    )


def shipped_agent(case: str) -> Path:
    from recorders.cases import get_case

    path = SHIPPED_AGENTS / f"{get_case(case).name}.zip"
    if not path.is_file():
        raise SmarlaError(f"{path}: no shipped agent for {case}; pass --agent")
    return path


def warn_lost(corpus) -> None:
    lost = corpus.lost()
    if lost:
        err_console.print(
            f"warning: {len(lost)} incomplete episode(s) skipped, e.g. "
            f"{lost[0][0]}: episode {lost[0][1].episode_id} ({lost[0][1].reason})"
        )


def main() -> None:
    try:
        # Without standalone mode click returns Exit codes instead of raising them.
        code = app(standalone_mode=False)
        sys.exit(code if isinstance(code, int) else 0)
    except SmarlaError as exc:
        err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
        sys.exit(1)
    except KeyboardInterrupt:
        err_console.print("interrupted")
        sys.exit(130)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except Exception as exc:  # click usage errors arrive here with standalone_mode=False
        import click

        if isinstance(exc, click.ClickException):
            exc.show()
            sys.exit(exc.exit_code)
        raise


# The commands register themselves on `app` when imported, in the order `smarla --help` lists.
from . import record_commands  # noqa: E402,F401,I001
from . import monitor_commands, evaluate_commands, viz_command  # noqa: E402,F401,I001
