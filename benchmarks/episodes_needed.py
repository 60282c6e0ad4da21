"""How many safe calibration episodes each guarantee needs, by budget and confidence.

The marginal rule needs ceil(1/A - 1) safe calibration episodes for a finite threshold; the
rule with confidence C needs the smallest n with (1 - A)^n <= 1 - C (calibration.py). With the
default 30% calibration share, a training corpus needs about n / 0.3 safe episodes. The last
column is the 90% quantile of the marginal rule's own false-alarm rate over calibration draws
at the confident rule's size (Beta(n + 1 - k, k)): how loose the marginal promise still is there.

    python benchmarks/episodes_needed.py
"""

from __future__ import annotations

import math

from smarla_logs.monitors.rule.calibration import episodes_needed, false_alarm_quantile

BUDGETS = (0.01, 0.05, 0.10)
CONFIDENCES = (0.9, 0.95, 0.99)
SHARE = 0.3  # the default calibration share (settings.DEFAULT_HOLDOUT)


def main() -> None:
    header = ["budget A", "marginal"] + [f"C = {c:g}" for c in CONFIDENCES]
    header += ["training safe episodes at C = 0.9", "marginal rule's 90% quantile at that size"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for rate in BUDGETS:
        needed = [episodes_needed(rate, c) for c in CONFIDENCES]
        at_90 = needed[0]
        tail = false_alarm_quantile(at_90, rate, None, 0.9)
        cells = [f"{rate:.0%}", str(episodes_needed(rate))] + [str(n) for n in needed]
        cells += [str(math.ceil(at_90 / SHARE)), f"{tail:.1%}"]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
