"""The recording metadata record: what a log is about, stored as MCAP Metadata (string map)."""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass, field
from typing import Any

from ..base import bounded_json
from ..base.errors import LogFormatError
from .schema import FORMAT_VERSION

# Fields whose values are JSON inside the MCAP string map.
_JSON_FIELDS = ("env_config", "action_names", "state_fields", "library_versions", "extra")
# No CRC covers a record outside a chunk: the writer adds this digest of all the other entries,
# so one flipped bit (a case name, a step length) is refused instead of read. Every format from
# DIGEST_FROM on writes it, so there a record without it was altered (a flipped bit in the key's
# name must not switch the check off); format "1" logs written before it existed have none and
# read as before.
DIGEST_KEY = "metadata_sha256"
DIGEST_FROM = (1, 1)
# Format 1.3 stores the recording's wall-clock start (ns since 1970; clock.py); older logs
# count their times from 1970 and read with a start of 0.
START_FROM = (1, 3)
# The whole record, refused before it is parsed (the walk checks a record's length before a
# byte is copied: a 200 MB record peaked at 2.2 GB). A shipped case's log has 3 KiB; the state names
# of a 10,000-number state fit many times over.
MAX_RECORD_BYTES = 4 << 20
# What each JSON field must hold once parsed: a wrong type is a malformed file, refused in one
# line (a string of action names read as a tuple of letters lost every episode).
_FIELD_TYPES = {
    "env_config": dict,
    "action_names": list,
    "state_fields": list,
    "library_versions": dict,
    "extra": dict,
}


def _field(key: str, text: str, source: str) -> Any:
    try:
        value = bounded_json.loads(text, max_bytes=MAX_RECORD_BYTES)
    except ValueError as exc:
        raise LogFormatError(f"{source}: metadata {key!r} is unreadable ({exc})") from None
    kind = _FIELD_TYPES[key]
    if not isinstance(value, kind):
        raise LogFormatError(
            f"{source}: metadata {key!r} is a JSON {type(value).__name__}, not a "
            f"{'list' if kind is list else 'object'} (a malformed log)"
        )
    if kind is list and not all(isinstance(item, str) for item in value):
        raise LogFormatError(f"{source}: metadata {key!r} holds a value that is not a string")
    if key == "library_versions" and not all(isinstance(v, str) for v in value.values()):
        raise LogFormatError(f"{source}: metadata 'library_versions' holds a non-string version")
    return value


def _as_tuple(version: str) -> tuple[int, ...]:
    """Version "1.2" -> (1, 2); "1" (how format 1.0 wrote it) -> (1, 0)."""
    parts = tuple(int(part) for part in version.split("."))
    return parts + (0,) * (2 - len(parts)) if len(parts) < 2 else parts


def _digest(record: dict[str, str]) -> str:
    entries = {key: value for key, value in record.items() if key != DIGEST_KEY}
    return hashlib.sha256(json.dumps(entries, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class RecordingMetadata:
    case: str
    env_id: str
    env_config: dict[str, Any]
    agent_name: str
    agent_sha256: str
    action_names: tuple[str, ...]
    state_fields: tuple[str, ...]
    safety_rule: str
    step_seconds: float
    library_versions: dict[str, str] = field(default_factory=dict)
    format_version: str = FORMAT_VERSION
    extra: dict[str, Any] = field(default_factory=dict)
    start_time_ns: int = 0  # the log's first message time: the recording's wall-clock start

    @property
    def n_actions(self) -> int:
        return len(self.action_names)

    @property
    def state_dim(self) -> int:
        return len(self.state_fields)

    def to_record(self) -> dict[str, str]:
        values = asdict(self)
        record = {}
        for key, value in values.items():
            record[key] = json.dumps(value, sort_keys=True) if key in _JSON_FIELDS else str(value)
        record[DIGEST_KEY] = _digest(record)
        return record

    @classmethod
    def from_record(cls, record: dict[str, str], source: str) -> RecordingMetadata:
        size = sum(len(str(key)) + len(str(value)) for key, value in record.items())
        if size > MAX_RECORD_BYTES:
            raise LogFormatError(
                f"{source}: its metadata record holds {size} bytes, over the "
                f"{MAX_RECORD_BYTES >> 20} MiB limit"
            )
        if DIGEST_KEY in record and record[DIGEST_KEY] != _digest(record):
            raise LogFormatError(
                f"{source}: metadata digest mismatch (the recording's metadata record was altered)"
            )
        unknown = sorted(set(record) - set(cls.__dataclass_fields__) - {DIGEST_KEY})
        if unknown:  # no writer of any format adds one: a key's name was altered
            raise LogFormatError(
                f"{source}: metadata entry {unknown[0][:40]!r} is not one the format defines "
                "(the recording's metadata record was altered)"
            )
        version = str(record.get("format_version", ""))
        if not re.fullmatch(r"\d+(\.\d+)*", version):
            raise LogFormatError(f"{source}: unreadable format version {version[:40]!r}")
        if _as_tuple(version) > _as_tuple(FORMAT_VERSION):
            raise LogFormatError(
                f"{source}: log format version {version} is newer than this smarla-logs reads "
                f"(up to {FORMAT_VERSION}); upgrade smarla-logs to read it"
            )
        if version.split(".")[0] != FORMAT_VERSION.split(".")[0]:
            raise LogFormatError(
                f"{source}: log format version {version}; this smarla-logs reads versions "
                f"1 to {FORMAT_VERSION}"
            )
        if DIGEST_KEY not in record and _as_tuple(version) >= DIGEST_FROM:
            raise LogFormatError(
                f"{source}: metadata lacks its {DIGEST_KEY} (format {version} always writes "
                "one: the recording's metadata record was altered)"
            )
        try:
            values: dict[str, Any] = {}
            for key in cls.__dataclass_fields__:
                if key not in record:
                    if key in ("library_versions", "extra"):
                        continue
                    if key == "start_time_ns" and _as_tuple(version) < START_FROM:
                        continue
                    raise LogFormatError(f"{source}: metadata lacks {key!r}")
                text = record[key]
                values[key] = _field(key, text, source) if key in _JSON_FIELDS else text
            values["action_names"] = tuple(values["action_names"])
            values["state_fields"] = tuple(values["state_fields"])
            values["step_seconds"] = float(values["step_seconds"])
            if "start_time_ns" in values:
                values["start_time_ns"] = int(values["start_time_ns"])
                if not 0 <= values["start_time_ns"] < 2**63:
                    raise ValueError(f"start_time_ns {values['start_time_ns']} out of range")
        except (ValueError, TypeError) as exc:
            raise LogFormatError(f"{source}: unreadable metadata ({exc})") from None
        return cls(**values)
