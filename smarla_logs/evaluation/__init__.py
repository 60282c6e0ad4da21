"""The paper's evaluation (SMARLA.md section 5): per-step curves, decision tables, level search."""
