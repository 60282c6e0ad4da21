"""`rerun rrd print` of a recording, by the Rerun of the Python running the tests: what a user's
own `rerun` shows of the file (its entity paths)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def rrd_print(path: Path) -> str:
    """What `rerun rrd print PATH` prints; the command must succeed."""
    printed = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "print", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert printed.returncode == 0, f"rerun rrd print {path}: {printed.stderr[-2000:]}"
    return printed.stdout
