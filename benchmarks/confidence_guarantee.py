"""The two false-alarm guarantees measured: the marginal rule's mean and the confident rule's
C-quantile of the test false-alarm rate over many calibration draws, and what the confident
rule costs in recall and lead.

Design (benchmarks/README.md): one monitor is fitted, as `smarla train` fits it, on a fixed
fit part of a large corpus; the rest (the pool, episodes its model never saw) is scored once.
Each draw then takes a fresh calibration set from the pool (n safe episodes and the unsafe ones
in the corpus's proportion), calibrates both rules on it and measures them on every other pool
episode. Both guarantees are statements about the draw of calibration episodes for a given
model (the model is fitted on other episodes, so it is fixed while calibration and test
episodes are exchangeable draws), which is exactly what redrawing only the calibration set
samples; refitting per draw would add the spread of models, which the guarantee does not speak
of. The measured rate carries the test set's own binomial noise too, so the C-quantile here is
conservative.

    smarla record cartpole --episodes 2500 --seed 7000000 --no-scene --jobs 2 --out cp2500
    python benchmarks/confidence_guarantee.py cp2500 --draws 200
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from smarla_logs import api
from smarla_logs.corpus import load_corpus
from smarla_logs.monitors.rule.calibration import (
    conformal_threshold,
    episode_maxima,
    first_flagged,
    share_left,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs")
    parser.add_argument("--fit-episodes", type=int, default=600)
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--rate", type=float, default=0.05)
    parser.add_argument("--confidence", type=float, default=0.9)
    parser.add_argument("--safe", type=int, nargs="+", default=[50, 150, 300])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    corpus = load_corpus([args.logs])
    share = 1 - args.fit_episodes / corpus.n_episodes
    fit_ids, pool_ids = corpus.split(share, args.seed)
    started = time.perf_counter()
    monitor = api.fit(corpus.subset(fit_ids), settings=api.FitSettings(seed=args.seed)).monitor
    fitted = time.perf_counter() - started
    pool = corpus.subset(pool_ids)
    statistic = monitor.rule.statistic
    values = monitor.risk_curves(pool).value(statistic)
    maxima = episode_maxima(values, pool.offsets)
    safe_ids, unsafe_ids = np.flatnonzero(~pool.unsafe), np.flatnonzero(pool.unsafe)
    print(
        f"{corpus.n_episodes} episodes ({int(corpus.unsafe.sum())} unsafe); one monitor "
        f"({monitor.design}, rule on {statistic}) fitted on {len(fit_ids)} in {fitted:.0f} s; "
        f"pool of {pool.n_episodes} ({len(safe_ids)} safe, {len(unsafe_ids)} unsafe); "
        f"{args.draws} calibration draws each; budget {args.rate:.0%}, C = {args.confidence:g}"
    )
    rng = np.random.default_rng(args.seed)
    unsafe_share = corpus.unsafe.mean()
    rows = []
    for n_safe in args.safe:
        n_unsafe = max(1, round(n_safe * unsafe_share / (1 - unsafe_share)))
        measured = {"marginal": [], f"C = {args.confidence:g}": []}
        for _ in range(args.draws):
            calibration_safe = rng.choice(safe_ids, n_safe, replace=False)
            calibration_unsafe = rng.choice(unsafe_ids, n_unsafe, replace=False)
            test_safe = np.setdiff1d(safe_ids, calibration_safe)
            test_unsafe = np.setdiff1d(unsafe_ids, calibration_unsafe)
            for name, confidence in zip(measured, (None, args.confidence), strict=True):
                tau = conformal_threshold(maxima[calibration_safe], args.rate, confidence)
                first = first_flagged(values > tau, pool.offsets)
                left = share_left(values, pool.offsets, tau)
                caught = first[test_unsafe] >= 0
                measured[name].append(
                    (
                        float((maxima[test_safe] > tau).mean()),
                        float(caught.mean()),
                        float(left[test_unsafe].mean()),  # 0 for a missed episode
                        float(first[test_unsafe][caught].mean()) if caught.any() else np.nan,
                    )
                )
        for name, draws in measured.items():
            table = np.array(draws)
            rates = table[:, 0]
            rows.append(
                (
                    n_safe,
                    n_unsafe,
                    len(safe_ids) - n_safe,
                    name,
                    rates.mean(),
                    np.quantile(rates, args.confidence),
                    (rates > args.rate).mean(),
                    table[:, 1].mean(),
                    table[:, 2].mean(),
                    np.nanmean(table[:, 3]),
                )
            )
    print(
        "| safe (unsafe) calibration episodes | test safe | rule | false alarms, mean | "
        f"{args.confidence:g}-quantile over draws | draws above {args.rate:.0%} | recall | "
        "episode left % (0 if missed) | alarm step of the caught |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for n_safe, n_unsafe, test_safe, name, mean, quantile, above, recall, left, step in rows:
        print(
            f"| {n_safe} ({n_unsafe}) | {test_safe} | {name} | {mean:.2%} | {quantile:.2%} | "
            f"{above:.0%} | {recall:.3f} | {left:.1f} | {step:.1f} |"
        )
    for n_safe, _, _, name, mean, quantile, *_ in rows:
        if name == "marginal":
            verdict = "meets" if mean <= args.rate else "MISSES"
            print(f"n={n_safe}: marginal mean {mean:.2%} {verdict} the budget")
        else:
            verdict = "meets" if quantile <= args.rate else "MISSES"
            print(f"n={n_safe}: {name} quantile {quantile:.2%} {verdict} the budget")


if __name__ == "__main__":
    main()
