"""Names are data: a name from a user or a file (a case, an env, an agent, a dataset id, a
state or action name, a folder shown in a page) never becomes a path outside its output folder,
a live link or markup. One helper per use:

- file_name / inside: a name that becomes a file name, refused unless it is one plain name;
- relative_link: a link in a page, built from path segments, each percent-encoded (so no
  segment can carry a scheme such as javascript:, a `/`, or `..`); checked_link for a whole
  href, refused unless it is a relative path;
- markdown_text / html_text: a name as text in Markdown or HTML (escaped, on one line);
- shown: a name quoted in an error message (repr, cut short).
"""

from __future__ import annotations

import html
import re
from pathlib import Path
from urllib.parse import quote

from .errors import OutputError
from .words import Worded

# What a name that becomes a file name may hold: the Minari import's case names and the logs'
# shard names both use it (a case name is the first part of a shard's file name).
FILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")
FILE_NAME_RULE = "1-100 letters, digits, '_', '.' or '-', starting with a letter or digit"
_SCHEME = re.compile(r"^\s*[A-Za-z][A-Za-z0-9+.-]*:")
# What can open markup mid-line: code, a link (or an image), a table cell's end; raw HTML is
# escaped as entities. (Emphasis is left: it cannot carry a link or a script.)
_MARKDOWN_SPECIAL = re.compile(r"([\\`\[\]|])")


def shown(name: object, limit: int = 60) -> str:
    """A name as an error message quotes it: repr (newlines and controls visible), cut short."""
    text = repr(str(name))
    return text if len(text) <= limit else text[: limit - 4] + "...'"


def is_file_name(name: object) -> bool:
    return isinstance(name, str) and bool(FILE_NAME.fullmatch(name)) and ".." not in name


def file_name(name: object, what: str) -> str:
    """`name` where it becomes (part of) a file name: one plain name, or OutputError naming
    `what` (the setting, a Named one or text naming one: base/words.py; or the file the name
    came from)."""
    if not is_file_name(name):
        raise OutputError(
            Worded(what, f": {shown(name)} is not a file name ({FILE_NAME_RULE}; no path, no '..')")
        )
    return str(name)


def inside(folder: str | Path, name: str, what: str) -> Path:
    """folder/name, checked to be a plain name inside `folder` (never a path out of it)."""
    return Path(folder) / file_name(name, what)


def relative_link(*segments: str) -> str:
    """A relative link of path segments (e.g. a case folder, "report", "index.html"), each
    percent-encoded: a segment's ':' '/' '?' '#' and spaces cannot make it anything but one
    path segment, and a segment of only dots is refused. Safe in Markdown's (...) and, after
    html_text, in an HTML attribute."""
    parts = []
    for segment in segments:
        if not segment or set(segment) <= {"."}:
            raise OutputError(f"{shown(segment)} cannot be a link's path segment")
        parts.append(quote(segment, safe=""))
    return "./" + "/".join(parts)


def checked_link(href: str) -> str:
    """A whole href given by a caller: a relative path only (no scheme such as javascript:
    or data:, no //host, no absolute path, no '..'), else OutputError."""
    if (
        _SCHEME.match(href)
        or href.startswith(("/", "\\"))
        or ".." in href.split("/")
        or any(ord(c) < 32 for c in href)
    ):
        raise OutputError(f"{shown(href)} is not a relative link")
    return href


def one_line(text: object) -> str:
    return " ".join(str(text).split())


def html_text(text: object) -> str:
    """Text (or an attribute's value) in HTML: escaped, quotes included, on one line."""
    return html.escape(one_line(text), quote=True)


def markdown_text(text: object) -> str:
    """Text in Markdown (a table cell, a list item, a link's words), on one line: "&" and "<"
    as entities (so raw HTML shows as text; ">" alone opens nothing mid-line), Markdown's
    specials backslash-escaped."""
    escaped = one_line(text).replace("&", "&amp;").replace("<", "&lt;")
    return _MARKDOWN_SPECIAL.sub(r"\\\1", escaped)
