"""Imports every module of the analyser: an import that pyproject does not declare fails here."""

import importlib
import pkgutil

import smarla_logs

names = [m.name for m in pkgutil.walk_packages(smarla_logs.__path__, "smarla_logs.")]
for name in names:
    if not name.endswith("__main__"):  # running it would start the command
        importlib.import_module(name)
print(f"imported {len(names)} modules")
