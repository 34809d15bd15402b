"""Matplotlib figures (Agg backend unless a window is asked for)."""
