"""The recording metadata record: what a log is about, stored as MCAP Metadata (string map)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

from ..errors import LogFormatError
from .schema import FORMAT_VERSION

# Fields whose values are JSON inside the MCAP string map.
_JSON_FIELDS = ("env_config", "action_names", "state_fields", "library_versions", "extra")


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
        return record

    @classmethod
    def from_record(cls, record: dict[str, str], source: str) -> RecordingMetadata:
        try:
            values: dict[str, Any] = {}
            for key in cls.__dataclass_fields__:
                if key not in record:
                    if key in ("library_versions", "extra"):
                        continue
                    raise LogFormatError(f"{source}: metadata lacks {key!r}")
                values[key] = json.loads(record[key]) if key in _JSON_FIELDS else record[key]
            values["action_names"] = tuple(values["action_names"])
            values["state_fields"] = tuple(values["state_fields"])
            values["step_seconds"] = float(values["step_seconds"])
        except (ValueError, TypeError) as exc:
            raise LogFormatError(f"{source}: unreadable metadata ({exc})") from None
        return cls(**values)
