"""False alarms of the hybrid's two step models over calibration splits, on many test episodes.

The sampled, weighted step model and the model with scikit-learn's defaults on every step
(hybrid.py's designs) are each fitted on the fit part of the split of seed s, calibrated to a
5% budget on its calibration part, and measured on a large test corpus; per model the mean
false-alarm rate, its range over seeds, the recall and the share of an episode left.

    smarla record cartpole --episodes 2000 --seed 3000000 --jobs 2 --no-scene --out test2000
    python benchmarks/false_alarm_spread.py sample_logs/cartpole/train test2000 --seeds 10
"""

from __future__ import annotations

import argparse

import numpy as np

from smarla_logs.corpus import load_corpus
from smarla_logs.monitors.boosted.design import STATISTIC, Design
from smarla_logs.monitors.boosted.model import BoostedMonitor
from smarla_logs.monitors.boosted.step_features import STEP
from smarla_logs.monitors.rule.calibration import calibrate, first_flagged, share_left

MODELS = {
    "step model, sampled rows": Design(STEP, STATISTIC),
    "step model, every step (sklearn's defaults)": Design(STEP, STATISTIC, every_step=True),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("train")
    parser.add_argument("test")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--rate", type=float, default=0.05)
    args = parser.parse_args()
    train, test = load_corpus([args.train]), load_corpus([args.test])
    safe = int((~test.unsafe).sum())
    print(f"{train.n_episodes} training episodes; {test.n_episodes} test ({safe} safe)")
    results: dict[str, list[tuple[float, float, float]]] = {name: [] for name in MODELS}
    for seed in range(args.seeds):
        fit_ids, calibration_ids = train.split(0.3, seed)
        fit, calibration = train.subset(fit_ids), train.subset(calibration_ids)
        for name, design in MODELS.items():
            monitor = BoostedMonitor._fit_model(fit, None, design, seed)[0]
            p = monitor.scores(calibration).p  # the model alone: no file record, no checks
            rule = calibrate(
                p, calibration.offsets, calibration.unsafe, args.rate, statistic=STATISTIC
            )
            p = monitor.scores(test).p
            first = first_flagged(p > rule.threshold, test.offsets)
            caught = test.unsafe & (first >= 0)
            left = share_left(p, test.offsets, rule.threshold)[caught]
            false_alarms = (first[~test.unsafe] >= 0).mean()
            recall = caught.sum() / test.unsafe.sum()
            results[name].append((false_alarms, recall, left.mean() if len(left) else 0.0))
    print("| model | false alarms, mean [min-max] over seeds | recall | episode left |")
    print("|---|---|---|---|")
    for name, rows in results.items():
        values = np.array(rows)
        rates = values[:, 0] * 100
        print(
            f"| {name} | {rates.mean():.1f}% [{rates.min():.1f}-{rates.max():.1f}] | "
            f"{values[:, 1].mean():.3f} | {values[:, 2].mean():.1f}% |"
        )


if __name__ == "__main__":
    main()
