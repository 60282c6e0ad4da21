"""Progress for a console that is not a terminal (a CI log, a file, a pipe): rich draws a bar
there only once, at the end, with an empty time left. This prints plain lines instead, from a
thread of its own every `interval` seconds: a line for each task whose count moved since its
last line (a task that has not moved for STILL_SECONDS gets one more, so a long step still
shows the run is alive), and at the end a line for each whose last count was not printed.
A line says what is done of how much, once (the description's own count, "design 3 of 10",
or else DONE/TOTAL), the time so far, and the time left at the rate so far where the work
done so far can tell it (none before the first unit: never a blank "-:--:--").

TimeLeftColumn is the same estimate for rich's bar on a terminal."""

from __future__ import annotations

import threading
import time

from rich.progress import MofNCompleteColumn, Progress, ProgressColumn, Task
from rich.text import Text

LOG_INTERVAL_SECONDS = 10.0
STILL_SECONDS = 60.0  # a task that has not moved for this long is printed again


def clock(seconds: float) -> str:
    whole = int(round(seconds))
    return f"{whole // 3600}:{whole // 60 % 60:02d}:{whole % 60:02d}"


def time_left(task: Task) -> float | None:
    """The time left at the rate so far (None before the first unit, or without a total):
    steadier than rich's estimate over its last 30 seconds, for work that reports rarely."""
    elapsed = task.elapsed
    if task.total is None or not task.completed or elapsed is None:
        return None
    return elapsed * max(0.0, task.total - task.completed) / task.completed


def left_words(task: Task) -> str:
    """`, about H:MM:SS left`, or nothing where the work so far cannot tell it (or it is
    done)."""
    left = None if task.finished else time_left(task)
    return "" if left is None else f", about {clock(left)} left"


def progress_line(task: Task, counts: bool = True) -> str:
    """`DESCRIPTION[ DONE/TOTAL (P%)], H:MM:SS elapsed[, about H:MM:SS left][: NOTE]`;
    counts=False where the description carries the count itself."""
    done = ""
    if counts and task.total is not None:
        done = (
            f" {task.completed:g}/{task.total:g} ({100 * task.completed / max(task.total, 1):.0f}%)"
        )
    elif counts and task.completed:  # work of unknown size: what it did so far
        done = f" {task.completed:g} done"
    note = task.fields.get("note") or ""
    return f"{task.description}{done}, {clock(task.elapsed or 0.0)} elapsed{left_words(task)}" + (
        f": {note}" if note else ""
    )


class TimeLeftColumn(ProgressColumn):
    """rich's bar's time left at the rate so far (time_left), blank where it cannot be told."""

    def render(self, task: Task) -> Text:
        return Text(left_words(task).removeprefix(", "))


class LogProgress(Progress):
    """A Progress that tracks its tasks as rich's does and prints them as lines (above)."""

    def __init__(self, *columns, interval: float | None = None, disable=False, **kw):
        super().__init__(*columns, disable=True, **kw)  # rich's own drawing, off
        self._silent = disable
        self._interval = LOG_INTERVAL_SECONDS if interval is None else interval
        # The description carries the count ("design 3 of 10") unless a column counts.
        self._counts = not columns or any(isinstance(c, MofNCompleteColumn) for c in columns)
        self._stopped = threading.Event()
        self._ticker: threading.Thread | None = None
        self._shown: dict = {}  # task id -> (its state when last printed, when)

    def start(self) -> None:
        if self._silent or self._ticker is not None:
            return
        self._stopped.clear()
        self._ticker = threading.Thread(target=self._tick, daemon=True)
        self._ticker.start()

    def _tick(self) -> None:
        while not self._stopped.wait(self._interval):
            self.print_lines()

    def stop(self) -> None:
        if self._ticker is None:
            return
        self._stopped.set()
        self._ticker.join()
        self._ticker = None
        self.print_lines(final=True)

    def _due(self, task: Task, state: tuple, final: bool) -> bool:
        shown = self._shown.get(task.id)
        if shown is None:
            # A command that failed at once leaves its error alone, with no line of empty work.
            return not final or bool(task.completed) or bool(self._shown)
        if shown[0] != state:
            return True
        return not final and time.monotonic() - shown[1] >= STILL_SECONDS

    def print_lines(self, final: bool = False) -> None:
        for task in self.tasks:
            if not (task.visible and task.description):
                continue
            state = (task.description, task.completed, task.total)  # its count, not its note
            if self._due(task, state, final):
                line = progress_line(task, self._counts)
                self.console.print(line, markup=False, highlight=False, soft_wrap=True)
                self._shown[task.id] = (state, time.monotonic())
