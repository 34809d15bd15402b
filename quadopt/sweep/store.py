"""Sweep results on disk: one JSON file per task, written atomically as soon as the task finishes,
named by the task's key; gathered at the end into one table (Parquet if pyarrow is installed, CSV
otherwise). Nothing is pickled: a rerun reads JSON only.

    OUT/tasks/<key>.json     one row (see quadopt.sweep.task)
    OUT/results.parquet      every row of the sweep's current tasks (or results.csv)
    OUT/<main output>.png    the plot (quadopt.sweep.plot)
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..fileio import atomic_write

OK = ("solved", "tracked")  # a solve converged; a tracking task's closed loop stayed finite
FINISHED = (*OK, "failed", "error")  # a rerun skips these; "lost" (worker died) is run again


class ResultStore:
    """The per-task rows of one output folder."""

    def __init__(self, out_dir: str | Path):
        self.out = Path(out_dir)
        self.tasks_dir = self.out / "tasks"
        self.tasks_dir.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        """The JSON file of task `key`: `<out>/tasks/<key>.json`."""
        return self.tasks_dir / f"{key}.json"

    def write(self, row: dict) -> Path:
        """Write `row` atomically as the JSON file of its key (NaN becomes null)."""
        clean = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}
        return atomic_write(self.path(row["key"]), json.dumps(clean, indent=1).encode())

    def read(self, key: str) -> dict | None:
        """The stored row of `key`, or None (missing or unreadable: the task runs again)."""
        try:
            row = json.loads(self.path(key).read_text())
        except (OSError, ValueError):
            return None
        return row if isinstance(row, dict) and row.get("key") == key else None

    def finished(self, keys) -> dict:
        """{key: row} of the tasks among `keys` that already finished."""
        rows = {}
        for key in keys:
            row = self.read(key)
            if row is not None and row.get("status") in FINISHED:
                rows[key] = row
        return rows

    def table(self, rows: list[dict]):
        """A pandas DataFrame of `rows` (without solution vectors), in task order."""
        import pandas as pd
        return pd.DataFrame([{k: v for k, v in r.items() if k != "w"} for r in rows])

    def write_table(self, df) -> Path:
        """results.parquet (pyarrow) or results.csv, atomically."""
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            return atomic_write(self.out / "results.csv", df.to_csv(index=False).encode())
        return atomic_write(self.out / "results.parquet", lambda fh: df.to_parquet(fh, index=False))
