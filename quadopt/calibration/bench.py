"""Rotor bench data: one CSV table of pwm, rpm, thrust and torque, as from a force-torque sensor.

The header names the columns, units in the name (any order; a subset is fine if it allows a fit):

    pwm_us       ESC pulse width (us)
    rpm          rotor speed (rev/min); 0 while the rotor stands in the ESC's dead band
    thrust_N     static thrust along the rotor axis (N), positive pushing the vehicle up
    torque_N_m   reaction torque about the rotor axis (N·m), magnitude

Lines starting with `#` are comments (provenance: who measured what, or that the data is
synthetic). Other columns (current_A, voltage_V, ...) are ignored with a note.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import QuadoptError
from ..fileio import atomic_write

COLUMNS = {"pwm_us": "us", "rpm": "rpm", "thrust_N": "N", "torque_N_m": "N*m"}


class CalibrationError(QuadoptError):
    """Bench data that cannot be read or fitted; the message names the file and the column."""


@dataclass(frozen=True)
class BenchData:
    """Bench measurements, one row per reading: pwm_us (us), rpm (rev/min), thrust_N (N), torque_N_m
    (N·m), as in COLUMNS; a column the file lacks is None."""

    path: str
    pwm_us: np.ndarray | None
    rpm: np.ndarray | None
    thrust_N: np.ndarray | None
    torque_N_m: np.ndarray | None
    comments: tuple[str, ...] = ()
    ignored_columns: tuple[str, ...] = ()

    def column(self, name: str) -> np.ndarray | None:
        """The column `name` (a key of COLUMNS, in its unit: us, rpm, N or N·m), or None when the file has
        none."""
        return getattr(self, name)

    @property
    def n_rows(self) -> int:
        """Number of readings (rows) in the table."""
        return next(len(v) for v in (self.pwm_us, self.rpm, self.thrust_N, self.torque_N_m) if v is not None)


def read_bench_csv(path: str | os.PathLike) -> BenchData:
    """Read a bench CSV (columns pwm_us, rpm, thrust_N, torque_N_m; see the module docstring);
    CalibrationError naming the file, column and row for a missing file, an empty table, or a cell
    that is not a finite number."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read the bench data ({e.strerror or e})") from None
    comments = tuple(line.lstrip("#").strip() for line in text.splitlines() if line.startswith("#"))
    rows = list(csv.reader(line for line in text.splitlines() if line.strip() and not line.startswith("#")))
    if not rows:
        raise CalibrationError(f"{path}: expected a header line naming the columns {', '.join(COLUMNS)}")
    header = [h.strip() for h in rows[0]]
    known = [h for h in header if h in COLUMNS]
    if not known:
        raise CalibrationError(f"{path}: header: expected columns named {', '.join(COLUMNS)}, got {', '.join(header)}")
    values: dict[str, list[float]] = {h: [] for h in known}
    for line_no, row in enumerate(rows[1:], 2):
        if len(row) != len(header):
            raise CalibrationError(f"{path}: data row {line_no - 1}: expected {len(header)} cells, got {len(row)}")
        for h, cell in zip(header, row):
            if h not in values:
                continue
            try:
                v = float(cell)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise CalibrationError(f"{path}: column '{h}', data row {line_no - 1}: expected a finite number, "
                                       f"got '{cell.strip()}'")
            values[h].append(v)
    if len(rows) < 2:
        raise CalibrationError(f"{path}: expected data rows under the header, got none")
    arrays = {h: (np.array(values[h]) if h in values else None) for h in COLUMNS}
    return BenchData(str(path), comments=comments,
                     ignored_columns=tuple(h for h in header if h not in COLUMNS), **arrays)


def bench_csv_bytes(data: dict[str, np.ndarray], comments: list[str] = ()) -> bytes:
    """The CSV text of `data` (column name -> values, names from COLUMNS: pwm_us, rpm, thrust_N,
    torque_N_m) under `#` comment lines."""
    out = io.StringIO()
    for line in comments:
        out.write(f"# {line}\n" if line else "#\n")
    names = [n for n in COLUMNS if n in data]
    out.write(",".join(names) + "\n")
    for row in zip(*(data[n] for n in names)):
        out.write(",".join(f"{v:.6g}" for v in row) + "\n")
    return out.getvalue().encode()


def write_bench_csv(path: str | os.PathLike, data: dict[str, np.ndarray], comments: list[str] = ()) -> Path:
    """Write a bench CSV of pwm_us, rpm, thrust_N, torque_N_m columns atomically (see `bench_csv_bytes`)."""
    return atomic_write(path, bench_csv_bytes(data, comments))
