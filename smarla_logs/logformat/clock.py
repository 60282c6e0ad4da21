"""A recording's wall-clock start: the time its log's messages count from (format 1.3).

A log's message times are its start plus the simulated time (steps of the case's step length,
episodes one second apart), so a log sits on the day it was recorded beside its other logs.
For reproducible files the start is pinned: by an option, or by SOURCE_DATE_EPOCH (the
reproducible-builds convention: integer seconds since 1970); otherwise it is now.
"""

from __future__ import annotations

import os
import time
from datetime import UTC, datetime

from ..base.errors import SettingsError
from ..base.words import Named, Verbatim, Worded

ENVIRONMENT_VARIABLE = "SOURCE_DATE_EPOCH"
_NS = 1_000_000_000
# Far enough below 2^64 ns (the year 2554) that a long recording's simulated time still fits.
LATEST_START_NS = 2**63


# Seconds since 1970 as a plain integer: ASCII digits only (str.isdigit() takes '²' and other
# digits int() refuses), their count bounded before int() reads them (5,000 digits passed
# Python's integer-string limit: a ValueError, exit 70). 2^63 ns is 9,223,372,036 s: 11 digits
# hold every start in range; a few leading zeros more are allowed.
_MAX_DIGITS = 20
_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)


def _plain_seconds(text: str) -> bool:
    return text.isascii() and text.isdigit()


def _given(text: str, what: str | None):
    """The value refused, as its message begins: `what` and the text (the environment's), or
    the start_time setting with it (the api's `start_time='...'`, the command's
    `--start-time '...'`: base/words.py)."""
    if what is not None:
        return f"{what} {_shown(text)}"
    return Worded(Named("start_time", Verbatim(_shown(text))))


def _seconds_ns(text: str, what: str | None, setting: str | None) -> int:
    """A plain integer of seconds since 1970 -> ns; out of range refused before int()."""
    digits = text.lstrip("0") or "0"
    start = int(digits) * _NS if len(digits) <= _MAX_DIGITS else LATEST_START_NS
    if start >= LATEST_START_NS:
        raise SettingsError(
            Worded(
                _given(text, what),
                f": out of range (seconds since 1970: {(LATEST_START_NS - 1) // _NS} at most)",
            ),
            setting=setting,
        )
    return start


def _shown(text: str) -> str:
    return repr(text[:40] + ("..." if len(text) > 40 else ""))


def parse_start(text: str, what: str | None = None) -> int:
    """Seconds since 1970 (a plain integer, as SOURCE_DATE_EPOCH) or an ISO 8601 time with its
    zone (2026-12-23T19:00:00Z) -> nanoseconds since 1970; anything else, or a time outside
    1970..2^63 ns, a SettingsError in one line."""
    text = text.strip()
    if _plain_seconds(text):
        return _seconds_ns(text, what, "start_time")
    try:
        if not text.isascii():  # an ISO time is ASCII; fromisoformat need not see the rest
            raise ValueError
        moment = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise SettingsError(
            Worded(
                _given(text, what),
                ": give seconds since 1970 or an ISO 8601 time "
                "(2026-12-23T19:00:00Z); seconds are plain digits 0-9",
            ),
            setting="start_time",
        ) from None
    if moment.tzinfo is None:
        raise SettingsError(
            Worded(_given(text, what), ": give the time zone (Z for UTC)"), setting="start_time"
        )
    since = moment - _EPOCH  # exact: a timedelta, no float rounding
    start = ((since.days * 86_400 + since.seconds) * 1_000_000 + since.microseconds) * 1000
    if not 0 <= start < LATEST_START_NS:
        raise SettingsError(Worded(_given(text, what), ": out of range"), setting="start_time")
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
        if not _plain_seconds(pinned):
            raise SettingsError(
                f"{ENVIRONMENT_VARIABLE}={_shown(pinned)}: not an integer number of seconds "
                "since 1970"
            )
        return _seconds_ns(pinned, ENVIRONMENT_VARIABLE, None)
    return time.time_ns() // 1_000_000 * 1_000_000
