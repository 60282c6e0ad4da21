"""Finding a case: by a name registered under the `smarla.cases` entry point (the three shipped
cases register theirs in pyproject.toml, as any package can), or by `package.module:ATTRIBUTE`.
Modules import only when asked for, so Cart-Pole never imports highway-env.

Two lookups, by where the name comes from. `get_case` takes what a user typed (the command
line, an api parameter): a registered name or `module:ATTRIBUTE`, the working folder importable
as `python -m` makes it. `registered_case` takes a name read from a file (a log's metadata, a
monitor's header): registered names only; nothing in a file chooses a module to import."""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import replace
from importlib.metadata import entry_points

from smarla_logs.base.case_plugins import GROUP as ENTRY_POINT_GROUP
from smarla_logs.base.case_plugins import registered_entry
from smarla_logs.base.errors import RecordingError

from .base import CaseStudy, StepOutcome, TrainingRecipe, outcome_of

__all__ = [
    "CaseStudy",
    "StepOutcome",
    "TrainingRecipe",
    "get_case",
    "known_cases",
    "outcome_of",
    "registered_case",
]


def known_cases() -> dict[str, str]:
    """Registered case names -> their import paths."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def import_object(spec: str, what: str):
    """`package.module:attribute` -> the attribute (dots after the colon walk attributes), the
    working folder importable. For what a user typed only, never for a name read from a file."""
    if os.getcwd() not in sys.path:  # as `python -m` does: the user's own modules import
        sys.path.insert(0, os.getcwd())
    return _imported(spec, what)


def _imported(spec: str, what: str):
    """`package.module:attribute` -> the attribute, from sys.path as it is."""
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise RecordingError(f"{what} {spec!r}: expected package.module:ATTRIBUTE")
    try:
        target = importlib.import_module(module_name)
    except ImportError as exc:
        raise RecordingError(f"{what} {spec!r}: cannot import {module_name} ({exc})") from None
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise RecordingError(f"{what} {spec!r}: {module_name} has no {attribute!r}")
        target = getattr(target, part)
    return target


def get_case(spec: str) -> CaseStudy:
    """A registered name (any case, any spelling of dashes/underscores) or an import path: what
    a user typed (the command line, an api parameter), never a name read from a file."""
    if ":" in spec:
        return _case_of(import_object(spec, "case"), spec, spec)
    case = registered_case(spec)
    if case is None:
        known = ", ".join(sorted(known_cases())) or "none registered"
        raise RecordingError(
            f"unknown case {spec!r}; known cases: {known} (or give package.module:CASE)"
        )
    return case


def registered_case(name: str) -> CaseStudy | None:
    """The case registered under `name` (any spelling of dashes/underscores), None where none
    is: the lookup for a name read from a file. Only the entry points' own import paths are
    imported, sys.path as it is: a name that reads `module:ATTRIBUTE` is no registered name."""
    point = registered_entry(name)
    if point is None:
        return None
    return _case_of(_imported(point.value, "case"), name, point.value)


def _case_of(case, spec: str, path: str) -> CaseStudy:
    if callable(case) and not isinstance(case, CaseStudy):
        case = case()  # a factory: `module:make_case`
    if not isinstance(case, CaseStudy):
        raise RecordingError(f"case {spec!r}: {path} is a {type(case).__name__}, not a CaseStudy")
    return replace(case, spec=spec)
