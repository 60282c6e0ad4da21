"""Decision table (Table 1, RQ3): the paper's fixed thresholds on each criterion, one row each.

First alarms are sticky decisions; each row is the monitors' decision_row (rule/decisions.py,
the one home of first alarms, the confusion counts and the alarm timing): for each episode the
first alarm step j; unsafe + alarm = TP with decision step j, remaining steps n-j-1 and
remaining share (n-j-1)/n; safe + alarm = FP; no alarm = FN or TN; alarms at j=0 (TP or FP)
counted apart: decided from the start state alone.
"""

from __future__ import annotations

import pandas as pd

from ..corpus import Corpus
from ..monitors import CRITERIA, RiskCurves, decision_row
from ..scoring import alarm_flags, first_alarm_steps

THRESHOLDS = (0.25, 0.5, 0.75)


def decision_table(
    curves: RiskCurves, corpus: Corpus, thresholds=THRESHOLDS, alarm_on_unseen: bool = False
) -> pd.DataFrame:
    rows = []
    for threshold in thresholds:
        for criterion in CRITERIA:
            flags = alarm_flags(curves, criterion, threshold, alarm_on_unseen)
            first = first_alarm_steps(corpus, flags)
            rows.append(
                {
                    "threshold": threshold,
                    "criterion": criterion,
                    **decision_row(first, corpus.lengths, corpus.unsafe),
                }
            )
    return pd.DataFrame(rows)
