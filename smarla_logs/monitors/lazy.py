"""A model package's surface (smarla/, boosted/: `__getattr__ = surface(__name__, _HOME)`),
whose names import from their homes on first use (PEP 562): the package's __init__ then
imports none of its modules, so naming the package makes no cycle through the interface. The
surface is base/lazy.py's, the api's and smarla_logs.monitors' own too."""

from ..base.lazy import surface

__all__ = ["surface"]
