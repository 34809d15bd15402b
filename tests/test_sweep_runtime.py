"""Runtime vehicle parameters (quadopt.ocp.interval, compiled="vehicle-parameters"): the per-interval
step, its Jacobian and its Hessian built from the model with the vehicle values as an input give, at
the vehicle's own values, what the same Functions built with those values as numbers give."""

import casadi as ca
import numpy as np
import pytest

from quadopt.dynamics import build_model
from quadopt.integrators import discretise
from quadopt.ocp import interval
from quadopt.vehicle import load_vehicle


@pytest.mark.parametrize("attitude, substeps", [("euler123", 1), ("quaternion", 1), ("euler123", 3)])
def test_parametric_step_functions_at_the_vehicle_values_equal_the_fixed_ones(attitude, substeps):
    # substeps >= CHAIN_MIN_SUBSTEPS takes the chained Hessian; the quaternion ends by renormalising
    veh = load_vehicle("fpv250")
    fixed = build_model(veh, attitude, "thrust")
    para = build_model(veh, attitude, "thrust", symbolic_params=True)
    build = lambda m: interval._build(m, interval.quaternion_step(discretise(m.f, "rk4", substeps), m), "rk4",
                                      substeps, False)  # the VM: no compile needed for the comparison
    a, b = build(fixed), build(para)
    assert a["jac_sp"] == b["jac_sp"] or a["jac_sp"].is_subset(b["jac_sp"])
    rng = np.random.default_rng(3)
    for _ in range(3):
        x = fixed.x_hover() + 0.1 * rng.standard_normal(fixed.nx)
        u, h, lam = fixed.u_hover * (1 + 0.2 * rng.standard_normal(fixed.nu)), 0.03, rng.standard_normal(fixed.nx)
        np.testing.assert_allclose(b["step"](x, u, h, para.p0), a["step"](x, u, h), rtol=1e-12, atol=1e-14)
        Ja = ca.DM(a["jac_sp"], a["jac"](x, u, h)[1]).full()
        Jb = ca.DM(b["jac_sp"], b["jac"](x, u, h, para.p0)[1]).full()
        np.testing.assert_allclose(Jb, Ja, rtol=1e-10, atol=1e-12)
        ga, ha = a["hess"](x, u, h, lam)
        gb, hb = b["hess"](x, u, h, lam, para.p0)
        np.testing.assert_allclose(gb, ga, rtol=1e-10, atol=1e-12)
        Ha, Hb = ca.DM(a["hess_sp"], ha).full(), ca.DM(b["hess_sp"], hb).full()
        np.testing.assert_allclose(Hb, Ha, rtol=1e-9, atol=1e-10)


def test_mapped_binds_the_vehicle_values_to_every_interval():
    veh = load_vehicle("fpv250")
    fixed = build_model(veh, "euler123", "thrust")
    para = build_model(veh, "euler123", "thrust", symbolic_params=True)
    F = discretise(para.f, "rk4", 1)
    fns = {**interval._build(para, F, "rk4", 1, False), "p0": para.p0}
    N = 4
    X = np.tile(fixed.x_hover()[:, None], (1, N)) + 0.05 * np.arange(N)[None, :]
    U = np.tile(fixed.u_hover[:, None], (1, N)) * 1.1
    got = interval.mapped(fns, "step", N)(X, U, np.full((1, N), 0.02)).full()
    F_fixed = discretise(fixed.f, "rk4", 1)
    want = np.hstack([F_fixed(X[:, k], U[:, k], 0.02).full() for k in range(N)])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
