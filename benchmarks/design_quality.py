"""What the default fit chooses and how it warns on logs it never saw (issue 50): for each pair
of corpora and seed, the default `api.fit` on TRAIN (the hybrid's design choice and, where it
reads abstract states, its level search), replayed on TEST: the design, the level, the trees,
the test recall and false-alarm rate of its rule and the mean share of a caught unsafe
episode left after the alarm's step, and the fit's CPU seconds. Two checkouts' lines compare a
change's judgement (`diff` them, the CPU column aside).

python benchmarks/design_quality.py TRAIN:TEST [TRAIN:TEST ...] --seeds 0 1 2 3

e.g. sample_logs/mountaincar/train:sample_logs/mountaincar/test, or corpora the tests do not
ship (`smarla record mountaincar --episodes 800 --seed 12345 --no-scene --out mc800` against
`--episodes 1000 --seed 5000000 --out mc_test`).
"""

from __future__ import annotations

import argparse
import time

from smarla_logs.corpus import load_corpus
from smarla_logs.monitors import fit_policy
from smarla_logs.monitors.boosted.settings import HybridParams
from smarla_logs.scoring import first_alarm_steps, rule_flags


def quality_line(name: str, train, test, seed: int) -> str:
    started = time.process_time()
    monitor = fit_policy.fit(train, HybridParams(seed=seed))[0]
    cpu = time.process_time() - started
    first = first_alarm_steps(test, rule_flags(monitor.risk_curves(test), monitor.rule))
    unsafe, caught = test.unsafe, first >= 0
    hit = unsafe & caught
    left = 100 * (test.lengths[hit] - first[hit] - 1) / test.lengths[hit]  # as share_left
    return (
        f"{name} seed {seed}: {monitor.design}; d={monitor.info.d:.4g}, "
        f"{monitor.trees.n_trees} trees; test recall {caught[unsafe].mean():.3f}, "
        f"false alarms {caught[~unsafe].mean():.3f}, "
        f"episode left {left.mean() if len(left) else 0.0:.1f}%; fit {cpu:.1f} s CPU"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("pairs", nargs="+", help="TRAIN:TEST log folders")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3])
    args = parser.parse_args()
    for pair in args.pairs:
        train_path, _, test_path = pair.partition(":")
        if not test_path:
            parser.error(f"{pair}: a pair is TRAIN:TEST")
        train, test = load_corpus([train_path]), load_corpus([test_path])
        for seed in args.seeds:
            print(quality_line(train_path, train, test, seed), flush=True)


if __name__ == "__main__":
    main()
