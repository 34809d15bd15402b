"""Matplotlib figures: `ocp` (optimal flights), `simulation` (simulated flights), `calibration`
(bench fits, seed Figs. 2.6-2.9), `animation` (GIF of a flight). Importing them never selects a
matplotlib backend: only the CLI does (Agg for files), so a notebook shows its figures inline."""
