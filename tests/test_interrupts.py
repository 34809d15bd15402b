"""Ctrl-C in every phase of `quadopt solve`: exit 130 promptly, a previous result in the output folder
byte-identical afterwards, and the last iterate (when there is one) in OUT/interrupted/.

Each run is a subprocess in its own process group, and SIGINT goes to the whole group, as a terminal's
Ctrl-C does (gcc children included). The phase is read off the progress lines on stderr."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quadopt.interrupt import INTERRUPTED_STATUS

EXIT_WITHIN_S = 5.0  # the issue asks for "a second or two"; the margin is for a loaded CI machine


def _quadopt(*args, env=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "quadopt", *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


def _interrupt_at(args, marker, delay_s=0.0, env=None, timeout=600):
    """Run `quadopt ARGS`, send SIGINT to its group `delay_s` after a stderr line containing `marker`.
    Returns (exit code, stderr, seconds from the signal to the exit)."""
    p = subprocess.Popen([sys.executable, "-m", "quadopt", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    lines, t_sig, t_end = [], None, time.monotonic() + timeout
    try:
        for line in p.stderr:
            lines.append(line)
            if marker in line:
                time.sleep(delay_s)
                t_sig = time.monotonic()
                os.killpg(p.pid, signal.SIGINT)
                break
            assert time.monotonic() < t_end, "no progress line in time"
        rest = p.stderr.read()
        p.wait(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert t_sig is not None, "".join(lines)[-2000:]
    return p.returncode, "".join(lines) + rest, time.monotonic() - t_sig


def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def previous(tmp_path_factory):
    """A complete earlier result (the hop) to interrupt other solves into, with --force."""
    out = tmp_path_factory.mktemp("previous") / "hop"
    r = _quadopt("solve", "hop", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


def _prepared(previous, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(previous, out)
    return out, _tree(out)


def _check_interrupted_iterate(out, problem):
    where = out / "interrupted"
    summary = json.loads((where / "summary.json").read_text())
    assert summary["problem"] == problem and summary["status"] == "failed"
    assert summary["return_status"] == INTERRUPTED_STATUS
    assert summary["output_dir"] == str(where)
    with np.load(where / "solution.npz") as z:
        N = summary["intervals"]
        assert z["X"].shape[0] == N + 1 and z["U"].shape[0] == N and np.all(np.isfinite(z["X"]))
    return summary


@pytest.mark.parametrize("solver,notice", [("ipopt", "stopping after the current iteration"),
                                           ("fatrop", "fatrop cannot stop mid-solve")])
def test_ctrl_c_while_solving_exits_130_keeps_previous_result_and_saves_the_iterate(
        solver, notice, previous, tmp_path):
    """Before: IPOPT reported `failed (NonIpopt_Exception_Thrown)`, exit 1, and overwrote the result;
    fatrop printed KeyboardInterrupt, ignored it and reported `solved`."""
    out, before = _prepared(previous, tmp_path)
    # the flip: its solves are long (255 IPOPT iterations), and test_ocp_* compile it anyway
    _quadopt("solve", "flip", "--solver", solver, "--out", str(tmp_path / "warm"))  # compile outside the timing
    rc, err, secs = _interrupt_at(["solve", "flip", "--solver", solver, "--out", str(out), "--force"],
                                  "solving flip", delay_s=0.2)
    assert rc == 130, err
    assert notice in err, err  # the signal arrived inside the solver call
    assert "Traceback" not in err
    assert secs < EXIT_WITHIN_S
    after = _tree(out)
    assert {k: v for k, v in after.items() if not k.startswith("interrupted/")} == before
    _check_interrupted_iterate(out, "flip")


def test_ctrl_c_while_plotting_discards_the_set_and_keeps_the_data_aside(previous, tmp_path):
    out, before = _prepared(previous, tmp_path)
    rc, err, secs = _interrupt_at(["solve", "climb", "--plot", "--out", str(out), "--force"], "plotting climb")
    assert rc == 130, err
    assert "Traceback" not in err and secs < EXIT_WITHIN_S
    after = _tree(out)
    assert {k: v for k, v in after.items() if not k.startswith("interrupted/")} == before
    summary = json.loads((out / "interrupted" / "summary.json").read_text())
    assert summary["problem"] == "climb" and summary["status"] == "solved"  # the solve had finished
    assert not any(k.endswith(".png") for k in after)


def test_ctrl_c_while_compiling_the_circuit_exits_130_and_writes_nothing(previous, tmp_path):
    """A cold cache: the circuit's step functions are being compiled (about 40 s) when Ctrl-C comes."""
    out, before = _prepared(previous, tmp_path)
    env = {**os.environ, "QUADOPT_CACHE_DIR": str(tmp_path / "cold-cache")}
    rc, err, secs = _interrupt_at(["solve", "circuit", "--out", str(out), "--force"], "compiling", env=env)
    assert rc == 130, err
    assert "Traceback" not in err and secs < EXIT_WITHIN_S
    assert _tree(out) == before  # no iterate yet: nothing written at all
    assert [p.name for p in out.parent.iterdir() if ".tmp-" in p.name] == []


def test_a_complete_rerun_replaces_the_set_and_drops_stale_files(previous, tmp_path):
    """A rerun without --plot leaves no PNG of the earlier run, nor an earlier interrupted/."""
    out, _ = _prepared(previous, tmp_path)
    (out / "path.png").write_bytes(b"stale plot")
    (out / "interrupted").mkdir()
    (out / "interrupted" / "summary.json").write_text("{}")
    r = _quadopt("solve", "hop", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == [".quadopt-result.json", "inputs.csv", "solution.npz",
                                                     "states.csv", "summary.json"]


def test_an_edited_copy_of_a_problem_does_not_overwrite_the_original_result(previous, tmp_path):
    """The default folder is named after the file; an explicit --out holding another file's result is
    refused (exit 2) unless --force."""
    out, before = _prepared(previous, tmp_path)
    copy = tmp_path / "hop.toml"
    shutil.copy(Path(__file__).parents[1] / "problems" / "hop.toml", copy)
    r = _quadopt("solve", str(copy), "--out", str(out))
    assert r.returncode == 2 and "--force" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert _tree(out) == before
