"""Rerun recordings of what the monitor saw: a shared risk/decision timeline + a scene per case."""
