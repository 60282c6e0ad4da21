"""A Rerun viewer this tool starts and drives: on 127.0.0.1 only (the rerun binary's default
bind address is 0.0.0.0), its stderr read here (a Rust panic of a screen's length when it finds
no graphics adapter) and never shown, driven through rerun's ViewerClient.

No rerun-sdk opens a local .rrd at a step by itself; measured with a headless viewer (Mesa's
lavapipe) reading ViewerClient.get_state()'s current_time after opening a file: rerun 0.41
opens at t=0 and 0.47 (the newest on PyPI) at the last step, whatever the blueprint's time
panel says (paused, or playing with a loop over a selection starting at the step: neither has
a field for the cursor, 0.47's TimePanel has no play_state at all); a file URL's `#when=t@9`
fragment is ignored by both (0.41's `about:recording?...#when=` is refused as an unknown
recording). What works is to drive a running viewer: `open_at` (`smarla viz --open`) moves the
cursor with ViewerClient.set_time. 0.41 stays pinned: 0.47 would change nothing here."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

from ..base.errors import SmarlaError
from ..io.backends import parent_death_signal_preexec

BIND = "127.0.0.1"
INSTALL_HINT = (
    "it needs a graphics stack: a GPU with its Vulkan driver, or Mesa's software one "
    "(Debian/Ubuntu: apt-get install mesa-vulkan-drivers)"
)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind((BIND, 0))
        return probe.getsockname()[1]


def viewer_command(port: int, *, headless: bool, executable: str = "rerun") -> list[str]:
    """The viewer: gRPC on 127.0.0.1:`port`, no welcome screen."""
    command = [executable, "--bind", BIND, "--port", str(port), "--hide-welcome-screen"]
    return command[:1] + ["--headless"] + command[1:] if headless else command


def listening(port: int) -> bool:
    with socket.socket() as probe:
        probe.settimeout(0.2)
        return probe.connect_ex((BIND, port)) == 0


def panic_reason(stderr_file) -> str:
    """The panic's message from the viewer's stderr (its first 'panicked at' line), if any."""
    stderr_file.seek(0)
    for line in stderr_file.read().decode(errors="replace").splitlines():
        if "panicked at" in line:
            return line.split("panicked at", 1)[1].strip(" :'")
    return ""


def exited(process: subprocess.Popen, grace_seconds: float = 5.0) -> bool:
    """Whether the viewer has gone (given a moment: a panic can follow the failed call)."""
    try:
        process.wait(timeout=grace_seconds)
    except subprocess.TimeoutExpired:
        return False
    return True


def first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def rerun_binary(executable: str) -> str:
    """The rerun binary that `executable` (the `rerun` on PATH) runs: itself where it is one,
    the binary of the rerun-sdk installed here where it is rerun-sdk's Python wrapper (which
    runs the binary as its child: a child that a parent-death signal of the wrapper's would
    not reach). RERUN_CLI_PATH, which the wrapper obeys, is obeyed too."""
    try:
        with open(executable, "rb") as stream:
            script = stream.read(2) == b"#!"
    except OSError:
        return executable
    if not script:
        return executable
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    binary = _sdk_binary()
    return str(binary) if binary and binary.is_file() and os.access(binary, os.X_OK) else executable


def _sdk_binary() -> Path | None:
    """The viewer binary rerun-sdk installs (its rerun_cli/rerun), found in the distribution's
    own file list rather than by importing its rerun_cli package; None without rerun-sdk."""
    from importlib import metadata

    try:
        files = metadata.files("rerun-sdk") or []
    except metadata.PackageNotFoundError:
        return None
    name = "rerun.exe" if os.name == "nt" else "rerun"
    for file in files:
        if file.name == name and file.parent.name == "rerun_cli":
            return Path(file.locate())
    return None


def start_viewer(
    port: int, stderr_file, *, headless: bool, detach: bool = False, start_seconds: float = 60.0
) -> subprocess.Popen:
    """The viewer process, once it listens (or has exited: the caller checks)."""
    executable = shutil.which("rerun")
    if executable is None:
        raise SmarlaError("no `rerun` command on PATH (pip install rerun-sdk)")
    if not detach:  # the binary itself, dying with this command (a killed one too)
        executable = rerun_binary(executable)
    process = subprocess.Popen(
        viewer_command(port, headless=headless, executable=executable),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=stderr_file,
        env={**os.environ, "RERUN_APP_ONLY": "true"},  # as rerun's spawn: no analytics prompt
        # Its own group, so that stop() ends the viewer binary the `rerun` script starts
        # (not the script alone); an opened (detach) viewer outlives this command.
        start_new_session=True,
        preexec_fn=None if detach else parent_death_signal_preexec(),
    )
    deadline = time.monotonic() + start_seconds
    while time.monotonic() < deadline:
        if process.poll() is not None or listening(port):
            break
        time.sleep(0.1)
    return process


def client(port: int):
    from rerun.experimental import ViewerClient

    return ViewerClient(f"rerun+http://{BIND}:{port}/proxy")


def load(viewer, rrd: Path, wait_seconds: float = 60.0) -> None:
    """Opens `rrd` in `viewer` and waits until it has loaded and its blueprint's views are up
    (moving the time cursor before then can lose the blueprint's time selection)."""
    viewer.open(Path(rrd).resolve().as_uri())
    deadline = time.monotonic() + wait_seconds
    while time.monotonic() < deadline:
        state = viewer.get_state()
        if state.recordings and not state.loading and state.views:
            time.sleep(1.0)  # a frame or two for the blueprint's time panel
            return
        time.sleep(0.2)
    raise RuntimeError(f"{rrd} did not load in {wait_seconds:.0f} s")


def show_step(process: subprocess.Popen, port: int, rrd: Path, *, timeline: str, step: int):
    """The client of the viewer `process` started on `port`, with `rrd` loaded and its time
    cursor paused at `step`; raises whatever stops it (RuntimeError: the viewer exited)."""
    if process.poll() is not None:
        raise RuntimeError("it exited")
    viewer = client(port)
    load(viewer, rrd)
    viewer.set_time(timeline, sequence=step, play_state="paused")
    return viewer


def open_at(
    rrd: Path, timeline: str, step: int, *, headless: bool = False, stderr_file=None
) -> tuple[subprocess.Popen, int]:
    """A viewer started on 127.0.0.1 with `rrd` open and its time cursor at `step`, left
    running: (its process, its port). One-line SmarlaError when it cannot start."""
    if not headless and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise SmarlaError(
            f"{rrd}: no desktop to open a viewer on (neither DISPLAY nor WAYLAND_DISPLAY is "
            f"set); copy the file to a machine with one and run `rerun {Path(rrd).name}`"
        )
    port = free_port()
    own_stderr = stderr_file is None
    stderr_file = stderr_file if stderr_file is not None else _temporary()
    process = start_viewer(port, stderr_file, headless=headless, detach=True)
    try:
        show_step(process, port, rrd, timeline=timeline, step=step)
    except Exception as exc:
        stop(process)
        reason = panic_reason(stderr_file) or first_line(exc)
        raise SmarlaError(
            f"{rrd}: the Rerun viewer failed to start ({reason}); {INSTALL_HINT}"
        ) from None
    finally:
        if own_stderr:
            stderr_file.close()
    return process, port


def _temporary():
    import tempfile

    return tempfile.TemporaryFile()


def _signal(process: subprocess.Popen, number: int) -> None:
    """To the process's whole group where it leads one (the viewer binary with it)."""
    try:
        if os.getpgid(process.pid) == process.pid:
            os.killpg(process.pid, number)
            return
    except ProcessLookupError:
        return
    process.send_signal(number)


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        _signal(process, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            _signal(process, signal.SIGKILL)
            process.wait()
