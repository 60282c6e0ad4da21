"""The boosted model: the hybrid (its design chosen on the fit episodes) and, with feature set
"step", the per-step classifier (model.py). Its design choice (design.py), step features
(step_features.py), boosted trees (boosting.py, boost_fit.py, compiled_trees.py), the checks of
its files (checks.py, tree_checks.py) and its online step (online.py). Registered as `hybrid`
(pyproject.toml's smarla.monitors entry point); its files say "hybrid" or "step". Names import
on first use (lazy.py: no cycle through the interface)."""

from ..lazy import surface

_HOME = {"BoostedMonitor": "model", "HybridParams": "settings"}
__all__ = sorted(_HOME)

__getattr__ = surface(__name__, _HOME)
