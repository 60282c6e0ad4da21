"""The paper's data: its case studies, corpus sizes and headline numbers (its Table 1 and RQs),
which `smarla reproduce` runs and prints ours beside. The only module of the analyser that
names cases: everything else treats every case alike."""

from __future__ import annotations

CASES = ("cartpole", "mountaincar", "highway")
# (train episodes, test episodes) per scale; "paper" are the paper's corpus sizes.
SCALES = {
    "paper": {"cartpole": (2200, 1000), "mountaincar": (2200, 1000), "highway": (4000, 1000)},
    "small": {"cartpole": (400, 200), "mountaincar": (400, 200), "highway": (400, 200)},
    "tiny": {"cartpole": (120, 60), "mountaincar": (120, 60), "highway": (60, 30)},  # tests
}
# Seeds of the side-by-side comparison per scale (each seed draws the split and the models);
# the tests' tiny scale takes two, which exercises the summary over seeds at less cost.
COMPARISON_SEEDS = {"paper": (0, 1, 2, 3, 4), "small": (0, 1, 2, 3, 4), "tiny": (0, 1)}
# Evaluated variants per case: (name, features, one-step lag, train on); the paper evaluated
# frequency features on Highway only.
DEFAULT_VARIANTS = (
    ("default", "presence", False, "episodes"),
    ("lag", "presence", True, "episodes"),
)
VARIANTS = {
    "highway": DEFAULT_VARIANTS
    + (
        ("frequency", "frequency", False, "episodes"),
        ("frequency-prefixes", "frequency", False, "prefixes"),
    )
}

# case -> criterion -> (decision min, avg, max, remaining % avg, FP); TP/unsafe per case.
DECISIONS = {
    "cartpole": {
        "upper": (22, 41.36, 105, 71.35, 11),
        "probability": (30, 48.8, 126, 66.58, 2),
        "lower": (33, 56.94, 171, 61.34, 0),
    },
    "mountaincar": {
        "upper": (15, 20.96, 38, 77.16, 2),
        "probability": (20, 32.53, 63, 65.15, 1),
        "lower": (25, 44.39, 76, 52.81, 1),
    },
    "highway": {
        "upper": (2, 4.02, 15, 44.60, 46),
        "probability": (2, 4.16, 15, 42.81, 40),
        "lower": (2, 3.6, 10, 45.13, 38),
    },
    "highway-frequency": {"upper": (2, 6.15, 20, 43.79, 67)},
}
TP_OF_UNSAFE = {"cartpole": "99/99", "mountaincar": "132/132", "highway": "40/59"}
F1_MILESTONES = {
    "cartpole": "macro F1 > 95% from t=50, ~99% at t=102",
    "mountaincar": "macro F1 > 95% from t=23, ~99% at t=38",
    "highway": "plateau ~85% by t=12",
    "highway-frequency": "94% at t=25",
}
CORPORA = {
    "cartpole": "2200 train (215 unsafe), 1000 test (99 unsafe), mean length ~193",
    "mountaincar": "2200 train (279 unsafe), 1000 test (132 unsafe), mean length ~112",
    "highway": "4000 train (222 unsafe), 1000 test (59 unsafe), mean length ~29",
}
BUDGETS = {"cartpole": "70k steps", "mountaincar": "90k steps", "highway": "70k steps"}
