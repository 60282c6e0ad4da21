"""The paper's evaluation (its research questions): per-step curves, decision tables, level
searches."""
