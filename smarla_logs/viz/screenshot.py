"""A screenshot of the real Rerun viewer, headless (needs a graphics stack: a GPU, or Mesa's
software Vulkan driver lavapipe, Debian package mesa-vulkan-drivers).

The viewer is started here rather than by rerun's own spawn: so it listens on 127.0.0.1 only
(the rerun binary's default bind address is 0.0.0.0) and so its stderr (a Rust panic of a
screen's length when it finds no graphics adapter) is read here, never shown."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from ..errors import SmarlaError

BIND = "127.0.0.1"
INSTALL_HINT = (
    "it needs a graphics stack: a GPU with its Vulkan driver, or Mesa's software one "
    "(Debian/Ubuntu: apt-get install mesa-vulkan-drivers)"
)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind((BIND, 0))
        return probe.getsockname()[1]


def viewer_command(port: int, executable: str = "rerun") -> list[str]:
    """The headless viewer: gRPC on 127.0.0.1:`port`, no welcome screen."""
    return [
        executable,
        "--headless",
        "--bind",
        BIND,
        "--port",
        str(port),
        "--hide-welcome-screen",
    ]


def _listening(port: int) -> bool:
    with socket.socket() as probe:
        probe.settimeout(0.2)
        return probe.connect_ex((BIND, port)) == 0


def _reason(stderr_file) -> str:
    """The panic's message from the viewer's stderr (its first 'panicked at' line), if any."""
    stderr_file.seek(0)
    for line in stderr_file.read().decode(errors="replace").splitlines():
        if "panicked at" in line:
            return line.split("panicked at", 1)[1].strip(" :'")
    return ""


def start_viewer(port: int, stderr_file, start_seconds: float = 20.0) -> subprocess.Popen:
    executable = shutil.which("rerun")
    if executable is None:
        raise SmarlaError(
            "cannot take the screenshot: no `rerun` command on PATH (pip install rerun-sdk)"
        )
    process = subprocess.Popen(
        viewer_command(port, executable),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=stderr_file,
        env={**os.environ, "RERUN_APP_ONLY": "true"},  # as rerun's spawn: no analytics prompt
    )
    deadline = time.monotonic() + start_seconds
    while time.monotonic() < deadline:
        if process.poll() is not None or _listening(port):
            break
        time.sleep(0.1)
    return process


def viewer_screenshot(
    rrd: Path, png: Path, timeline: str, step: int, settle_seconds: float = 4.0
) -> None:
    from rerun.experimental import ViewerClient

    port = _free_port()
    with tempfile.TemporaryFile() as stderr_file:
        process = start_viewer(port, stderr_file)
        try:
            if process.poll() is not None:
                raise RuntimeError("exited")
            viewer = ViewerClient(f"rerun+http://{BIND}:{port}/proxy")
            viewer.open([str(Path(rrd).resolve())])
            time.sleep(settle_seconds)  # let the viewer ingest the file before painting
            viewer.set_time(timeline, sequence=step, play_state="paused")
            time.sleep(1.0)
            viewer.save_screenshot(str(Path(png).resolve()))
            if process.poll() is not None:
                raise RuntimeError("exited")
        except Exception:  # the viewer panics when it finds no graphics adapter
            reason = _reason(stderr_file) or "it stopped"
            raise SmarlaError(
                f"{png}: the headless Rerun viewer failed ({reason}); {INSTALL_HINT}"
            ) from None
        finally:
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
