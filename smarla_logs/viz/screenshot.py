"""A screenshot of the real Rerun viewer, headless (needs a graphics stack: a GPU, or Mesa's
software Vulkan driver lavapipe, Debian package mesa-vulkan-drivers)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

from ..errors import SmarlaError


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def viewer_screenshot(
    rrd: Path, png: Path, timeline: str, step: int, *, settle_seconds: float = 4.0
) -> None:
    from rerun.experimental import ViewerClient

    try:
        viewer = ViewerClient.spawn(headless=True, port=_free_port(), hide_welcome_screen=True)
    except Exception as exc:  # no rerun binary, or it could not start
        raise SmarlaError(
            f"cannot start a headless Rerun viewer for the screenshot ({exc})"
        ) from None
    try:
        viewer.open([str(Path(rrd).resolve())])
        time.sleep(settle_seconds)  # let the viewer ingest the file before painting
        viewer.set_time(timeline, sequence=step, play_state="paused")
        time.sleep(1.0)
        viewer.save_screenshot(str(Path(png).resolve()))
    except Exception as exc:  # the viewer panics when it finds no graphics adapter
        raise SmarlaError(
            f"{png}: the headless Rerun viewer failed ({exc}); it needs a "
            "graphics stack, e.g. Debian's mesa-vulkan-drivers"
        ) from None
    finally:
        try:
            viewer.quit()
        except Exception:  # already gone
            pass
