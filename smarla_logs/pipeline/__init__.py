"""The pipeline, one module per verb: fit (and the level search), replay, evaluate, compare,
analyse, calibrate, check, viz, reproduce, record, train, annotate, minari (import and export).
Each verb owns its checks (a refusal is made here, once, and the CLI maps it to its option) and
its outputs (staged by io/staged_outputs.py; replay's files have one writer, io/output_files.py).
A verb with internals is a package: replay/ (frames.py its tables, by_file.py one task per log,
overlay.py its MCAP overlay), reproduce/ (stages.py its cached stages). smarla_logs.api
re-exports the verbs.

This __init__ imports nothing: a replay task on a worker imports pipeline.replay.by_file alone.
"""
