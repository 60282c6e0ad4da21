"""JSON from a file, bounded: its size before it is parsed, its nesting depth as it is (the
parser's own recursion guard refuses a 100,000-deep array; what parses is measured without
recursion), so no deep or huge value reaches a caller. Every JSON a log, a monitor file, a
cache or a dataset carries is read through loads(); a ValueError names what is wrong, for the
caller to put its file to."""

from __future__ import annotations

import json
from typing import Any

MAX_DEPTH = 32  # the deepest our writers make is 4 (an env_config of gym.make's kwargs)
MAX_BYTES = 1 << 20  # per JSON value: metadata fields, headers, provenance


def depth_of(value: Any) -> int:
    """How deep lists and dicts nest in a parsed value (a scalar: 0), without recursion."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item
        if isinstance(item, (dict, list)):
            deepest = max(deepest, depth)
            stack.extend((child, depth + 1) for child in children)
    return deepest


def loads(text: str | bytes, *, max_bytes: int = MAX_BYTES, max_depth: int = MAX_DEPTH) -> Any:
    """json.loads, refusing text over max_bytes (before parsing) or nested over max_depth."""
    if len(text) > max_bytes:
        raise ValueError(f"a JSON value of {len(text)} bytes, over the {max_bytes} limit")
    try:
        value = json.loads(text)
    except RecursionError:
        raise ValueError(f"JSON nested over the {max_depth} limit") from None
    depth = depth_of(value)
    if depth > max_depth:
        raise ValueError(f"JSON nested {depth} deep, over the {max_depth} limit")
    return value
