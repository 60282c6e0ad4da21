"""A heavy library imported from the top of a stack of its own, not from deep inside a command.

CPython 3.11 keeps each thread's frames in 16 KiB chunks, maps a chunk when the frames outgrow
the last one and unmaps it as soon as they drop back below it: a call that keeps crossing a
chunk's edge maps and unmaps it every time (each map costs its page faults). scikit-learn's
import (SciPy's with it) makes a great many calls at a few depths; made from inside `smarla
train` (typer's and click's frames, then the command's) it mapped and unmapped one chunk
~25,000 times (strace: 16 KiB mmap/munmap from _PyThreadState_PopFrame), ~0.15 s of a 1.8 s
train of 23,000 steps. A new thread starts at the top of its own stack, as a script's
imports do (~2,500 there); the modules it imports are the process's.
"""

from __future__ import annotations

import sys
import threading
from importlib import import_module


def import_from_the_top(name: str) -> None:
    """Imports module `name` (where it is not imported yet) in a thread of its own, this one
    waiting for it; an error of the import is raised here."""
    if name in sys.modules:
        return
    failed: list[BaseException] = []

    def run() -> None:
        try:
            import_module(name)
        except BaseException as exc:  # raised again in the caller's thread
            failed.append(exc)

    thread = threading.Thread(target=run, name=f"import {name}", daemon=True)
    thread.start()
    thread.join()
    if failed:
        raise failed[0]
