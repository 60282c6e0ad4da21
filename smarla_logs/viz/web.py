"""`viz --web`: a recording in Rerun's web viewer, for a machine without a desktop.

Two servers, both on 127.0.0.1 only: the rerun binary hosting its web viewer (`--serve-web
--bind 127.0.0.1`), and a file server here that serves the one .rrd (and nothing else) over
HTTP, which the web viewer loads by URL. The file is served, not streamed through rerun's gRPC
proxy: the proxy of rerun 0.41 gave a served file to the first viewer only (a reload showed an
empty recording, measured), while a URL loads whole on every reload. From another machine,
forward both ports (`ssh -L`), as the printed line says.

The web viewer dies with this process, however it ends (a SIGKILL too): it is started as the
rerun binary itself, not through the `rerun` command's Python wrapper (whose child would outlive
it), with the kernel's parent-death signal (Linux), in a session of its own (so that Ctrl-C is
this process's to handle and stop() ends its whole group).

The web viewer opens at t=0: a `#when=t@STEP` in the recording's URL is ignored (measured in
Chromium, rerun 0.41's web viewer, the cursor's field read "#0"), so the line printed names the
step to go to.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass
from functools import partial
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import quote

from ..base.errors import SmarlaError
from ..io.backends import parent_death_signal_preexec
from .viewer import BIND, free_port, listening, panic_reason, rerun_binary, stop


class _OneFile(BaseHTTPRequestHandler):
    """GET /NAME: the one file, with the header a page of another port needs to read it."""

    def __init__(self, *args, path: Path, **kwargs):
        self.path_served = path
        super().__init__(*args, **kwargs)

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        if self.path.split("?")[0] != "/" + quote(self.path_served.name):
            self.send_error(404)
            return
        data = self.path_served.read_bytes()
        self.send_response(200)
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Access-Control-Allow-Origin", "*")
        self.end_headers()
        self.wfile.write(data)

    def log_message(self, *args) -> None:  # a request is no news to the user
        return


@dataclass
class WebViewer:
    """The running servers; `url` opens the recording in a browser."""

    url: str
    web_port: int
    file_port: int
    process: subprocess.Popen
    server: ThreadingHTTPServer

    def ssh_forward(self) -> str:
        """How to open it from another machine: both ports forwarded to the same numbers."""
        return (
            f"ssh -L {self.web_port}:{BIND}:{self.web_port} "
            f"-L {self.file_port}:{BIND}:{self.file_port} HOST"
        )

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        stop(self.process)


def web_command(web_port: int, grpc_port: int, executable: str = "rerun") -> list[str]:
    return [
        executable,
        "--serve-web",
        "--bind",
        BIND,
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
    ]


def serve_web(rrd: Path, *, web_port: int | None = None, start_seconds: float = 60.0) -> WebViewer:
    """Both servers started on 127.0.0.1, `rrd` ready to open at the returned URL; one-line
    SmarlaError when the web viewer cannot start."""
    rrd = Path(rrd).resolve()
    executable = shutil.which("rerun")
    if executable is None:
        raise SmarlaError("no `rerun` command on PATH (pip install rerun-sdk)")
    server = ThreadingHTTPServer((BIND, 0), partial(_OneFile, path=rrd))
    file_port = server.server_address[1]
    web_port = web_port or free_port()
    stderr = tempfile.TemporaryFile()
    process = subprocess.Popen(  # before the file server's thread: a fork with no other thread
        web_command(web_port, free_port(), rerun_binary(executable)),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        env={**os.environ, "RERUN_APP_ONLY": "true"},
        start_new_session=True,  # its own group: stopped whole, not left behind
        preexec_fn=parent_death_signal_preexec(),  # before the file server's thread starts
    )
    threading.Thread(target=server.serve_forever, daemon=True).start()
    deadline = time.monotonic() + start_seconds
    while time.monotonic() < deadline and process.poll() is None and not listening(web_port):
        time.sleep(0.1)
    if process.poll() is not None or not listening(web_port):
        reason = panic_reason(stderr) or "it did not listen"
        stop(process)
        server.shutdown()
        server.server_close()
        raise SmarlaError(f"{rrd.name}: the Rerun web viewer failed to start ({reason})")
    stderr.close()
    recording = f"http://{BIND}:{file_port}/{quote(rrd.name)}"
    url = f"http://{BIND}:{web_port}/?url={quote(recording, safe='')}"
    return WebViewer(url, web_port, file_port, process, server)
