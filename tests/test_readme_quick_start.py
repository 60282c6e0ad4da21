"""The README's quick start, run as a stranger would: its blocks in order, in an empty folder
(so the shipped agent comes from the installed package, not from the checkout)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest
from doc_runner import run_command, shell_lines

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCK = re.compile(r"```(bash|python)\n(.*?)```", re.S)

pytestmark = pytest.mark.slow  # records 500 episodes


def quick_start() -> list[tuple[str, str]]:
    text = README.read_text()
    section = text[text.index("## Quick start") : text.index("## Results")]
    return BLOCK.findall(section)


def test_the_quick_start_runs_from_an_empty_folder(tmp_path) -> None:
    blocks = quick_start()
    assert [kind for kind, _ in blocks] == ["bash", "python"]
    for kind, body in blocks:
        if kind == "bash":
            for line in shell_lines(body):
                run_command(line, tmp_path)
        else:
            result = run_command([sys.executable, "-c", body], tmp_path)
    assert (tmp_path / "report" / "index.md").is_file()
    text = README.read_text()
    section = text[text.index("## Quick start") : text.index("## Results")]
    assert "open `report/index.html`" in section.strip().split("\n\n")[-1]  # it ends so
    page = (tmp_path / "report" / "index.html").read_text()
    assert '<script src="assets/plotly-basic.min.js">' in page
    assert (tmp_path / "report" / "assets" / "plotly-basic.min.js").stat().st_size > 1_000_000
    assert (tmp_path / "episodes.rrd").stat().st_size > 0
    assert "criterion" in result.stdout  # the Python block printed the summary table
