"""The case-study registry; modules load lazily so Cart-Pole never imports highway-env."""

from __future__ import annotations

import importlib

from smarla_logs.errors import RecordingError

from .base import CaseStudy

CASE_MODULES = {"cartpole": "cartpole", "mountaincar": "mountaincar", "highway": "highway"}


def get_case(name: str) -> CaseStudy:
    key = name.lower().replace("-", "").replace("_", "")
    if key not in CASE_MODULES:
        known = ", ".join(CASE_MODULES)
        raise RecordingError(f"unknown case study {name!r}; known cases: {known}")
    return importlib.import_module(f"{__name__}.{CASE_MODULES[key]}").CASE
