"""Writes docs/reliability.md from a run of the fault suites (in file order).

python tools/reliability_doc.py           # both tables: tests/test_reliability.py (and
                                          # test_kills.py) and _doors.py
python tools/reliability_doc.py --doors   # the doors' table only (the other kept as it is)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from fault_doc import DOC, DOORS, FAULTS, ROWS_FILE_VARIABLE, SUITES, render, rows_of  # noqa: E402


def main(argv: list[str]) -> int:
    tables = [DOORS] if "--doors" in argv else [FAULTS, DOORS]
    rows = rows_of(DOC.read_text()) if DOC.exists() else {FAULTS: [], DOORS: []}
    with tempfile.TemporaryDirectory() as folder:
        rows_file = Path(folder) / "rows.jsonl"
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "pytest",
                "-q",
                "-p",
                "no:randomly",
                "-p",
                "no:cacheprovider",
                "-p",
                "no:xdist",
                *(suite for table in tables for suite in SUITES[table]),
            ],
            cwd=REPO,
            env={**os.environ, ROWS_FILE_VARIABLE: str(rows_file)},
        )
        if result.returncode != 0:
            print("the fault suite failed; docs/reliability.md left as it was", file=sys.stderr)
            return result.returncode
        found = [json.loads(line) for line in rows_file.read_text().splitlines()]
    for table in tables:
        rows[table] = [row["line"] for row in found if row["table"] == table]
    DOC.write_text(render(rows))
    print(
        f"wrote {DOC.relative_to(REPO)}: " + ", ".join(f"{len(rows[t])} {t} rows" for t in tables)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
