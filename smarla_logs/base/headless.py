"""matplotlib's pyplot, headless (the Agg backend, set before pyplot loads): the one way the
report's figures and viz's PNGs draw, imported only when one is drawn."""

from __future__ import annotations

import os


def pyplot():
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
