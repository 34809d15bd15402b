"""A stand-in for the cross compiler and QEMU, for testing what the cost measurements
(quadopt.export_cost.measure, quadopt.export_lqr.lqr_cost) prepare and how they read the counts,
in milliseconds and without the toolchain (the real emulator runs in the embedded tests).

`install(monkeypatch, count_of)` replaces fwm.toolchain (every tool found), fwm.build_harness (it
writes the real cases.c of the suites, records its arguments and returns the ELF path it would
build) and fwm.run_harness (each suite's case k gets the reference outputs, the status the wrapper's
saturation guard gives them and count_of(label, k) instructions). It returns the record."""

from pathlib import Path

import numpy as np

from quadopt.codegen import firmware as fwm
from quadopt.codegen.embedded import STATUS

TOOLS = (fwm.ARM_GCC, fwm.ARM_NM, fwm.ARM_SIZE, fwm.QEMU)


def status_of(sym, outputs) -> np.ndarray:
    """Per case: SATURATED where an element of the guard's saturation output is at a limit, else OK."""
    rcs = np.full(len(outputs), STATUS["OK"][0])
    if sym.guard.saturation is not None:
        name, lo, hi = sym.guard.saturation
        off = 0
        for d in sym.outputs:
            if d.name == name:
                block = outputs[:, off:off + d.size]
                rcs[((block <= lo) | (block >= hi)).any(axis=1)] = STATUS["SATURATED"][0]
            off += d.size
    return rcs


def install(monkeypatch, count_of, tools=None) -> dict:
    record = {"builds": [], "runs": []}

    def build_harness(package, suites, build_dir, *, platform="qemu", rtol=1e-5, atol=1e-6, **kw):
        if platform not in ("qemu", "host"):
            raise ValueError(f"unknown platform {platform!r}; valid: qemu, host")
        b = Path(build_dir)
        b.mkdir(parents=True, exist_ok=True)
        (b / "cases.c").write_text(fwm._cases_source(package, suites, rtol, atol))
        exe = b / ("fw.elf" if platform == "qemu" else "harness")
        record["builds"].append({"package": package, "suites": suites, "build_dir": b, "platform": platform,
                                 "rtol": rtol, "atol": atol, "exe": exe, **kw})
        return exe

    def run_harness(exe, *, platform="qemu", timeout=60, extra_qemu=(), count=False):
        if count and platform != "qemu":
            raise ValueError("instruction counts need platform='qemu'")
        build = next(b for b in record["builds"] if b["exe"] == exe)
        record["runs"].append({"exe": exe, "platform": platform, "timeout": timeout, "count": count})
        res = fwm.HarnessResult(exit_code=0, failures=0, errors=0)
        for st in build["suites"]:
            out = np.asarray(st["expected"], float)
            n = len(out)
            ins = np.array([count_of(st["label"], k) for k in range(n)], np.int64) if count else None
            res.suites[st["label"]] = fwm.SuiteResult(st["label"], out, status_of(st["symbol"], out), 0, 4, ins)
        return res

    found = dict.fromkeys(TOOLS, "/usr/bin/true") if tools is None else tools
    monkeypatch.setattr(fwm, "toolchain", lambda: dict(found))
    monkeypatch.setattr(fwm, "build_harness", build_harness)
    monkeypatch.setattr(fwm, "run_harness", run_harness)
    return record
