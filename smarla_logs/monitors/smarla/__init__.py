"""SMARLA, the paper's model: the abstract states seen so far (features.py, on monitors'
abstraction.py), one random forest over them (forest.py, with the incremental walk of
incremental.py) and its online step (online.py); the paper's RQ4 level search is monitors'
level_search.py. Registered as `smarla` (pyproject.toml's smarla.monitors entry point). Names
import on first use (lazy.py), so that a module of this package importing the interface never
imports the model back."""

from ..lazy import surface

_HOME = {"SafetyMonitor": "model", "SmarlaParams": "settings"}
__all__ = sorted(_HOME)

__getattr__ = surface(__name__, _HOME)
