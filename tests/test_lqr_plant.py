"""quadopt.lqr.plant: the flown vehicle with model mismatch, against Newton's and Euler's laws at
rest (a = F / m, omega' = J^-1 tau), the geometry of a wind force seen from a turned body, and the
first-order lag x' = (u - x) / tau. Cheap (no simulation)."""

import math

import numpy as np
import pytest

from quadopt import build_model, load_vehicle
from quadopt.errors import QuadoptError
from quadopt.lqr.plant import Mismatch, plant_model, plant_state

V = load_vehicle("fpv250")
G = V.gravity_m_s2


def _f(m, x, u):
    return np.array(m.f(x, u)).ravel()


@pytest.mark.parametrize("kw, message", [
    ({"mass_scale": 0.0}, "mass-scale must be a number > 0, got 0.0"),
    ({"mass_scale": -1.0}, "mass-scale must be a number > 0, got -1.0"),
    ({"mass_scale": math.inf}, "mass-scale must be a number > 0, got inf"),
    ({"mass_scale": math.nan}, "mass-scale must be a number > 0, got nan"),
    ({"inertia_scale": 0.0}, "inertia-scale must be a number > 0, got 0.0"),
    ({"inertia_scale": math.inf}, "inertia-scale must be a number > 0, got inf"),
    ({"motor_tau_s": -0.01}, "motor lag must be >= 0 s, got -0.01"),
    ({"motor_tau_s": math.nan}, "motor lag must be >= 0 s, got nan"),
    ({"motor_tau_s": math.inf}, "motor lag must be >= 0 s, got inf"),
    ({"wind_N": (1.0, 2.0)}, "wind must be 3 finite numbers X,Y,Z (N, NED), got (1.0, 2.0)"),
    ({"wind_N": (1.0, 2.0, 3.0, 4.0)}, "wind must be 3 finite numbers X,Y,Z (N, NED), got (1.0, 2.0, 3.0, 4.0)"),
    ({"wind_N": (0.0, math.nan, 0.0)}, "wind must be 3 finite numbers X,Y,Z (N, NED), got (0.0, nan, 0.0)"),
    ({"wind_N": (0.0, 0.0, -math.inf)}, "wind must be 3 finite numbers X,Y,Z (N, NED), got (0.0, 0.0, -inf)"),
])
def test_bad_mismatch_values_are_refused_by_name(kw, message):
    with pytest.raises(QuadoptError) as err:
        Mismatch(**kw)
    assert str(err.value) == message


def test_boundary_mismatch_values_are_accepted():
    m = Mismatch(mass_scale=1e-3, inertia_scale=1e3, motor_tau_s=0.0, wind_N=(0, 0, 0))
    assert (m.mass_scale, m.inertia_scale, m.motor_tau_s) == (1e-3, 1e3, 0.0)
    assert Mismatch() == Mismatch(1.0, 1.0, (0.0, 0.0, 0.0), 0.0)  # the defaults: the controller's model


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_without_mismatch_the_plant_is_the_model(attitude):
    m = build_model(V, attitude, "thrust")
    p = plant_model(m)
    assert p.nx == m.nx and p.state_names == m.state_names
    assert p.f.name_in() == ["x", "u"] and p.f.name_out() == ["xdot"]  # the Model convention of f
    rng = np.random.default_rng(5)
    for _ in range(4):
        x = m.x_hover() + rng.uniform(-1, 1, m.nx)
        if attitude == "quaternion":
            x[6:10] /= np.linalg.norm(x[6:10])
        u = rng.uniform(0.1, 0.9, m.nu) * V.thrust_max_N
        assert np.array_equal(_f(p, x, u), _f(m, x, u))
    assert np.array_equal(plant_state(m, p, m.x_hover()[:, None]), m.x_hover())
    ints = [1, 2, -3] + [0] * (m.nx - 3)  # a state typed as integers is still a float state
    assert plant_state(m, p, ints).dtype == np.float64


@pytest.mark.parametrize("mass_scale", [0.8, 1.25])
def test_a_heavier_or_lighter_vehicle_on_the_hover_thrust_accelerates_by_newton(mass_scale):
    """The controller's hover thrust W on a vehicle of mass s m: w' = g - W / (s m) (NED, down)."""
    m = build_model(V, "euler123", "thrust")
    p = plant_model(m, Mismatch(mass_scale=mass_scale))
    xdot = _f(p, m.x_hover(), m.u_hover)
    assert xdot[5] == pytest.approx(G * (1 - 1 / mass_scale), rel=1e-12)
    assert np.abs(np.delete(xdot, 5)).max() < 1e-11  # no other motion, no rotation (rounding of the mixer)
    assert p.vehicle.mass_kg == pytest.approx(mass_scale * V.mass_kg, rel=1e-15)


@pytest.mark.parametrize("inertia_scale", [0.5, 2.0])
def test_scaled_inertia_divides_the_angular_acceleration(inertia_scale):
    """At rest (no gyroscopic term) omega' = (s J)^-1 tau; the mass scale does not enter."""
    m = build_model(V, "euler123", "wrench")
    tau = np.array([0.02, -0.03, 0.01])
    u = np.concatenate([[V.weight_N], tau])
    p = plant_model(m, Mismatch(inertia_scale=inertia_scale, mass_scale=1.5))
    xdot = _f(p, m.x_hover(), u)
    assert xdot[9:12] == pytest.approx(np.linalg.solve(inertia_scale * V.inertia_kg_m2, tau), rel=1e-12)
    assert xdot[5] == pytest.approx(G * (1 - 1 / 1.5), rel=1e-12)


def test_wind_from_the_north_pushes_an_east_facing_body_to_its_left():
    """Heading east (yaw 90 deg), body x points east, y south, z down: a NED force (Fn, Fe, Fd)
    is (Fe, -Fn, Fd) in body axes, accelerating the flown mass s m; position and attitude rates stay 0."""
    Fn, Fe, Fd = 0.3, -0.2, 0.1
    for attitude in ("euler123", "quaternion"):
        m = build_model(V, attitude, "thrust")
        for s in (1.0, 1.25):
            p = plant_model(m, Mismatch(mass_scale=s, wind_N=(Fn, Fe, Fd)))
            x = m.x_hover(yaw=math.pi / 2)
            xdot = _f(p, x, m.u_hover)
            mass = s * V.mass_kg
            expected_w = G - V.weight_N / mass + Fd / mass
            assert xdot[3:6] == pytest.approx([Fe / mass, -Fn / mass, expected_w], rel=1e-12, abs=1e-15)
            assert np.abs(xdot[:3]).max() == 0 and np.abs(xdot[6:]).max() < 1e-11
    # a wind of 1 N along each axis, at heading 0 (body axes = NED): a = F / m along each
    p = plant_model(build_model(V, "euler123", "thrust"), Mismatch(wind_N=(1.0, 1.0, 1.0)))
    xdot = _f(p, p.x_hover(), p.u_hover)
    assert xdot[3:6] == pytest.approx(np.full(3, 1.0 / V.mass_kg), rel=1e-12, abs=1e-11)
    # one component alone is enough to count as wind
    p = plant_model(build_model(V, "euler123", "thrust"), Mismatch(wind_N=(0.0, 0.0, -0.5)))
    assert _f(p, p.x_hover(), p.u_hover)[5] == pytest.approx(-0.5 / V.mass_kg, rel=1e-12)


@pytest.mark.parametrize("inputs", ["thrust", "wrench"])
def test_a_motor_lag_adds_one_first_order_state_per_input(inputs):
    """x_applied' = (u - x_applied) / tau, and the vehicle feels the applied input, not the command."""
    m = build_model(V, "quaternion", inputs)
    tau = 0.04
    p = plant_model(m, Mismatch(motor_tau_s=tau))
    assert p.nx == m.nx + m.nu and p.nu == m.nu
    assert p.state_names == m.state_names + tuple(f"{n}_applied" for n in m.input_names)
    rng = np.random.default_rng(8)
    x = m.x_hover(position=(1.0, -2.0, -3.0), yaw=0.3)
    x[3:6] = rng.uniform(-1, 1, 3)
    x[10:13] = rng.uniform(-1, 1, 3)
    applied = m.u_hover * rng.uniform(0.8, 1.2, m.nu)
    command = m.u_hover * rng.uniform(0.5, 1.5, m.nu)
    xdot = _f(p, np.concatenate([x, applied]), command)
    assert xdot[:m.nx] == pytest.approx(_f(m, x, applied), rel=1e-12, abs=1e-15)
    assert xdot[m.nx:] == pytest.approx((command - applied) / tau, rel=1e-12)
    # the plant state starts the lag at the controller's hover input
    xs = plant_state(m, p, x)
    assert xs.shape == (p.nx,) and np.array_equal(xs[:m.nx], x) and np.array_equal(xs[m.nx:], m.u_hover)
