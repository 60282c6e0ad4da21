"""The reports' colours, one scheme for the PNG figures and the HTML pages alike.

A page's own monitor (the one a report evaluates) is drawn in OWN, on every chart of its page;
its other criteria (the paper's fixed thresholds) as grey references (CRITERIA); the monitors
of a comparison each in their own colour (comparison.monitor_colours), the same on every chart
and page. OWN and the greys are kept out of the monitors' palette, so no two read alike.
"""

from __future__ import annotations

import colorsys

OWN = "#e07b14"  # the evaluated monitor: its rule's line, its statistic's curve
# Its other criteria, each a grey and a dash (plotly's dash name, matplotlib's linestyle).
CRITERIA = (("#4a5a6a", "dash", "--"), ("#7b8794", "dot", ":"), ("#2f3b45", "dashdot", "-."))
# The monitors side by side: matplotlib's tab10 without its orange (OWN) and grey (references).
MONITOR_PALETTE = (
    "#1f77b4",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#bcbd22",
    "#17becf",
)
BASELINE = "#262626"  # the comparison's own baseline, no model (q-threshold): near black


def criterion_style(k: int) -> tuple[str, str, str]:
    """The k-th other criterion's (colour, plotly dash, matplotlib linestyle)."""
    return CRITERIA[k % len(CRITERIA)]


def palette_colour(k: int) -> str:
    """The k-th monitor colour: the palette's, then hues a golden angle apart (as many as
    there are monitors, none repeated)."""
    if k < len(MONITOR_PALETTE):
        return MONITOR_PALETTE[k]
    hue = ((k - len(MONITOR_PALETTE)) * 137.508 + 20) % 360 / 360
    red, green, blue = colorsys.hls_to_rgb(hue, 0.42, 0.7)
    return "#" + "".join(f"{round(255 * c):02x}" for c in (red, green, blue))
