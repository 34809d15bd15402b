"""Optimal-control solutions checked against mathematics: analytic optima, lower bounds, grid
convergence, energy ordering, re-simulation, quaternion invariants."""

import json
import math

import numpy as np
import pytest

from quadopt import rotations
from quadopt.ocp import load_problem, solve
from quadopt.vehicle import load_vehicle

SHIPPED = ["hop", "hop-energy", "climb", "flip", "recover", "slalom"]


@pytest.fixture(scope="module")
def solutions():
    return {}


def _get(solutions, name):
    if name not in solutions:
        solutions[name] = solve(name)
    return solutions[name]


def _accelerations():
    veh = load_vehicle("fpv250")
    t_max = veh.n_rotors * veh.thrust_max_N / veh.mass_kg
    t_min = veh.n_rotors * veh.thrust_min_N / veh.mass_kg
    g = veh.gravity_m_s2
    return t_max, t_min, g


@pytest.mark.parametrize("N", [100, 200])
def test_vertical_climb_meets_bang_bang_optimum(N):
    """Rest-to-rest climb of D with level attitude: T* = sqrt(2 D (a_u + a_d) / (a_u a_d))."""
    t_max, t_min, g = _accelerations()
    a_u, a_d = t_max - g, g - t_min
    spec = load_problem("climb")
    D = -spec.final.position_m[2]
    T_star = math.sqrt(2 * D * (a_u + a_d) / (a_u * a_d))
    sol = solve(spec, intervals=N)
    assert sol.success
    assert sol.final_time_s == pytest.approx(T_star, rel=0.01)
    assert sol.final_time_s >= T_star * (1 - 1e-3)  # cannot beat the continuous optimum


def test_hop_respects_point_mass_lower_bound(solutions):
    """A point mass whose horizontal acceleration is at most (max thrust / m) sin(tilt limit) needs
    2 sqrt(D / a) for a rest-to-rest hop of D; the quadrotor cannot be faster."""
    sol = _get(solutions, "hop")
    spec = load_problem("hop")
    t_max, _, _ = _accelerations()
    tilt = max(hi for n, lo, hi in spec.bounds if n in ("phi", "theta"))
    a = t_max * math.sin(tilt)
    assert sol.success
    assert sol.final_time_s >= 2 * math.sqrt(10.0 / a)
    assert sol.final_time_s == pytest.approx(1.3258, rel=0.01)  # reference optimum of an independent plain-Opti solve of the same formulation


def test_hop_min_time_decreases_and_converges_as_N_doubles():
    T = {N: solve("hop", intervals=N).final_time_s for N in (25, 50, 100, 200)}
    d = [T[25] - T[50], T[50] - T[100], T[100] - T[200]]
    assert all(di > -2e-3 for di in d), T  # decreases (up to local-optimum noise)
    assert abs(d[2]) < 0.5 * abs(d[0]), T  # converges
    assert abs(T[200] - T[100]) / T[200] < 0.01, T


def test_hop_energy_uses_less_energy_than_hop(solutions):
    hop, eco = _get(solutions, "hop"), _get(solutions, "hop-energy")
    assert eco.success and hop.success
    assert eco.final_time_s == pytest.approx(2 * hop.final_time_s, rel=1e-6)
    assert np.allclose(eco.X[-1, :3], hop.X[-1, :3], atol=1e-6)  # same distance
    assert eco.energy_J < hop.energy_J
    # and cannot use less than hovering for its duration at the most efficient constant thrust
    veh = load_vehicle("fpv250")
    from quadopt.propulsion import shaft_power_W
    hover = veh.n_rotors * shaft_power_W(veh, veh.weight_N / veh.n_rotors) / veh.electrical_efficiency
    assert eco.energy_J > hover * eco.final_time_s * 0.99


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_problem_solves_and_resimulates(solutions, name):
    sol = _get(solutions, name)
    assert sol.success, sol.return_status
    assert sol.max_resimulation_error_m < 0.01
    spec = load_problem(name)
    # rotor limits hold, boundary positions are met by the re-simulated path
    lo, hi = sol.thrust_limits_N
    assert sol.rotor_thrust_N.min() >= lo - 1e-6 and sol.rotor_thrust_N.max() <= hi + 1e-6
    if spec.final.position_m:
        for i, v in enumerate(spec.final.position_m):
            if v is not None:
                assert sol.resim_X[-1, i] == pytest.approx(v, abs=0.01)


@pytest.mark.parametrize("name", ["flip", "recover"])
def test_quaternion_norm_is_one_at_every_node(solutions, name):
    sol = _get(solutions, name)
    q = sol.X[:, 6:10]
    assert np.max(np.abs(np.linalg.norm(q, axis=1) - 1)) < 1e-6


def test_flip_rotates_360_degrees(solutions):
    sol = _get(solutions, "flip")
    q = sol.X[:, 6:10]
    # accumulate the rotation angle between consecutive nodes about body x
    angle = 0.0
    for k in range(len(q) - 1):
        dq = rotations.quat_multiply(np.array([q[k, 0], *(-q[k, 1:])]), q[k + 1])
        dq = np.asarray(dq).ravel()
        angle += 2 * math.atan2(dq[1], dq[0]) if dq[0] >= 0 else 2 * math.atan2(-dq[1], -dq[0])
    assert abs(angle) == pytest.approx(2 * math.pi, abs=0.05)
    # upside down at some point, upright and at rest at both ends, back where it started
    R22 = np.array([np.asarray(rotations.quat_to_dcm(qk)).T[2, 2] for qk in q])
    assert R22.min() < -0.99 and R22[0] > 0.999 and R22[-1] > 0.999
    assert abs(abs(np.dot(q[0], q[-1])) - 1) < 1e-6
    assert np.allclose(sol.resim_X[-1, :3], sol.X[0, :3], atol=0.01)


def test_recover_ends_level_and_at_rest(solutions):
    sol = _get(solutions, "recover")
    R = np.asarray(rotations.quat_to_dcm(sol.X[-1, 6:10])).T
    assert R[2, 2] == pytest.approx(1.0, abs=1e-6)
    assert np.allclose(sol.X[-1, 3:6], 0, atol=1e-8) and np.allclose(sol.X[-1, 10:13], 0, atol=1e-8)
    R0 = np.asarray(rotations.quat_to_dcm(sol.X[0, 6:10])).T
    assert R0[2, 2] == pytest.approx(-1.0, abs=1e-9)


def test_solution_saves_atomically_and_round_trips(solutions, tmp_path):
    sol = _get(solutions, "hop")
    out = sol.save(tmp_path / "hop")
    summary = json.loads((out / "summary.json").read_text())
    for key in ("problem", "model", "status", "objective", "final_time_s", "energy_J", "iterations",
                "solve_time_s", "max_resimulation_error_m", "output_dir"):
        assert key in summary
    data = np.load(out / "solution.npz")
    assert np.array_equal(data["X"], sol.X) and np.array_equal(data["U"], sol.U)
    states = np.loadtxt(out / "states.csv", delimiter=",", skiprows=1)
    assert np.allclose(states[:, 1:], sol.X, rtol=0, atol=0)
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_slalom_clears_every_pole_on_the_resimulated_path(solutions):
    sol = _get(solutions, "slalom")
    assert sol.success and sol.obstacles
    R = sol.resim_X
    for ob in sol.obstacles:
        d = np.hypot(R[:, 0] - ob.center_m[0], R[:, 1] - ob.center_m[1])
        assert d.min() > ob.radius_m
    # the poles make it slower than the straight 20 m hop it would otherwise be
    straight = solve(load_problem("slalom").with_changes(obstacles=()))
    assert sol.final_time_s > straight.final_time_s
