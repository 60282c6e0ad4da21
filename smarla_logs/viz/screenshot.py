"""A screenshot of the real Rerun viewer, headless (needs a graphics stack: a GPU, or Mesa's
software Vulkan driver lavapipe, Debian package mesa-vulkan-drivers). The viewer is started by
viewer.py: on 127.0.0.1, its stderr read, never shown."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from ..base.errors import SmarlaError
from .viewer import (
    INSTALL_HINT,
    exited,
    first_line,
    free_port,
    panic_reason,
    show_step,
    start_viewer,
    stop,
)

# A software renderer on a busy machine can miss the client's deadline for one frame: the
# screenshot is asked for again while the viewer runs.
ATTEMPTS = 3


def viewer_screenshot(
    rrd: Path, png: Path, timeline: str, step: int, *, settle_seconds: float = 2.0
) -> None:
    port = free_port()
    with tempfile.TemporaryFile() as stderr_file:
        process = start_viewer(port, stderr_file, headless=True)
        try:
            viewer = show_step(process, port, rrd, timeline=timeline, step=step)
            time.sleep(settle_seconds)  # let the viewer paint the step
            for attempt in range(ATTEMPTS):
                try:
                    viewer.save_screenshot(str(Path(png).resolve()))
                    break
                except Exception:
                    if attempt == ATTEMPTS - 1 or process.poll() is not None:
                        raise
        except Exception as exc:
            if not exited(process):  # running, but it did not answer
                raise SmarlaError(
                    f"{png}: the headless Rerun viewer did not answer ({first_line(exc)})"
                ) from None
            # It exited: it panics when it finds no graphics adapter.
            reason = panic_reason(stderr_file) or first_line(exc)
            raise SmarlaError(
                f"{png}: the headless Rerun viewer failed ({reason}); {INSTALL_HINT}"
            ) from None
        finally:
            stop(process)
