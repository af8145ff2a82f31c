"""Figures and summaries; matplotlib only, written as PNG (no display needed)."""
