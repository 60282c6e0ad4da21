"""Real filesystems mounted for a test (needs root; skipped, saying why, without it)."""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def mounted(mount_args: list[str], at: Path, what: str) -> Iterator[None]:
    """`mount MOUNT_ARGS AT` for the block, unmounted after it; `what` names it in the skip."""
    at.mkdir()
    done = subprocess.run(["mount", *mount_args, str(at)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"{what} needs root ({done.stderr.decode().strip()[:80]})")
    try:
        yield
    finally:
        subprocess.run(["umount", str(at)], check=True)
