"""The acceptance check (quadopt.ocp.acceptance): the re-simulation restarted at every node against
an independent integrator, one rule for every problem (a per-interval error above the tolerance is
a failure, exit 1), the open-loop drift reported as information, `--refine`, energy objectives on
waypoint flights, and long flights that drift open loop but are accepted."""

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadopt.cli import main
from quadopt.dynamics import build_model
from quadopt.ocp import acceptance, build_problem, load_problem, parse_problem
from quadopt.vehicle import load_vehicle


@pytest.fixture(scope="module")
def hop20(tmp_path_factory):
    """`quadopt solve hop --intervals 20`: reported solved before the check was redone, though its
    open-loop replay ended 2.5 m past the goal."""
    out = tmp_path_factory.mktemp("hop20")
    code = main(["solve", "hop", "--intervals", "20", "--json", "--out", str(out)])
    return code, out


def test_a_coarse_hop_fails_the_check_with_exit_1(hop20, capsys):
    code, out = hop20
    assert code == 1
    details = json.loads((out / "summary.json").read_text())
    assert details["status"] == "failed" and details["return_status"] == acceptance.RESIM_FAILED_STATUS
    assert details["max_resimulation_error_m"] > acceptance.RESIM_TOL_M
    # the open-loop drift is still computed and written, whatever its size
    assert details["open_loop_drift_m"] > details["max_resimulation_error_m"]
    assert (out / "solution.npz").is_file()


def test_interval_errors_match_an_independent_integrator(hop20):
    """Each interval re-integrated from its node by scipy's adaptive RK45 (tight tolerances) on the
    same model: the end-point distances from the next nodes equal the check's figures."""
    _, out = hop20
    with np.load(out / "solution.npz") as z:
        t, X, U, err = z["t"], z["X"], z["U"], z["interval_error_m"]
    model = build_model(load_vehicle("fpv250"), "euler123", "thrust")
    ref = []
    for k in range(len(U)):
        f = lambda _, x, u=U[k]: np.asarray(model.f(x, u)).ravel()
        r = solve_ivp(f, (t[k], t[k + 1]), X[k], rtol=1e-11, atol=1e-12)
        ref.append(np.linalg.norm(r.y[0:3, -1] - X[k + 1, 0:3]))
    np.testing.assert_allclose(err, ref, rtol=1e-3, atol=1e-7)


def test_refine_mends_the_coarse_hop(tmp_path, capsys):
    out = tmp_path / "hop"
    assert main(["solve", "hop", "--intervals", "20", "--refine", "--json", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "refine round 0: N = 20, failed" in err and "refine round 1: N = 40" in err
    details = json.loads((out / "summary.json").read_text())
    assert details["status"] == "solved" and details["intervals"] >= 40
    assert details["max_resimulation_error_m"] <= acceptance.RESIM_TOL_M
    # the same flight: the minimum time of the N = 100 hop within 0.5 %
    assert details["final_time_s"] == pytest.approx(build_problem("hop").solve().final_time_s, rel=5e-3)


def test_refine_that_reaches_its_limit_fails_and_saves_the_last_iterate(tmp_path, capsys, monkeypatch):
    """A tolerance no grid can meet (1 nm): one round allowed, the round is flown, the limit is
    reached, exit 1 and the finer grid's solution saved."""
    monkeypatch.setattr(acceptance, "RESIM_TOL_M", 1e-9)
    out = tmp_path / "hop"
    assert main(["solve", "hop", "--intervals", "20", "--refine", "--refine-rounds", "1", "--json",
                 "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "refine round 1: N = 40, failed (Resimulation_Error_Above_Tolerance)" in err
    assert "refine round 2" not in err and "last iterate is saved" in err
    with np.load(out / "solution.npz") as z:
        assert z["U"].shape[0] == 40  # the last round's iterate, not the first


def test_refine_rounds_must_be_non_negative(tmp_path, capsys):
    assert main(["solve", "hop", "--refine", "--refine-rounds", "-1", "--out", str(tmp_path / "o")]) == 2
    assert "--refine-rounds" in capsys.readouterr().err and not (tmp_path / "o").exists()


# ---- energy on waypoint flights -------------------------------------------------------------------
def _gates(**changes):
    from test_ocp_waypoints import SHORT
    return parse_problem({**SHORT, "grid": {**SHORT["grid"], "intervals": 40}, **changes}, "<test gates>")


def test_a_waypoint_flight_in_more_time_with_minimum_energy_uses_less_energy():
    """The 4 gates at minimum time, then in 1.15 x that time with minimum energy: the time is met
    exactly, every gate passed, and less energy used (the minimum-time flight is feasible for the
    energy problem only at its own time, and slower flights need less thrust)."""
    fast = build_problem(_gates(), compiled=False).solve()
    assert fast.success, fast.return_status
    T = 1.15 * fast.final_time_s
    eco = build_problem(_gates(time={"fixed_s": T}, objective={"energy": 1.0}), compiled=False).solve()
    assert eco.success and eco.all_passed, eco.return_status
    assert eco.final_time_s == pytest.approx(T, rel=1e-9)
    assert eco.energy_J < fast.energy_J
    assert eco.objective_terms["energy"] == pytest.approx(eco.energy_J, rel=1e-3)  # smoothing only


def test_a_fixed_time_below_the_point_mass_bound_is_refused():
    from quadopt.errors import ProblemError
    with pytest.raises(ProblemError, match="point-mass lower bound"):
        build_problem(_gates(time={"fixed_s": 0.5}, objective={"energy": 1.0}), compiled=False)


@pytest.mark.slow
def test_circuit_energy_uses_less_energy_than_the_minimum_time_circuit():
    """problems/circuit-energy.toml: the circuit in 1.15 x its minimum time, minimum energy.
    Compiled: about a minute on a cold cache."""
    fast = build_problem("circuit").solve()
    eco = build_problem("circuit-energy").solve()
    assert fast.success and eco.success and eco.all_passed, eco.return_status
    assert eco.final_time_s == pytest.approx(1.15 * fast.final_time_s, rel=1e-6)
    assert eco.energy_J < fast.energy_J
    print(f"circuit: {fast.final_time_s:.4f} s, {fast.energy_J:.1f} J; circuit-energy: "
          f"{eco.final_time_s:.4f} s, {eco.energy_J:.1f} J")


@pytest.mark.slow
def test_the_circuit_flown_four_times_is_accepted_and_its_drift_reported():
    """40 waypoints (the 2-lap circuit twice), 600 intervals (the circuit's density): accepted by
    the node-restarted check and every gate passed on that path; the open-loop drift is reported
    whatever its size (it is information: an open-loop unstable vehicle drifts over 35 s)."""
    spec = load_problem("circuit")
    spec = spec.with_changes(waypoints=spec.waypoints * 2, intervals=2 * spec.intervals, name="circuit-x4")
    sol = build_problem(spec).solve()
    assert len(sol.passes) == 40
    assert sol.success and sol.all_passed, sol.return_status
    assert sol.max_resimulation_error_m <= acceptance.RESIM_TOL_M
    assert np.isfinite(sol.open_loop_drift_m) and "open_loop_drift_m" in sol.summary()
    print(f"circuit x4: {sol.final_time_s:.3f} s, max interval error {sol.max_resimulation_error_m:.2e} m, "
          f"open-loop drift {sol.open_loop_drift_m:.3g} m")
