"""Resource limits: estimate a job's size before allocating it, and refuse what will not fit.

`memory_limit_bytes()` is the memory a job may use: the smaller of the machine's available memory
(`MemAvailable` in /proc/meminfo) and what the process's address-space and data limits
(`ulimit -v`, `ulimit -d`) leave. `check_memory(what, estimate)` raises a one-line QuadoptError
(exit 2) stating the estimate and the limit when the estimate is larger. The estimates themselves
(bytes per shooting interval, per simulation step) live with the code that allocates, measured
there; `check_size` is the same for a fixed limit of another unit (e.g. generated instructions).
"""

from __future__ import annotations

import os
import resource

from .errors import QuadoptError


def _meminfo_bytes(key: str) -> int | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _vm_size_bytes() -> int:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def memory_limit_bytes() -> tuple[int, str]:
    """(bytes a job may still allocate, where that limit comes from): `$QUADOPT_MEMORY_LIMIT_MB` if
    set, else half the available memory (the estimates are rough and the machine is shared), and
    never more than the process's own limits leave."""
    limits = []
    env = os.environ.get("QUADOPT_MEMORY_LIMIT_MB", "").strip()
    if env:
        try:
            limits.append((int(float(env) * 1e6), "$QUADOPT_MEMORY_LIMIT_MB"))
        except ValueError:
            raise QuadoptError(f"$QUADOPT_MEMORY_LIMIT_MB: expected a number of MB, got '{env}'") from None
    else:
        avail = _meminfo_bytes("MemAvailable")
        if avail is not None:
            limits.append((avail // 2, "half the available memory; set $QUADOPT_MEMORY_LIMIT_MB to change"))
    used = _vm_size_bytes()
    for name, which in (("ulimit -v", resource.RLIMIT_AS), ("ulimit -d", resource.RLIMIT_DATA)):
        soft, _ = resource.getrlimit(which)
        if soft != resource.RLIM_INFINITY:
            limits.append((max(0, soft - used), f"what `{name}` leaves"))
    if not limits:
        return (1 << 62, "no limit known")
    return min(limits)


def fmt_bytes(n: float) -> str:
    """A number of bytes as text: 1536 -> '1.5 kB'; decimal units up to PB, then powers of ten of PB."""
    n = float(n)
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000:
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"


def check_memory(what: str, estimate_bytes: float) -> None:
    """QuadoptError `WHAT: needs about X of memory; the limit here is Y (...)` if `estimate_bytes` (bytes)
    is more than `memory_limit_bytes()` allows."""
    limit, source = memory_limit_bytes()
    if estimate_bytes > limit:
        raise QuadoptError(f"{what}: needs about {fmt_bytes(estimate_bytes)} of memory; the limit here is "
                           f"{fmt_bytes(limit)} ({source})")


def check_size(what: str, estimate: float, limit: float, unit: str, hint: str = "") -> None:
    """QuadoptError `WHAT: about X UNIT, more than the limit of Y UNIT` if estimate > limit."""
    if estimate > limit:
        raise QuadoptError(f"{what}: about {estimate:.3g} {unit}, more than the limit of {limit:.3g} {unit}"
                           + (f"; {hint}" if hint else ""))
