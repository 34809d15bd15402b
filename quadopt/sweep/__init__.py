"""Design sweeps and Monte-Carlo studies on Dask (`pip install 'quadopt[sweep]'`).

    from quadopt.sweep import load_sweep, run
    df = run("problems/sweeps/hop-mass-tw.toml")              # a local cluster on 127.0.0.1
    df = run(sweep, client=my_dask_client, out="results/x")   # the user's own cluster

Modules: spec (sweep files -> tasks), overlay (parameters applied to vehicle / problem data),
task (one solve on a worker), store (per-task JSON rows, the table), runner (Dask), progress, plot.
"""

from .spec import Sweep, SweepError, load_sweep, parse_sweep

EXTRA_HINT = "quadopt sweep needs Dask, pandas and pyarrow: pip install 'quadopt[sweep]'"


def run(sweep, client=None, **kwargs):
    """Run a sweep (a Sweep or a sweep file) and return its table; see quadopt.sweep.runner.run."""
    from .runner import run as _run
    return _run(sweep, client, **kwargs)


__all__ = ["EXTRA_HINT", "Sweep", "SweepError", "load_sweep", "parse_sweep", "run"]
