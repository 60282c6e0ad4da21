"""The pipeline, one module per verb: fit (and the level search), replay, evaluate, compare,
analyse, calibrate, check, viz, reproduce, record, train, annotate, minari (import and export).
Each verb owns its checks (a refusal is made here, once, and the CLI maps it to its option) and
its outputs (replay's files have one writer: outputs.py). smarla_logs.api re-exports them.

This __init__ imports nothing: a replay task on a worker imports pipeline.outputs alone.
"""
