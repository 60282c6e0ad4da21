"""Writes docs/cli.md's table of misuses from runs of the `smarla` entry point.

python tools/cli_doc.py
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from cli_misuses import DOC, MISUSES, message, prepare, row_line, run  # noqa: E402

BEGIN, END = "<!-- misuses: begin -->", "<!-- misuses: end -->"


def main() -> int:
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        os.environ["MINARI_DATASETS_PATH"] = str(folder / "minari")  # never the user's HOME
        prepare(folder)
        results = [run(misuse, folder) for misuse in MISUSES]
        rows = [row_line(m, message(r, folder)) for m, r in zip(MISUSES, results, strict=True)]
        wrong = [
            m.args for m, r in zip(MISUSES, results, strict=True) if r.returncode != m.exit_code
        ]
    if wrong:
        print(f"exit codes differ from the table for: {wrong}", file=sys.stderr)
        return 1
    table = "\n".join(["| command | what it prints | exit code |", "|---|---|---|", *rows])
    text = DOC.read_text()
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    DOC.write_text(f"{head}{BEGIN}\n{table}\n{END}{tail}")
    print(f"wrote {DOC.relative_to(REPO)}: {len(rows)} misuses")
    return 0


if __name__ == "__main__":
    sys.exit(main())
