"""Finding a case: by a name registered under the `smarla.cases` entry point (the three shipped
cases register theirs in pyproject.toml, as any package can), or by `package.module:ATTRIBUTE`.
Modules import only when asked for, so Cart-Pole never imports highway-env."""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import replace
from importlib.metadata import entry_points

from smarla_logs.base.errors import RecordingError

from .base import CaseStudy, StepOutcome, TrainingRecipe, outcome_of

ENTRY_POINT_GROUP = "smarla.cases"

__all__ = ["CaseStudy", "StepOutcome", "TrainingRecipe", "get_case", "known_cases", "outcome_of"]


def _key(name: str) -> str:
    return name.lower().replace("-", "").replace("_", "")


def known_cases() -> dict[str, str]:
    """Registered case names -> their import paths."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def import_object(spec: str, what: str):
    """`package.module:attribute` -> the attribute (dots after the colon walk attributes)."""
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise RecordingError(f"{what} {spec!r}: expected package.module:ATTRIBUTE")
    if os.getcwd() not in sys.path:  # as `python -m` does: the user's own modules import
        sys.path.insert(0, os.getcwd())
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
    """A registered name (any case, any spelling of dashes/underscores) or an import path."""
    path = spec if ":" in spec else None
    if path is None:
        registered = {_key(name): value for name, value in known_cases().items()}
        if _key(spec) not in registered:
            known = ", ".join(sorted(known_cases())) or "none registered"
            raise RecordingError(
                f"unknown case {spec!r}; known cases: {known} (or give package.module:CASE)"
            )
        path = registered[_key(spec)]
    case = import_object(path, "case")
    if callable(case) and not isinstance(case, CaseStudy):
        case = case()  # a factory: `module:make_case`
    if not isinstance(case, CaseStudy):
        raise RecordingError(f"case {spec!r}: {path} is a {type(case).__name__}, not a CaseStudy")
    return replace(case, spec=spec)
