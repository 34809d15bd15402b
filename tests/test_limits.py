"""Resource limits: each oversized request is refused before anything is allocated, with one line
naming the limit and the estimate, exit 2, in under 2 s of CPU and under 1 GB of memory (measured on
the child with `resource`). Before: `--intervals 1000000` peaked at 17.5 GB, 99999999999999999999
hung, `export-c --substeps 100000` hung, a 10^9-step scenario died with a MemoryError traceback."""

import resource
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
GB = 1 << 30


def _scenario(tmp_path, duration_s):
    text = (ROOT / "problems" / "simulate" / "hover-step.toml").read_text()
    assert "duration_s = 1.0\n" in text
    p = tmp_path / "long.toml"
    p.write_text(text.replace("duration_s = 1.0\n", f"duration_s = {duration_s}\n"))  # step_s = 0.002 s
    return p


CASES = {
    "intervals-1e6": (["solve", "hop", "--intervals", "1000000"], r"--intervals 1000000: more than the limit of"),
    "intervals-1e20": (["solve", "hop", "--intervals", "99999999999999999999"], r"more than the limit of"),
    "substeps-1e5": (["export-c", "--model", "fpv250", "--target", "host", "--substeps", "100000"],
                     r"--substeps 100000: .* more than the limit of"),
    "scenario-1e9-steps": (["simulate", "SCENARIO"], r"expected at most \d+ steps .* of memory\)"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_an_oversized_request_is_refused_quickly_in_little_memory(case, tmp_path):
    import re
    args, pattern = CASES[case]
    out = tmp_path / "out"
    args = [str(_scenario(tmp_path, 2.0e6)) if a == "SCENARIO" else a for a in args] + ["--out", str(out)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    # a memory ceiling of 4 GB, so a regression fails instead of taking the machine (ulimit -v)
    r = subprocess.run(["bash", "-c", 'ulimit -v 4000000 && exec "$@"', "_", sys.executable, "-m", "quadopt",
                        *args], capture_output=True, text=True, timeout=120)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert r.returncode == 2, r.stderr[-2000:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and re.search(pattern, lines[0]), r.stderr
    assert "memory" in lines[0] or "instructions" in lines[0]  # the estimate is stated
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert cpu < 2.0, f"{cpu:.2f} s of CPU"
    assert after.ru_maxrss * 1024 < GB  # KiB on Linux; the largest child so far
    assert not out.exists()  # refused before any folder was made


def test_the_memory_limit_refuses_what_fits_the_count_limit(tmp_path, monkeypatch):
    """Below the fixed caps the memory estimate decides: with a 100 MB limit, 10 000 intervals (0.5 GB
    at 50 kB each) and 500 000 steps (1 GB at 2 kB each) are refused with both numbers."""
    monkeypatch.setenv("QUADOPT_MEMORY_LIMIT_MB", "100")
    r = subprocess.run([sys.executable, "-m", "quadopt", "solve", "hop", "--intervals", "10000"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "needs about 500 MB of memory; the limit here is 100 MB" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "quadopt", "simulate", str(_scenario(tmp_path, 1000.0))],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "500000 steps" in r.stderr and "1 GB of memory" in r.stderr, r.stderr
