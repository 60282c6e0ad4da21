"""Measures the monitors it is given (it fits only through monitors' surface): the paper's
research questions (per-step curves, decision tables), the side-by-side comparison of monitors,
and the reports (Markdown and HTML). The level searches are monitors' (monitors.search_levels,
search_warning_levels)."""
