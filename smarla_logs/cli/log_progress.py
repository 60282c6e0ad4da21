"""Progress for a console that is not a terminal (a CI log, a file, a pipe): rich draws a bar
there only once, at the end, with an empty time left. This prints one plain line per task at a
steady rate instead (every `interval` seconds, from a thread of its own, whether or not the
work reported in between), and one at the end: what is done of how much, the time so far, and
the time left at the rate so far."""

from __future__ import annotations

import threading

from rich.progress import Progress, Task

LOG_INTERVAL_SECONDS = 10.0


def clock(seconds: float | None) -> str:
    if seconds is None:
        return "-:--:--"
    whole = int(round(seconds))
    return f"{whole // 3600}:{whole // 60 % 60:02d}:{whole % 60:02d}"


def time_left(task: Task) -> float | None:
    """The time left at the rate so far (None before the first unit, or without a total):
    steadier than rich's estimate over its last 30 seconds, for work that reports rarely."""
    elapsed = task.elapsed
    if task.total is None or not task.completed or elapsed is None:
        return None
    return elapsed * max(0.0, task.total - task.completed) / task.completed


def progress_line(task: Task) -> str:
    """`DESCRIPTION DONE/TOTAL (P%), H:MM:SS elapsed, about H:MM:SS left: NOTE`."""
    if task.total is not None:
        done = (
            f" {task.completed:g}/{task.total:g} ({100 * task.completed / max(task.total, 1):.0f}%)"
        )
    else:  # work of unknown size: what it did so far, if it counts
        done = f" {task.completed:g} done" if task.completed else ""
    note = task.fields.get("note") or ""
    return (
        f"{task.description}{done}, {clock(task.elapsed)} elapsed, about "
        f"{clock(time_left(task))} left" + (f": {note}" if note else "")
    )


class LogProgress(Progress):
    """A Progress that tracks its tasks as rich's does and prints them as lines (above)."""

    def __init__(self, *columns, interval: float = LOG_INTERVAL_SECONDS, disable=False, **kw):
        super().__init__(*columns, disable=True, **kw)  # rich's own drawing, off
        self._silent = disable
        self._interval = interval
        self._stopped = threading.Event()
        self._ticker: threading.Thread | None = None
        self._printed = False  # a line so far (else the last lines only for work that counted)

    def start(self) -> None:
        if self._silent or self._ticker is not None:
            return
        self._stopped.clear()
        self._ticker = threading.Thread(target=self._tick, daemon=True)
        self._ticker.start()

    def _tick(self) -> None:
        while not self._stopped.wait(self._interval):
            self.print_lines()
            self._printed = True

    def stop(self) -> None:
        if self._ticker is None:
            return
        self._stopped.set()
        self._ticker.join()
        self._ticker = None
        # A command that failed at once leaves its error alone, with no line of empty work.
        self.print_lines(counted_only=not self._printed)

    def print_lines(self, counted_only: bool = False) -> None:
        for task in self.tasks:
            if counted_only and not task.completed:
                continue
            if task.visible and task.description:
                self.console.print(progress_line(task), markup=False, highlight=False)
