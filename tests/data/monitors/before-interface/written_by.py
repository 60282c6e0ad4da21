"""How this folder's monitor files and expected.json were written: by the code before the
interface became any model's (issue-47-house), from a checkout's root:

    git archive issue-47-house | tar -x -C /tmp/old47
    PYTHONPATH=/tmp/old47 python tests/data/monitors/before-interface/written_by.py \
        tests/data/monitors/before-interface

tests/test_old_monitor_files.py loads them with today's code and replays them."""

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

import smarla_logs
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors import BoostedMonitor, SafetyMonitor
from smarla_logs.scoring import replay

out = Path(sys.argv[1])
print("written by", smarla_logs.__file__)
train = load_corpus(["sample_logs/cartpole/train"], use_cache=False).subset(range(200))
test = load_corpus(["sample_logs/cartpole/test"], use_cache=False).subset(range(60))
highway = load_corpus(["sample_logs/highway/train"], use_cache=False)
highway_test = load_corpus(["sample_logs/highway/test"], use_cache=False).subset(range(60))
tests = {"hybrid-combined": highway_test}
made = {
    "hybrid-combined": lambda: BoostedMonitor.fit(highway, seed=0),
    "smarla": lambda: SafetyMonitor.fit(train, d=1.0, trees=4, seed=1),
    "smarla-paper": lambda: SafetyMonitor.fit(train, d=1.0, trees=4, seed=1, false_alarm_rate=None),
    "hybrid": lambda: BoostedMonitor.fit(train, seed=1),
    "hybrid-states": lambda: BoostedMonitor.fit(train, d=1.0, choose=False, seed=1),
    "step": lambda: BoostedMonitor.fit(train, feature_set="step", seed=1),
}
expected = {}
for name, make in made.items():
    monitor = make()
    monitor.save(out / f"{name}.npz")
    risk, decisions = replay(monitor, tests.get(name, test))
    columns = [c for c in decisions.columns if c.startswith("alarm")]
    expected[name] = {
        "design": monitor.design,
        "test": "highway" if name in tests else "cartpole",
        "first_alarms": {
            c: [None if pd.isna(v) else int(v) for v in decisions[c]] for c in columns
        },
        "p_sha256": hashlib.sha256(
            np.ascontiguousarray(risk["p"].to_numpy()).tobytes()
        ).hexdigest(),
        "risk_columns": list(risk.columns),
    }
(out / "expected.json").write_text(json.dumps(expected, indent=1, sort_keys=True) + "\n")
