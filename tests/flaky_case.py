"""Cart-Pole whose recording process dies once, mid-shard (tests of task retries).

The first process to reach step 5 of its second episode, while the marker file named by
SMARLA_TEST_DIE_ONCE does not exist yet, creates the marker and exits at once, as a killed
worker would: no exception, no cleanup, a half-written log.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

from recorders.cases.cartpole import CASE as CARTPOLE

_episodes_started = 0


def _classify(env, obs, terminated, truncated, info, t):
    global _episodes_started
    if t == 0:
        _episodes_started += 1
    marker = os.environ.get("SMARLA_TEST_DIE_ONCE")
    if marker and _episodes_started == 2 and t == 5 and not Path(marker).exists():
        Path(marker).touch()
        os._exit(1)
    return CARTPOLE.classify(env, obs, terminated, truncated, info, t)


CASE = replace(CARTPOLE, name="flaky-cartpole", classify=_classify)
