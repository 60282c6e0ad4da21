"""What a corpus could not read, said by every verb that reads logs: one line per damaged file
(how many episodes it gave, how many it lost, whether more may be lost than anything counts),
for the terminal, summary.json, the pages and the output's manifest alike; and `--strict`
(strict_reading), under which a damaged input stops the verb before it writes anything, with
the exit code `smarla inspect --check` gives the file (2 damaged but nothing lost, 3 episodes
lost or possibly lost).

A file cut short (a killed recording, a partial copy) loses an unknown number of episodes:
nothing left in it counts them. That loss is the one most easily left unsaid, so it is said
in the same line as a counted one.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterable, Iterator

from ..base.errors import CorpusError
from ..base.words import Named, Worded

EXIT_DAMAGED, EXIT_LOST = 2, 3  # as `smarla inspect --check`
# The setting, as the api gives it (a context manager) and the command (its --strict).
STRICT = Named("strict", True, api_words="strict_reading(True)")
_STRICT = contextvars.ContextVar("smarla_strict_reading", default=False)


class DamagedInputError(CorpusError):
    """A damaged log under --strict (strict_reading): `exit_code` is 2 or 3, as `smarla
    inspect --check` gives the file."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


def damage_line(report) -> str | None:
    """One line for a file whose recovery report (logformat.FileReport) is not intact; None
    for an intact one."""
    if report.intact:
        return None
    parts = [f"{report.episodes} episode(s) read"]
    if report.lost:
        first = report.lost[0]
        which = "id unknown" if first.episode_id is None else first.episode_id
        parts.append(f"{len(report.lost)} lost (e.g. episode {which}: {first.reason})")
    if report.loss_uncounted:
        why = (
            "the file ends without its summary (a killed recording or a cut file)"
            if not report.footer_found
            else "bytes inside it were unreadable and no readable summary counts what they held"
        )
        parts.append(f"{why}: episodes may be lost, how many is unknown")
    elif not report.lost:
        problem = report.problems[0] if report.problems else None
        if problem is None and report.unverified_chunks:
            problem = f"{report.unverified_chunks} chunk(s) without a CRC: not verified"
        parts.append(f"none lost ({problem or 'not intact'})")
    return f"{report.path}: damaged: " + "; ".join(parts)


def damage_warnings(reports: Iterable) -> list[str]:
    """damage_line of each damaged file, in file order (each file once)."""
    lines, seen = [], set()
    for report in reports:
        line = damage_line(report)
        if line is not None and report.path not in seen:
            seen.add(report.path)
            lines.append(line)
    return lines


def damage_exit_code(reports: Iterable) -> int:
    """`smarla inspect --check`'s exit code for these files: 3 when episodes were lost or may
    have been, 2 when a file is damaged with nothing lost, 0 when all are intact."""
    reports = list(reports)
    if any(report.lost or report.loss_uncounted for report in reports):
        return EXIT_LOST
    return EXIT_DAMAGED if any(not report.intact for report in reports) else 0


@contextlib.contextmanager
def strict_reading(strict: bool = True) -> Iterator[None]:
    """Within it (strict=True), a verb given a damaged log stops (refuse_damaged) instead of
    going on with what the file held and saying so."""
    token = _STRICT.set(strict)
    try:
        yield
    finally:
        _STRICT.reset(token)


def refuse_damaged(reports: Iterable) -> None:
    """Under strict_reading, a DamagedInputError naming the first damaged file (and how many
    more there are), with inspect --check's exit code; nothing otherwise."""
    if not _STRICT.get():
        return
    reports = list(reports)
    lines = damage_warnings(reports)
    if not lines:
        return
    more = f" (and {len(lines) - 1} more damaged file(s))" if len(lines) > 1 else ""
    raise DamagedInputError(
        Worded(f"{lines[0]}{more}; ", STRICT, " stops on a damaged input"),
        damage_exit_code(reports),
    )
