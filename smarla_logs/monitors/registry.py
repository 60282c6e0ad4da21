"""Finding a model: by the name it is registered under in the `smarla.monitors` entry-point
group (the two shipped models register theirs in pyproject.toml, as any installed package can:
docs/your-own-monitor.md). A registered name is a model `smarla train --model NAME` fits; a
model's files may carry other names too (its `file_models`: the boosted model's "step").
Models import only when asked for, so opening a SMARLA file never imports the boosted model.

A registered class is a monitor model: its `Params` a settings record (settings.py); what
else it owes the interface, `check_monitor` (conformance.py) tells.
"""

from __future__ import annotations

import re
from functools import cache
from importlib.metadata import EntryPoint, entry_points

from ..base.errors import MonitorError
from .settings import Params

ENTRY_POINT_GROUP = "smarla.monitors"
# A name a plug-in's entry point can give its model (the packaging spec's recommended
# characters): a file's model of any other shape is forged or broken, not a missing package.
PLUG_IN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
# Registered models' names: the default fit's, and the paper's (the reproduction and the paper's
# level search are of it; listings put it first).
DEFAULT_MODEL = "hybrid"
PAPER_MODEL = "smarla"


@cache
def _entries() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=_key)}


def _key(entry: EntryPoint) -> tuple[str, str]:
    return (entry.name, entry.value)


def model_names() -> tuple[str, ...]:
    """The registered models: what a fit may be asked for, and the order of listings (--help,
    the comparison): the paper's model, the other models this package ships, then any
    plug-in's, each by name. Read from the entry points alone, loading no model (a command
    line's `--model` choices cost no import of scikit-learn)."""

    def listed(name: str) -> tuple[bool, bool, str]:
        return (name != PAPER_MODEL, not _shipped(_entries()[name]), name)

    return tuple(sorted(_entries(), key=listed))


def _shipped(entry: EntryPoint) -> bool:
    """Whether the entry point's model lives in this package (not a plug-in's)."""
    return entry.module.partition(".")[0] == __name__.partition(".")[0]


@cache
def _load(name: str):
    entry = _entries()[name]
    try:
        kind = entry.load()
    except Exception as exc:  # a broken plug-in says which, not a traceback of its import
        raise MonitorError(f"monitor model {name!r} ({entry.value}) does not load: {exc}") from exc
    record = getattr(kind, "Params", None)
    if not (isinstance(kind, type) and isinstance(record, type) and issubclass(record, Params)):
        raise MonitorError(
            f"monitor model {name!r} ({entry.value}) is not a monitor model: a Monitor "
            "subclass whose Params subclass smarla_logs.monitors.Params"
        )
    return kind


def registered(name: str):
    """The class of the registered model `name` (a MonitorError for a name none has)."""
    if name not in _entries():
        raise MonitorError(f"unknown monitor model {name!r} (known: {', '.join(model_names())})")
    return _load(name)


def model_class(model: str):
    """The class of monitors whose files say `model` in info.model (None for a name no
    registered model has): its registered name, else a name among a model's `file_models`."""
    if model in _entries():
        return _load(model)
    for name in model_names():
        kind = _load(name)
        if model in kind.file_models:
            return kind
    return None


def model_package(name: str) -> dict | None:
    """The installed package that provides the plug-in model `name` ({"name", "version"}, as
    a monitor file of it records them, so that a machine without it can say what to
    install); None for a model this package ships or a name none registers."""
    entry = _entries().get(name)
    if entry is None or _shipped(entry) or entry.dist is None:
        return None
    return {"name": entry.dist.metadata["Name"], "version": entry.dist.version}


def missing_model(path, header: dict) -> MonitorError:
    """The error of a monitor file whose model no installed package registers: the package
    to install where the file records it, else the entry point one must provide."""
    model = header["info"].get("model")
    if not isinstance(model, str) or not PLUG_IN_NAME.fullmatch(model):
        return MonitorError(
            f"{path}: malformed monitor file (unknown monitor model {model!r}: not a name a "
            f"{ENTRY_POINT_GROUP} entry point gives a model; installed models: "
            f"{', '.join(model_names())})"
        )
    package = header.get("model_package")
    if isinstance(package, dict) and isinstance(package.get("name"), str):
        version = package.get("version")
        wanted = package["name"] + (f"=={version}" if isinstance(version, str) else "")
        return MonitorError(
            f"{path}: model {model!r} is provided by the plug-in package {package['name']!r}, "
            f"which is not installed here (pip install {wanted})"
        )
    return MonitorError(
        f"{path}: model {model!r} is provided by a plug-in package that is not installed "
        f"(pip install the package providing the {ENTRY_POINT_GROUP} entry point {model!r}; "
        f"installed models: {', '.join(model_names())})"
    )


def models() -> dict:
    """Every registered model's class, by name."""
    return {name: _load(name) for name in model_names()}


def __getattr__(name: str):
    if name == "MODELS":  # read when asked for: entry points of packages installed meanwhile
        return model_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
