"""docs/your-own-monitor.md true as written (issue 49 item 7): every block run, in order, in a
folder that holds the checkout's sample logs, as its reader would: `python file=` blocks
written, `python run` blocks and `bash` lines run (`bash refused` ones must be refused, exit 2),
each `text` block found in what the step before it printed, each `python excerpt=PATH` block
found verbatim in PATH, the `toml` block in the example's pyproject.toml and its `pip install`
line's package installed from the checkout (the README's test command installs it)."""

from __future__ import annotations

import importlib.metadata
import sys
from pathlib import Path

import pytest
from doc_runner import doc_blocks, run_command, shell_lines

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "your-own-monitor.md"
PIP_LINE = "pip install -e examples/qgap_monitor"
KINDS = {("python", "file"), ("python", "run"), ("python", "excerpt"), ("bash", ""),
         ("bash", "refused"), ("text", ""), ("toml", "")}  # fmt: skip


def _words(text: str) -> str:
    """A command's output as its words one space apart, the box drawing of its errors (and
    the line breaks of a box or a terminal's width) left out."""
    return " ".join("".join(" " if ch in "│╭╮╰╯─" else ch for ch in text).split())


def test_every_block_of_the_doc_is_of_a_kind_the_test_runs() -> None:
    kinds = [(kind, info.split("=")[0]) for kind, info, _ in doc_blocks(DOC)]
    assert set(kinds) <= KINDS, set(kinds) - KINDS
    assert DOC.read_text().count("```") == 2 * len(kinds)  # no block of a kind it cannot see
    assert ("python", "file") in kinds and ("text", "") in kinds


def test_the_excerpts_and_the_entry_point_are_the_examples_own() -> None:
    import re

    example = REPO / "examples" / "qgap_monitor" / "qgap_monitor" / "__init__.py"
    lines = len([line for line in example.read_text().splitlines() if line.strip()])
    (quoted,) = re.findall(r"\((\d+) non-blank lines\)", DOC.read_text())
    assert int(quoted) == lines
    for kind, info, body in doc_blocks(DOC):
        if kind == "python" and info.startswith("excerpt="):
            assert body in (REPO / info.split("=", 1)[1]).read_text(), info
        if kind == "toml":
            shown = [line for line in body.splitlines() if not line.startswith("#")]
            pyproject = (REPO / "examples" / "qgap_monitor" / "pyproject.toml").read_text()
            assert all(line in pyproject.splitlines() for line in shown)


@pytest.mark.slow  # trains, evaluates and compares on the highway sample (about a minute)
def test_the_doc_runs_as_written(tmp_path) -> None:
    (tmp_path / "sample_logs").symlink_to(REPO / "sample_logs")
    printed = ""
    for kind, info, body in doc_blocks(DOC):
        if kind == "python" and info.startswith("file="):
            (tmp_path / info.split("=", 1)[1]).write_text(body)
        elif kind == "python" and info == "run":
            printed = run_command([sys.executable, "-c", body], tmp_path).stdout
        elif kind == "bash":
            printed = ""
            for line in shell_lines(body):
                if line.split("#")[0].strip() == PIP_LINE:  # installed by the test command
                    where = importlib.metadata.distribution("qgap-monitor").read_text(
                        "direct_url.json"
                    )
                    assert where and "examples/qgap_monitor" in where, where
                    continue
                if info == "refused":
                    printed += _refused(line, tmp_path)
                else:
                    done = run_command(line, tmp_path)
                    printed += done.stdout + done.stderr
        elif kind == "text":
            for line in body.splitlines():
                assert _words(line) in _words(printed), f"{line!r} not in:\n{printed}"
    assert (tmp_path / "out" / "qgap" / "qgap.rrd").stat().st_size > 0


def _refused(line: str, folder: Path) -> str:
    """What a command the doc shows refused printed; it must exit 2 (a usage error)."""
    done = run_command(line, folder, check=False)
    assert done.returncode == 2, f"{line}: exit {done.returncode}\n{done.stderr}"
    return done.stdout + done.stderr
