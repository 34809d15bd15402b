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

from quadopt.interrupt import INTERRUPTED_GUESS_STATUS, INTERRUPTED_STATUS

EXIT_WITHIN_S = 5.0  # the issue asks for "a second or two"; the margin is for a loaded CI machine


def _quadopt(*args, env=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "quadopt", *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


def _interrupt_at(args, marker, delay_s=0.0, env=None, timeout=600):
    """Run `quadopt ARGS`, send SIGINT to its group `delay_s` after a stderr line containing `marker`.
    Returns (exit code, stderr, seconds from the signal to the exit)."""
    # SIGINT at its default in the child, as in a terminal: a test run started in the background
    # (`pytest &` in a script) inherits SIGINT ignored, and Python keeps an ignored SIGINT ignored
    p = subprocess.Popen([sys.executable, "-m", "quadopt", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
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


def _check_interrupted_iterate(out, problem, status=INTERRUPTED_STATUS):
    where = out / "interrupted"
    summary = json.loads((where / "summary.json").read_text())
    assert summary["problem"] == problem and summary["status"] == "failed"
    assert summary["return_status"] == status
    assert summary["output_dir"] == str(where)
    with np.load(where / "solution.npz") as z:
        N = summary["intervals"]
        assert z["X"].shape[0] == N + 1 and z["U"].shape[0] == N and np.all(np.isfinite(z["X"]))
    return summary


def _start_guess_X(problem):
    """The nodes of the problem's initial guess (quadopt.ocp.guess), built without compiling."""
    from quadopt.ocp.solve import build_transcription
    from quadopt.ocp.spec import load_problem

    _, tr = build_transcription(load_problem(problem), compiled=False)
    return tr.layout.unpack(tr.w0)[0].T


@pytest.mark.parametrize("solver,notice", [("ipopt", "stopping after the current iteration"),
                                           ("fatrop", "stopping fatrop now")])
def test_ctrl_c_while_solving_exits_130_keeps_previous_result_and_saves_the_iterate(
        solver, notice, previous, tmp_path):
    """Before: IPOPT reported `failed (NonIpopt_Exception_Thrown)`, exit 1, and overwrote the result;
    fatrop printed KeyboardInterrupt, ignored it and reported `solved`. Fatrop (in its child process,
    quadopt.ocp.fatrop_run) exposes no iterate mid-solve: what is saved is the start guess, and says so."""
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
    if solver == "ipopt":
        _check_interrupted_iterate(out, "flip")
    else:
        _check_interrupted_iterate(out, "flip", INTERRUPTED_GUESS_STATUS)
        assert "start guess, not an iterate" in err
        with np.load(out / "interrupted" / "solution.npz") as z:
            assert np.array_equal(z["X"], _start_guess_X("flip"))


def test_ctrl_c_while_plotting_discards_the_set_and_keeps_the_data_aside(previous, tmp_path):
    out, before = _prepared(previous, tmp_path)
    rc, err, secs = _interrupt_at(["solve", "climb", "--plot", "--out", str(out), "--force"], "plotting climb")
    assert rc == 130, err
    assert "Traceback" not in err and secs < EXIT_WITHIN_S, (secs, err[-2000:])
    after = _tree(out)
    assert {k: v for k, v in after.items() if not k.startswith("interrupted/")} == before
    summary = json.loads((out / "interrupted" / "summary.json").read_text())
    assert summary["problem"] == "climb" and summary["status"] == "solved"  # the solve had finished
    assert not any(k.endswith(".png") for k in after)


# `quadopt solve circuit` interrupted in each phase, with both solvers, all in the default run: fatrop's
# per-problem library is now only glue linked against the shared per-interval libraries (seconds, not
# minutes, on a cold cache), so the four cases cost about half a minute together.
# fatrop's solve phase is caught after its first progress line (so there is one); IPOPT's circuit
# solve may end before its progress line starts (2 s), so it is caught 0.5 s into the solve.
CIRCUIT_PHASES = [
    pytest.param("ipopt", "compiling", "compiling", 0.0, id="ipopt-compiling"),
    pytest.param("fatrop", "compiling", "compiling", 0.0, id="fatrop-compiling"),
    pytest.param("ipopt", "solving", "solving circuit", 0.5, id="ipopt-solving"),
    pytest.param("fatrop", "solving", "  iter ", 0.0, id="fatrop-solving"),
]


@pytest.mark.parametrize("solver,phase,marker,delay_s", CIRCUIT_PHASES)
def test_ctrl_c_in_each_phase_of_the_circuit_exits_130_and_keeps_the_previous_result(
        solver, phase, marker, delay_s, previous, tmp_path):
    """Compiling (a cold cache: nothing to save, nothing written) and solving (IPOPT's last iterate,
    or fatrop's start guess, in interrupted/). A previous result in the folder stays byte-identical."""
    out, before = _prepared(previous, tmp_path)
    env = None
    if phase == "compiling":
        env = {**os.environ, "QUADOPT_CACHE_DIR": str(tmp_path / "cold-cache")}
    args = ["solve", "circuit", "--solver", solver, "--out", str(out), "--force"]
    rc, err, secs = _interrupt_at(args, marker, delay_s, env=env, timeout=3600)
    assert rc == 130, err
    assert "Traceback" not in err and secs < EXIT_WITHIN_S, (secs, err[-2000:])
    after = _tree(out)
    assert {k: v for k, v in after.items() if not k.startswith("interrupted/")} == before
    assert [p.name for p in out.parent.iterdir() if ".tmp-" in p.name] == []
    if phase == "compiling":
        assert after == before  # no iterate yet: nothing written at all
    else:
        status = INTERRUPTED_STATUS if solver == "ipopt" else INTERRUPTED_GUESS_STATUS
        summary = _check_interrupted_iterate(out, "circuit", status)
        assert summary["iterations"] > 0 and summary["solver"] == solver
        if solver == "fatrop":
            with np.load(out / "interrupted" / "solution.npz") as z:
                assert np.array_equal(z["X"], _start_guess_X("circuit"))


def test_ctrl_c_during_the_re_simulation_saves_the_unchecked_point(previous, tmp_path, capsys, monkeypatch):
    """Ctrl-C arriving in the acceptance check (the re-simulation after the solve; it lasts a fraction
    of a second, too short to aim a signal at, so the check raises KeyboardInterrupt as the signal
    would): exit 130, the solver's point saved in interrupted/ as not checked, the previous result kept."""
    from cli_inprocess import run_cli
    from quadopt.ocp import acceptance

    out, before = _prepared(previous, tmp_path)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(acceptance, "check", interrupted)
    r = run_cli(capsys, "solve", "hop", "--out", out, "--force")
    assert r.returncode == 130, r.stderr
    after = _tree(out)
    assert {k: v for k, v in after.items() if not k.startswith("interrupted/")} == before
    summary = _check_interrupted_iterate(out, "hop")
    assert summary["max_resimulation_error_m"] != summary["max_resimulation_error_m"]  # NaN: not checked
    monkeypatch.undo()
    with np.load(previous / "solution.npz") as done, np.load(out / "interrupted" / "solution.npz") as z:
        assert np.array_equal(z["X"], done["X"])  # the solver had finished: its optimum is what is kept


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
