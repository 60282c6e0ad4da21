"""A package surface whose names import from their homes on first use (PEP 562): a model
package's __init__ then imports none of its modules, so naming the package makes no cycle
through the interface."""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module


def surface(package: str, home: dict[str, str]) -> Callable[[str], object]:
    """The module `__getattr__` of `package`: its name N is module `package.home[N]`'s N."""

    def __getattr__(name: str):
        if name in home:
            return getattr(import_module(f".{home[name]}", package), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
