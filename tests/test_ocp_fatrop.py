"""`--solver fatrop`: the stage-wise re-ordering of the same NLP reaches IPOPT's optimum, meets the
analytic climb time, re-simulates, keeps the flip's rotation integral (accumulator states), and
refuses problems that do not fit the stage structure."""

import json
import math

import numpy as np
import pytest

from quadopt.cli import main
from quadopt.errors import ProblemError
from quadopt.ocp import build_problem, load_problem
from quadopt.ocp.fatrop import Stagewise
from quadopt.ocp.solve import build_transcription
from quadopt.vehicle import load_vehicle


@pytest.fixture(scope="module")
def pair():
    cache = {}

    def get(name, **kw):
        key = (name, tuple(sorted(kw.items())))
        if key not in cache:
            cache[key] = (build_problem(name, **kw).solve(), build_problem(name, solver="fatrop", **kw).solve())
        return cache[key]
    return get


@pytest.mark.parametrize("name", ["hop", "climb", "hop-energy"])
def test_fatrop_reaches_the_ipopt_optimum(pair, name):
    ipopt, fatrop = pair(name)
    assert ipopt.success and fatrop.success, fatrop.return_status
    assert fatrop.objective == pytest.approx(ipopt.objective, rel=1e-4)
    assert fatrop.final_time_s == pytest.approx(ipopt.final_time_s, rel=1e-4)
    assert fatrop.max_resimulation_error_m < 0.01
    # same boundary conditions, same rotor limits
    assert np.allclose(fatrop.X[[0, -1]], ipopt.X[[0, -1]], atol=1e-6)
    lo, hi = fatrop.thrust_limits_N
    assert fatrop.rotor_thrust_N.min() >= lo - 1e-6 and fatrop.rotor_thrust_N.max() <= hi + 1e-6


def test_fatrop_climb_meets_bang_bang_optimum(pair):
    veh = load_vehicle("fpv250")
    g = veh.gravity_m_s2
    a_u = veh.n_rotors * veh.thrust_max_N / veh.mass_kg - g
    a_d = g - veh.n_rotors * veh.thrust_min_N / veh.mass_kg
    D = -load_problem("climb").final.position_m[2]
    T_star = math.sqrt(2 * D * (a_u + a_d) / (a_u * a_d))
    _, sol = pair("climb")
    assert sol.final_time_s == pytest.approx(T_star, rel=0.01)
    assert sol.final_time_s >= T_star * (1 - 1e-3)


def test_fatrop_flip_keeps_the_rotation_integral():
    """The [rotation] integral is carried by an accumulator state: the trapezoid integral of p over the
    returned nodes must still be 360 degrees, with unit quaternions and a tight re-simulation."""
    sol = build_problem("flip", solver="fatrop").solve()
    assert sol.success, sol.return_status
    p, h = sol.state("p"), sol.final_time_s / (len(sol.t) - 1)
    assert h * (p.sum() - 0.5 * (p[0] + p[-1])) == pytest.approx(2 * math.pi, abs=1e-6)
    assert np.max(np.abs(np.linalg.norm(sol.X[:, 6:10], axis=1) - 1)) < 1e-6
    assert sol.max_resimulation_error_m < 0.01


def _transcription(name="climb", N=10):
    spec = load_problem(name).with_changes(intervals=N)
    return build_transcription(spec)[1], spec


def test_extra_variables_are_refused():
    tr, spec = _transcription()
    tr.add_variables("segment_times", 2, 0.1, 5.0, 1.0)
    with pytest.raises(ProblemError, match="couple all stages"):
        Stagewise(tr, spec)


def test_constraint_coupling_two_nodes_is_refused():
    tr, spec = _transcription()
    tr.add_constraint("coupled", tr.X[0, 2] - tr.X[0, 7], 0.0, 0.0)
    with pytest.raises(ProblemError, match="couples the nodes"):
        Stagewise(tr, spec)


def test_stage_structure_is_what_fatrop_is_told():
    tr, spec = _transcription()
    st = Stagewise(tr, spec)
    nz = tr.model.nx + 1  # the final time is a state
    assert st.structure["nx"] == [nz] * 11 and st.structure["nu"] == [tr.model.nu] * 10 + [0]
    assert sum(st.structure["ng"]) + nz * 10 == st.n_g
    # the guess maps back unchanged
    assert np.allclose(st.to_transcription(st.from_transcription(tr.w0)), tr.w0)


def test_cli_solver_fatrop(tmp_path, capsys):
    out = tmp_path / "climb"
    assert main(["solve", "climb", "--solver", "fatrop", "--intervals", "50", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "solved" and summary["max_resimulation_error_m"] < 0.01
