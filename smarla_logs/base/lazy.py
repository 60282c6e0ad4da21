"""A package surface whose names import from their homes on first use (PEP 562): naming the
surface imports none of its homes, so `import smarla_logs.api` costs nothing and a package's
__init__ makes no cycle through the modules that import it. The api's, smarla_logs.monitors'
and each model package's (monitors/lazy.py)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, MutableMapping
from importlib import import_module


def surface(
    package: str,
    home: Mapping[str, str],
    *,
    module: str | None = None,
    keep: MutableMapping[str, object] | None = None,
) -> Callable[[str], object]:
    """The module `__getattr__` of a surface: its name N is imported, when first asked for,
    from home[N], "module" (its N) or "module:name" (that name there), relative to `package`;
    any other name is an AttributeError naming `module` (default: `package`). keep: the
    surface's globals(), where each name is kept once asked (later lookups skip the hook)."""

    def __getattr__(name: str):
        where = home.get(name)
        if where is None:
            raise AttributeError(f"module {module or package!r} has no attribute {name!r}")
        origin, _, attribute = where.partition(":")
        value = getattr(import_module(f".{origin}", package), attribute or name)
        if keep is not None:
            keep[name] = value
        return value

    return __getattr__
