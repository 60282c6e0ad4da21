"""smarla-logs: offline SMARLA safety monitoring of Q-learning agents from MCAP episode logs."""

__version__ = "0.1.0"

_LAZY = {"Monitor": "monitors", "load_monitor": "monitors"}


def __getattr__(name: str):
    """`smarla_logs.Monitor` and `smarla_logs.load_monitor`, imported on first use (the package
    itself stays light: every command imports it for its version)."""
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
