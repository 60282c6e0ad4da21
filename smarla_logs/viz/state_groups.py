"""Entity paths for a logged state vector: a few fields are plotted as they are; a large vector
made of repeated groups (v0_x ... v4_vy: five vehicles of the same five features, say) is
split by group, the first group (there the ego vehicle, first in its observation) on its own
and the rest folded under `others/`, so no panel draws 25 tangled series."""

from __future__ import annotations

import re

# Up to this many fields, one panel reads fine.
MAX_FLAT_FIELDS = 8
_GROUPED = re.compile(r"^(?P<group>[A-Za-z]+\d+)_(?P<field>.+)$")


def state_paths(fields: list[str]) -> list[str]:
    """The entity path under `state/` of each field, in the fields' order."""
    if len(fields) <= MAX_FLAT_FIELDS:
        return list(fields)
    matches = [_GROUPED.match(name) for name in fields]
    if not all(matches):
        return list(fields)
    groups: dict[str, list[str]] = {}
    for match in matches:
        groups.setdefault(match["group"], []).append(match["field"])
    shapes = {tuple(names) for names in groups.values()}
    if len(groups) < 2 or len(shapes) != 1:  # not repeats of one group
        return list(fields)
    first = next(iter(groups))
    return [
        f"{m['group']}/{m['field']}" if m["group"] == first else f"others/{m['group']}/{m['field']}"
        for m in matches
    ]


def first_group(paths: list[str]) -> str | None:
    """The group shown on its own (None where the fields are not grouped)."""
    return paths[0].split("/")[0] if paths and "/" in paths[0] else None
