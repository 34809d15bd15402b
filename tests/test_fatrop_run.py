"""quadopt.ocp.fatrop_run: a fatrop solve in a forked child gives the in-process result bit for bit,
its printed iteration table is read for the progress line, and the child is killed on Ctrl-C."""

import io
import os
import signal
import threading
import time

import numpy as np
import pytest

from quadopt.ocp import fatrop_run
from quadopt.ocp.solve import build_problem

# Two rows of fatrop 1.1.8's iteration table (print level 5) as it printed them for the hop
ROWS = ["iter    objective   inf_pr   inf_du lg(mu)    ||d||   lg(rg)   alpha_du   alpha_pr ls",
        "   0  2.00000000e+00 5.00e+00 3.75e-03   -1.0 0.00e+00      -  0.00e+00   0.00e+00x  1",
        "  12  1.36967568e+00 2.49e-01 1.13e-03   -3.8 2.92e+00   -5.0  1.00e+00   1.00e+00h  1"]


def test_progress_reads_the_iteration_rows_and_prints_only_after_the_delay():
    quiet = fatrop_run.Progress(stream=io.StringIO(), after_s=float("inf"))
    for r in ROWS:
        quiet.line(r)
    assert quiet.iterations == 12 and quiet.stream.getvalue() == ""
    # the rows' numbers are the history (as IPOPT's: obj, inf_pr, inf_du, mu = 10^lg(mu))
    assert quiet.history["obj"] == [2.0, 1.36967568] and quiet.history["inf_pr"] == [5.0, 0.249]
    assert quiet.history["inf_du"] == [3.75e-03, 1.13e-03]
    assert quiet.history["mu"] == pytest.approx([0.1, 10 ** -3.8], rel=1e-12)
    loud = fatrop_run.Progress(stream=io.StringIO(), after_s=0.0, every_s=0.0)
    for r in ROWS + ["total                                   0.495519", "eval hessian  0.106460"]:
        loud.line(r)
    lines = loud.stream.getvalue().splitlines()
    assert len(lines) == 2  # the header and the timing table are not iterations
    assert lines[1].split()[:6] == ["iter", "12", "objective", "1.369676e+00", "infeasibility", "2.49e-01"]


@pytest.fixture(scope="module")
def hop_fatrop():
    prob = build_problem("hop", solver="fatrop")
    st = prob.backend.stage
    args = dict(x0=st.from_transcription(prob.tr.w0), lbx=st.lbw, ubx=st.ubw, lbg=st.lbg, ubg=st.ubg)
    return prob, args


def test_the_solve_in_a_child_equals_the_solve_in_process_bit_for_bit(hop_fatrop):
    prob, args = hop_fatrop
    inproc = fatrop_run.run(prob.backend.solver, args, child=False)
    child = fatrop_run.run(prob.backend.solver, args, child=True)
    assert child.in_child and not inproc.in_child and not child.interrupted
    assert np.array_equal(child.x, inproc.x) and child.f == inproc.f
    assert child.stats["iter_count"] == inproc.stats["iter_count"] > 10
    # the progress reader saw every iteration fatrop counted (the table starts at iteration 0)
    assert child.iterations == inproc.iterations == child.stats["iter_count"]
    assert child.stats["success"] and child.stats["return_status"] == inproc.stats["return_status"]


def test_the_problem_solves_to_the_same_point_through_the_child(hop_fatrop):
    """Problem.solve (through the worker when `can_fork()`: no other thread in this process) gives
    the point of the in-process call."""
    prob, args = hop_fatrop
    sol = prob.solve()
    inproc = fatrop_run.run(prob.backend.solver, args, child=False)
    assert np.array_equal(prob.tr.layout.unpack(prob.backend.stage.to_transcription(inproc.x))[0].T, sol.X)
    assert sol.success


def test_ctrl_c_kills_the_child_at_once_and_returns_no_iterate(hop_fatrop):
    """A SIGINT to this process while the child solves: the wait ends within a poll, the child is
    reaped, and there is no iterate (fatrop exposes none). The hop with an unreachable tolerance runs
    to its 3000 iterations (seconds), so the signal surely comes mid-solve."""
    _, args = hop_fatrop
    endless = build_problem("hop", solver="fatrop", fatrop_options={"tol": 1e-300, "constr_viol_tol": 1e-300})
    sent = {}

    def interrupt_soon():
        time.sleep(0.5)
        sent["t"] = time.perf_counter()
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt_soon, daemon=True).start()
    t0 = time.perf_counter()
    out = fatrop_run.run(endless.backend.solver, args, child=True)
    took = time.perf_counter() - sent["t"]
    assert out.interrupted and out.x is None and out.f is None and out.pid is not None
    assert took < 1.0, took
    assert time.perf_counter() - t0 < 5.0
    with pytest.raises(ProcessLookupError):
        os.kill(out.pid, 0)  # the worker is gone (killed and reaped)
    assert fatrop_run._WORKER is None


def test_a_worker_serves_the_next_solves_of_its_solver_and_only_the_last_one_is_kept(hop_fatrop):
    prob, args = hop_fatrop
    first = fatrop_run.run(prob.backend.solver, args, child=True)
    second = fatrop_run.run(prob.backend.solver, args, child=True)
    assert first.pid == second.pid and np.array_equal(first.x, second.x)
    climb = build_problem("climb", solver="fatrop")
    st = climb.backend.stage
    other = fatrop_run.run(climb.backend.solver, dict(x0=st.from_transcription(climb.tr.w0), lbx=st.lbw,
                                                      ubx=st.ubw, lbg=st.lbg, ubg=st.ubg), child=True)
    assert other.pid != first.pid and other.stats["success"]
    with pytest.raises(ProcessLookupError):
        os.kill(first.pid, 0)  # the hop's worker was ended when the climb's started
    fatrop_run.close()
    with pytest.raises(ProcessLookupError):
        os.kill(other.pid, 0)


def _silent_forever(**args):
    print("   0  1.0000000e+00 1.00e+00 1.00e+00  -1.0 0.00e+00    -  0.00e+00 0.00e+00   0", flush=True)
    time.sleep(60)  # a solver that stops printing and never returns: fatrop's hang


def test_a_worker_silent_past_the_stall_limit_is_ended_and_reported_stalled(monkeypatch):
    monkeypatch.setattr(fatrop_run, "STALL_S", 0.5)
    t0 = time.monotonic()
    out = fatrop_run.run(_silent_forever, {}, child=True)
    waited = time.monotonic() - t0
    assert out.stalled and out.x is None and not out.interrupted
    assert 0.5 <= waited < 5, waited  # ended soon after the limit, not after the solver's minute
    with pytest.raises(ProcessLookupError):
        os.kill(out.pid, 0)  # the worker process is gone
    assert fatrop_run._WORKER is None


class _Clock:
    """A settable clock (s) for StallWatch: wall and CPU advance only when told."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_the_stall_limit_is_the_first_row_allowance_then_a_multiple_of_the_longest_iteration(monkeypatch):
    monkeypatch.setattr(fatrop_run, "STALL_FLOOR_S", 0.5)
    monkeypatch.setattr(fatrop_run, "STALL_FACTOR", 50.0)
    monkeypatch.setattr(fatrop_run, "STALL_FIRST_S", 5.0)
    monkeypatch.setattr(fatrop_run, "STALL_S", 1e9)
    cpu, wall = _Clock(), _Clock()
    w = fatrop_run.StallWatch(cpu, clock=wall)
    cpu.t = 4.9  # initialisation: no row yet, 5 s of CPU allowed
    assert not w.stalled()
    cpu.t = 5.01
    assert w.stalled()
    w.heard(1)  # row 0 arrives at 5.01 s
    assert w.limit() == 0.5  # one row: no iteration measured yet, the floor
    cpu.t += 0.004
    w.heard(2)  # one iteration of 4 ms: 50 x 4 ms = 0.2 s < the floor
    assert w.limit() == 0.5
    cpu.t += 0.3
    w.heard(5)  # three rows in one poll, 0.1 s each: the longest is 0.1 s
    assert abs(w.limit() - 5.0) < 1e-9
    cpu.t += 4.99
    assert not w.stalled()
    cpu.t += 0.02
    assert w.stalled()


def test_a_loaded_machine_does_not_stall_a_worker_that_gets_no_cpu(monkeypatch):
    """Silence in wall time with the worker's CPU time standing still (descheduled) is not a stall
    until the wall-time backstop STALL_S."""
    monkeypatch.setattr(fatrop_run, "STALL_S", 30.0)
    cpu, wall = _Clock(), _Clock()
    w = fatrop_run.StallWatch(cpu, clock=wall)
    w.heard(1)
    wall.t = 29.0
    assert not w.stalled()
    wall.t = 30.5
    assert w.stalled()


def test_without_a_cpu_clock_only_the_wall_time_backstop_applies(monkeypatch):
    monkeypatch.setattr(fatrop_run, "STALL_S", 2.0)
    wall = _Clock()
    w = fatrop_run.StallWatch(lambda: None, clock=wall)
    wall.t = 1.9
    assert not w.stalled()
    wall.t = 2.1
    assert w.stalled()


def test_the_cpu_clock_of_a_process_counts_its_cpu_time():
    spent0 = fatrop_run.cpu_seconds(os.getpid())
    t0 = time.process_time()
    while time.process_time() - t0 < 0.2:
        pass
    spent = fatrop_run.cpu_seconds(os.getpid()) - spent0
    assert 0.1 <= spent <= 0.5, spent  # /proc counts in clock ticks (10 ms)
    assert fatrop_run.cpu_seconds(None) is None


def _rows_then_spin(**args):
    for k in range(3):
        print(f"{k:4d}  1.0000000e+00 1.00e+00 1.00e+00  -1.0 0.00e+00    -  0.00e+00 0.00e+00   0", flush=True)
    while True:  # fatrop's hang: a loop inside one iteration, busy, printing nothing
        pass


def test_a_busy_silent_worker_is_ended_after_the_cpu_limit_long_before_the_wall_backstop(monkeypatch):
    monkeypatch.setattr(fatrop_run, "STALL_FLOOR_S", 0.3)
    monkeypatch.setattr(fatrop_run, "STALL_S", 60.0)
    t0 = time.monotonic()
    out = fatrop_run.run(_rows_then_spin, {}, child=True)
    waited = time.monotonic() - t0
    assert out.stalled and out.x is None and out.iterations == 2
    assert waited < 30, waited  # 0.3 s of the worker's CPU, however loaded the machine
    with pytest.raises(ProcessLookupError):
        os.kill(out.pid, 0)
