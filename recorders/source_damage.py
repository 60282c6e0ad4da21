"""What a damaged source lost, carried into whatever is made from it (annotated logs, Minari
datasets): the count and ids of its lost episodes, whether more may be lost than anything
counts, and the exit code `smarla inspect --check` gives the source (2 damaged but nothing
lost, 3 episodes lost or possibly lost), so a derived file never reads cleaner than its
source."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from smarla_logs.corpus.damage import EXIT_DAMAGED, EXIT_LOST  # as `inspect --check`

LISTED_IDS = 100  # lost episode ids kept in provenance (the count is always whole)


@dataclass(frozen=True)
class SourceDamage:
    damaged_files: int = 0
    lost: int = 0  # episodes the sources' reports list as lost
    lost_ids: tuple[int, ...] = ()  # of those, the ones with a known id
    uncounted: bool = False  # damage no summary counts: more may be lost
    problems: tuple[str, ...] = field(default=(), compare=False)

    @classmethod
    def of(cls, reports: Iterable) -> SourceDamage:
        """From the sources' FileReports (logformat.reader)."""
        reports = list(reports)
        lost = [episode for report in reports for episode in report.lost]
        return cls(
            damaged_files=sum(not report.intact for report in reports),
            lost=len(lost),
            lost_ids=tuple(e.episode_id for e in lost if e.episode_id is not None),
            uncounted=any(report.loss_uncounted for report in reports),
            problems=tuple(p for report in reports for p in report.problems),
        )

    @property
    def exit_code(self) -> int:
        if self.lost or self.uncounted:
            return EXIT_LOST
        return EXIT_DAMAGED if self.damaged_files else 0

    def describe(self) -> str:
        """One line for the user; empty for intact sources."""
        if not self.exit_code:
            return ""
        parts = [f"{self.damaged_files} damaged source file(s)"]
        if self.lost:
            parts.append(f"{self.lost} episode(s) of the source lost and left out")
        if self.uncounted:
            parts.append("more may be lost (damage that no summary counts)")
        if not self.lost and not self.uncounted:
            parts.append("no episode lost")
        return ": ".join(parts[:1]) + ("; " + ", ".join(parts[1:]) if parts[1:] else "")

    def provenance(self) -> dict:
        """For the output's metadata: what the source lost, so it travels with the output."""
        return {
            "source_intact": self.exit_code == 0,
            "source_damaged_files": self.damaged_files,
            "source_lost_episodes": self.lost,
            "source_lost_ids": list(self.lost_ids[:LISTED_IDS]),
            "source_loss_uncounted": self.uncounted,
        }
