"""A log and its replay overlay opened together in a viewer, as a screenshot (docs/log-format.md):

    python tools/overlay_screenshot.py LOG.mcap OUT/risk.mcap SHOT.png   (in a checkout's root)

Both files go through Rerun's own MCAP import (`rerun mcap convert`, into one recording), are
merged (`rerun rrd merge`), and are shown by Rerun's web viewer, served on 127.0.0.1, in the
system's Chromium (SMARLA_CHROMIUM, default /usr/bin/chromium; software WebGL), which
playwright drives without downloading a browser. No Foxglove viewer installs offline here.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from smarla_logs.io.backends import parent_death_signal_preexec
from smarla_logs.viz.viewer import free_port, rerun_binary

SETTLE_SECONDS = 60.0  # the software rasteriser's first frames, and the data's arrival


def rerun(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "rerun", *args], check=True, capture_output=True)


def main(log: Path, overlay: Path, shot: Path) -> None:
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as work:
        parts = []
        for source in (log, overlay):
            part = Path(work) / f"{source.stem}.rrd"
            ids = ["--application-id", "smarla", "--recording-id", "smarla"]
            rerun("mcap", "convert", str(source), "-o", str(part), *ids)
            parts.append(str(part))
        merged = Path(work) / "both.rrd"
        rerun("rrd", "merge", *parts, "-o", str(merged))
        web, grpc = free_port(), free_port()
        # The rerun binary itself, dying with this process: `python -m rerun` runs it as a
        # child that terminating the wrapper leaves serving (and spinning a core) for good.
        server = subprocess.Popen(
            [rerun_binary(shutil.which("rerun") or "rerun"), "--serve-web", "--bind", "127.0.0.1"]
            + ["--web-viewer-port", str(web), "--port", str(grpc), str(merged)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=parent_death_signal_preexec(),
        )
        try:
            time.sleep(5)
            url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
            chromium = os.environ.get("SMARLA_CHROMIUM", "/usr/bin/chromium")
            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(
                    executable_path=chromium,
                    args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
                )
                page = browser.new_page(viewport={"width": 1600, "height": 900})
                page.goto(url)
                time.sleep(SETTLE_SECONDS)
                page.screenshot(path=str(shot))
                browser.close()
        finally:
            server.terminate()
            server.wait(timeout=30)
    print(f"wrote {shot}")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(*(Path(arg) for arg in sys.argv[1:]))
