"""A recording's wall-clock start: the time its log's messages count from (format 1.3).

A log's message times are its start plus the simulated time (steps of the case's step length,
episodes one second apart), so a log sits on the day it was recorded beside its other logs.
For reproducible files the start is pinned: by an option, or by SOURCE_DATE_EPOCH (the
reproducible-builds convention: integer seconds since 1970); otherwise it is now.
"""

from __future__ import annotations

import os
import time
from datetime import datetime

from ..base.errors import SettingsError

ENVIRONMENT_VARIABLE = "SOURCE_DATE_EPOCH"
_NS = 1_000_000_000
# Far enough below 2^64 ns (the year 2554) that a long recording's simulated time still fits.
LATEST_START_NS = 2**63


def parse_start(text: str, what: str = "--start-time") -> int:
    """Seconds since 1970 (an integer, as SOURCE_DATE_EPOCH) or an ISO 8601 time with its
    zone (2026-12-23T19:00:00Z) -> nanoseconds since 1970."""
    text = text.strip()
    if text.isdigit():
        start = int(text) * _NS
    else:
        try:
            moment = datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError:
            raise SettingsError(
                f"{what} {text[:40]!r}: give seconds since 1970 or an ISO 8601 time "
                "(2026-12-23T19:00:00Z)",
                setting="start_time",
            ) from None
        if moment.tzinfo is None:
            raise SettingsError(
                f"{what} {text[:40]!r}: give the time zone (Z for UTC)", setting="start_time"
            )
        start = int(moment.timestamp()) * _NS + moment.microsecond * 1000
    if not 0 <= start < LATEST_START_NS:
        raise SettingsError(f"{what} {text[:40]!r}: out of range", setting="start_time")
    return start


def recording_start_ns(given: str | int | None = None) -> int:
    """The start of a recording: `given` (nanoseconds, or text as parse_start reads it), else
    SOURCE_DATE_EPOCH, else now (to the millisecond)."""
    if isinstance(given, int):
        if not 0 <= given < LATEST_START_NS:
            raise SettingsError(f"start time {given} ns: out of range", setting="start_time")
        return given
    if given is not None:
        return parse_start(given)
    pinned = os.environ.get(ENVIRONMENT_VARIABLE, "").strip()
    if pinned:  # the environment's, not an option's: its error names no option
        if not pinned.isdigit() or int(pinned) * _NS >= LATEST_START_NS:
            raise SettingsError(
                f"{ENVIRONMENT_VARIABLE}={pinned[:40]!r}: not an integer number of seconds "
                "since 1970 (in range)"
            )
        return int(pinned) * _NS
    return time.time_ns() // 1_000_000 * 1_000_000
