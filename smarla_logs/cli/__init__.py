"""The `smarla` command.

Exit codes: 0 done; 1 a project error (SmarlaError: bad file, misuse the parser cannot see), one
line on stderr; 2 a usage error, with typer's usage message; 70 a bug (an exception nobody
raised on purpose), one line naming where to report it and how to get the traceback; 130
interrupted. `inspect --check` adds 2 and 3 for damaged logs, and so do annotate and
export minari for a damaged source (recorders/source_damage.py).

The commands parse, call smarla_logs.api, and print: every verb is called through the api;
the checks a command makes before one (and the few helpers around it) are imported where they
live: the pipeline's preflights, inputs and a verb's checks beside it (smarla_logs/pipeline/),
an output's checks and locks (smarla_logs/io/), from smarla_logs.monitors' surface the
settings' names its option types need and the registry; besides, the error hierarchy, the JSON
writer, the messages' words (base/words.py: a refusal naming a setting is said here with the
option of the command that runs, cli/words.py) and its own modules. Never recorders (the
pipeline reaches it, lazily, for the recording commands, so the analyser installs and runs
without torch or gymnasium). tests/test_layout.py holds it to that.

Start-up is part of every run: parsing a command line (`--help`, a usage error) imports no verb,
nor scikit-learn, pandas or pyarrow; each command imports what it uses inside its body
(tests/test_start_up.py).
"""

from __future__ import annotations

import os
import sys

from ..base.errors import SmarlaError
from ..io.atomic import folders_made, locks_held, release_locks, remove_folders_left_empty
from .common import (
    BUG_REPORT,
    EXIT_BUG,
    EXIT_INTERRUPTED,
    EXIT_PROJECT_ERROR,
    _debug,
    app,
    console,
    err_console,
    output_mode,
    recording_extra_modules,
)
from .words import reason_of, running

__all__ = [
    "EXIT_BUG",
    "EXIT_INTERRUPTED",
    "EXIT_PROJECT_ERROR",
    "app",
    "console",
    "err_console",
    "main",
]


def main(argv: list[str] | None = None) -> None:
    """Runs one command; whatever way it fails, it leaves no output folder it made that holds
    nothing (atomic.remove_folders_left_empty) and no lock file (atomic.release_locks)."""
    earlier, locked = folders_made(), locks_held()  # by earlier commands in this process
    try:
        _run(argv)
    except SystemExit as exit_:
        if exit_.code not in (0, None):
            remove_folders_left_empty(earlier)
            release_locks(locked)
        raise
    except BaseException:  # --debug's traceback of a bug
        remove_folders_left_empty(earlier)
        release_locks(locked)
        raise


def _run(argv: list[str] | None) -> None:
    _debug["on"] = os.environ.get("SMARLA_DEBUG", "") not in ("", "0")
    output_mode()  # each run starts with plain output (tests run several in one process)
    running(None)  # and names no option of an earlier run's command
    try:
        # Standalone mode: typer prints usage errors with the usage line and exits 2, and
        # turns Ctrl-C into exit 130 silently (we say it); every other exception reaches us.
        app(args=argv, prog_name="smarla", standalone_mode=True)
    except SystemExit as exit_:
        if exit_.code == EXIT_INTERRUPTED:
            err_console.print("interrupted")
        raise
    except KeyboardInterrupt:  # outside the command (typer's own handling)
        err_console.print("interrupted")
        sys.exit(EXIT_INTERRUPTED)
    except SmarlaError as exc:
        err_console.print(f"error: {reason_of(exc)}", soft_wrap=True)
        # A damaged input under --strict: inspect --check's code (corpus/damage.py), else 1.
        sys.exit(getattr(exc, "exit_code", EXIT_PROJECT_ERROR))
    except ModuleNotFoundError as exc:
        if exc.name not in recording_extra_modules():
            raise
        err_console.print(
            f"error: recording needs the record extra ({exc.name} is not installed): "
            'pip install torch==2.13.0 && pip install -e ".[record]"',
            soft_wrap=True,
        )
        sys.exit(EXIT_PROJECT_ERROR)
    except OSError as exc:  # the machine's doing (a full disk, a permission), not a bug
        where = f"{exc.filename}: " if exc.filename else ""
        err_console.print(f"error: {where}{exc.strerror or exc}", soft_wrap=True)
        sys.exit(EXIT_PROJECT_ERROR)
    except Exception as exc:
        if _debug["on"]:
            raise
        err_console.print(
            f"internal error: {type(exc).__name__}: {exc}. This is a bug in smarla: please "
            f"report it to {BUG_REPORT} with the traceback that `smarla --debug ...` (or "
            "SMARLA_DEBUG=1) prints.",
            soft_wrap=True,
        )
        sys.exit(EXIT_BUG)


# The commands register themselves on `app` when imported, in the order `smarla --help` lists.
from . import record_commands  # noqa: E402,F401,I001
from . import monitor_commands, evaluate_commands, viz_command  # noqa: E402,F401,I001
from . import archive_commands  # noqa: E402,F401,I001
from . import calibrate_commands  # noqa: E402,F401,I001
