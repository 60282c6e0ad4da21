"""SMARLA, the paper's model: the abstract states seen so far (abstraction.py, features.py), one
random forest over them (forest.py, with the incremental walk of incremental.py), its online
step (online.py) and the paper's RQ4 level search (level_search.py). Registered as `smarla`
(pyproject.toml's smarla.monitors entry point). Names import on first use, so that a module of
this package importing the interface never imports the model back."""

from importlib import import_module

_HOME = {"SafetyMonitor": "model", "SmarlaParams": "settings"}
__all__ = sorted(_HOME)


def __getattr__(name: str):
    if name in _HOME:
        return getattr(import_module(f".{_HOME[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
