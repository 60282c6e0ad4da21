"""smarla-logs: offline SMARLA safety monitoring of Q-learning agents from MCAP episode logs."""

__version__ = "0.1.0"
