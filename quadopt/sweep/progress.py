"""The sweep's progress line: done, failed and remaining tasks, rate, at most every `every_s`."""

from __future__ import annotations

import sys
import time


class Progress:
    """Counts rows as they arrive; `update(row)` prints a line when due, `close()` the last one."""

    def __init__(self, total: int, skipped: int = 0, stream=sys.stderr, every_s: float = 2.0, name: str = "sweep"):
        self.total, self.skipped, self.stream, self.every_s, self.name = total, skipped, stream, every_s, name
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        self.last = -every_s

    @property
    def remaining(self) -> int:
        """Tasks neither finished before this run nor done in it."""
        return self.total - self.skipped - self.done

    def rate_per_min(self) -> float:
        """Tasks done per minute of wall time since the start of this run."""
        dt = time.perf_counter() - self.t0
        return 60.0 * self.done / dt if dt > 0 else 0.0

    def line(self) -> str:
        """The progress line: "NAME: D/TOTAL done (F failed[, S already finished]), R remaining, X tasks/min"."""
        skipped = f", {self.skipped} already finished" if self.skipped else ""
        return (f"{self.name}: {self.done + self.skipped}/{self.total} done ({self.failed} failed{skipped}), "
                f"{self.remaining} remaining, {self.rate_per_min():.1f} tasks/min")

    def update(self, row: dict) -> None:
        """Count `row` (failed unless its status is solved or tracked); print the line when `every_s` has
        passed since the last one, or when nothing remains."""
        self.done += 1
        self.failed += row.get("status") not in ("solved", "tracked")
        now = time.perf_counter() - self.t0
        if self.stream is not None and (now - self.last >= self.every_s or self.remaining == 0):
            print(self.line(), file=self.stream, flush=True)
            self.last = now

    def say(self, text: str) -> None:
        """Print "NAME: text" to the stream (nothing when it is None)."""
        if self.stream is not None:
            print(f"{self.name}: {text}", file=self.stream, flush=True)
