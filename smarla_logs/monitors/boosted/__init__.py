"""The boosted model: the hybrid (its design chosen on the fit episodes) and, with feature set
"step", the per-step classifier. Step features (step_features.py), boosted trees (boosting.py,
boost_fit.py, compiled_trees.py), the checks of its files (checks.py, tree_checks.py) and its
online step (online.py). Registered as `hybrid` (pyproject.toml's smarla.monitors entry point);
its files say "hybrid" or "step". Names import on first use (no cycle through the interface)."""

from importlib import import_module

_HOME = {"BoostedMonitor": "model", "HybridParams": "settings"}
__all__ = sorted(_HOME)


def __getattr__(name: str):
    if name in _HOME:
        return getattr(import_module(f".{_HOME[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
