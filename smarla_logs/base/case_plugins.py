"""The case plug-ins as the analyser finds them: by the name a log carries, among the
`smarla.cases` entry points only (nothing in a file chooses a module to import), each loaded by
its own entry point. The analyser reads a plug-in by its public attributes (`layout()`,
`static_scene`, `scene_of_states`) and never imports recorders/ (the record extra)."""

from __future__ import annotations

from importlib.metadata import EntryPoint, entry_points

from .errors import SmarlaError

GROUP = "smarla.cases"


def case_key(name: str) -> str:
    """A case's name in any spelling of case, dashes and underscores (as cases are named)."""
    return name.lower().replace("-", "").replace("_", "")


def registered_entry(name: str) -> EntryPoint | None:
    """The entry point registered under `name` (any spelling), None where none is."""
    key = case_key(name)
    return next((p for p in entry_points(group=GROUP) if case_key(p.name) == key), None)


def registered_plugin(name: str):
    """The case plug-in registered under `name`, loaded (a factory called), or None: none is
    registered, or it does not load here (as without the record extra)."""
    point = registered_entry(name)
    if point is None:
        return None
    try:
        case = point.load()
        if callable(case) and not hasattr(case, "layout"):
            case = case()  # a factory: `module:make_case`
    except (ImportError, SmarlaError):
        return None
    return case
