"""Writes docs/reliability.md from a run of the fault suite (in file order).

python tools/reliability_doc.py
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

from fault_doc import DOC, ROWS_FILE_VARIABLE, render  # noqa: E402


def main() -> int:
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
                "tests/test_reliability.py",
            ],
            cwd=REPO,
            env={**os.environ, ROWS_FILE_VARIABLE: str(rows_file)},
        )
        if result.returncode != 0:
            print("the fault suite failed; docs/reliability.md left as it was", file=sys.stderr)
            return result.returncode
        lines = [json.loads(line) for line in rows_file.read_text().splitlines()]
    DOC.write_text(render(lines))
    print(f"wrote {DOC.relative_to(REPO)}: {len(lines)} rows")
    return 0


if __name__ == "__main__":
    sys.exit(main())
