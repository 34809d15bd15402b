"""The sweep plot: the main output against the swept parameters (solved tasks only).

One parameter: output vs parameter. Two on a grid: one line per value of the second. Otherwise
(random samples, larger grids): one scatter panel per parameter."""

from __future__ import annotations

from pathlib import Path

from ..fileio import save_figure


def plot_sweep(df, parameters: tuple, output: str, path: str | Path, grid: bool = True, title: str = "") -> Path:
    """`output` against the sweep `parameters` (one line per value of the second parameter of a grid,
    else one panel per parameter), rows with a status in OK (solved, tracked) only, written atomically
    to `path`; the axes are the column names, which carry their units (final_time_s, energy_J,
    vehicle.mass_kg, ...)."""
    import matplotlib.pyplot as plt  # the backend is the caller's choice (`quadopt sweep` picks Agg)

    from .store import OK
    ok = df[df["status"].isin(OK)] if "status" in df else df
    if len(parameters) == 2 and grid:
        fig, ax = plt.subplots(figsize=(6, 4))
        a, b = parameters
        for value, part in ok.groupby(b):
            part = part.sort_values(a)
            ax.plot(part[a], part[output], "o-", label=f"{b} = {value:.4g}")
        ax.set_xlabel(a)
        ax.set_ylabel(output)
        ax.legend(fontsize=8)
        axes = [ax]
    else:
        fig, axes = plt.subplots(1, len(parameters), figsize=(4 * len(parameters), 3.6), squeeze=False)
        axes = list(axes[0])
        for ax, p in zip(axes, parameters):
            ax.plot(ok[p], ok[output], "o" if len(parameters) > 1 else "o-", ms=4)
            ax.set_xlabel(p)
            ax.set_ylabel(output)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title or output)
    fig.tight_layout()
    try:
        return save_figure(fig, path)
    finally:
        plt.close(fig)
