"""Host C code generation: compiled == VM (values and every derivative IPOPT needs), the on-disk
cache (hits, concurrent builders), the no-compiler fallback, and compiled rollouts."""

import multiprocessing as mp
import os
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from quadopt.codegen import (
    compile_function,
    compile_stats,
)
from quadopt.codegen import compiler as codegen_compiler

RTOL = 1e-12
OPT = "-O1"  # faster to compile; the default -O2 is exercised by the cache tests


def rigid_body_step(name="F"):
    """RK4 step of a generic 12-state rigid body with thrust and torques (Euler 123, NED)."""
    x = ca.SX.sym("x", 12)
    u = ca.SX.sym("u", 4)
    h = ca.SX.sym("h")
    m, g, J = 0.5, 9.81, (2e-3, 2.5e-3, 4e-3)

    def f(x, u):
        phi, th, psi = x[6], x[7], x[8]
        p, q, r = x[9], x[10], x[11]
        T = u[0] + u[1] + u[2] + u[3]
        l, mm, n = 0.1 * (u[0] - u[2]), 0.1 * (u[1] - u[3]), 0.01 * (u[0] - u[1] + u[2] - u[3])
        cph, sph, cth, sth = ca.cos(phi), ca.sin(phi), ca.cos(th), ca.sin(th)
        cps, sps = ca.cos(psi), ca.sin(psi)
        acc = ca.vertcat(-(cph * sth * cps + sph * sps) * T / m,
                         -(cph * sth * sps - sph * cps) * T / m,
                         g - cph * cth * T / m)
        eul = ca.vertcat(p + sph * ca.tan(th) * q + cph * ca.tan(th) * r,
                         cph * q - sph * r, (sph * q + cph * r) / cth)
        w = ca.vertcat(((J[1] - J[2]) * q * r + l) / J[0], ((J[2] - J[0]) * p * r + mm) / J[1],
                       ((J[0] - J[1]) * p * q + n) / J[2])
        return ca.vertcat(x[3:6], acc, eul, w)

    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    k4 = f(x + h * k3, u)
    return ca.Function(name, [x, u, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)],
                       ["x", "u", "h"], ["xn"])


def assert_close(a, b, rtol=RTOL):
    a, b = np.asarray(ca.DM(a)), np.asarray(ca.DM(b))
    assert a.shape == b.shape
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale)


def random_point(rng):
    x = rng.uniform(-0.5, 0.5, 12)
    return x, rng.uniform(0.5, 2.0, 4), float(rng.uniform(0.005, 0.05))


@pytest.fixture(scope="module")
def step_pair():
    F = rigid_body_step()
    Fc = compile_function(F, opt_level=OPT)
    assert Fc.class_name() == "External", "no compiler here? the tests below would test nothing"
    return F, Fc


def test_values_jacobian_sensitivities_hessian_match_vm(step_pair):
    F, Fc = step_pair
    rng = np.random.default_rng(1)
    for _ in range(5):
        x, u, h = random_point(rng)
        y = F(x, u, h)
        assert_close(Fc(x, u, h), y)
        # Jacobian: jac_F from the library
        J, Jc = F.jacobian(), Fc.jacobian()
        assert Jc.class_name() == "External"
        for a, b in zip(Jc(x, u, h, y), J(x, u, h, y)):
            assert_close(a, b)
        # Forward sensitivities, 1 direction and 3 (casadi maps fwd1_F for non-powers of two)
        for nd in (1, 3):
            seeds = [rng.standard_normal((12, nd)), rng.standard_normal((4, nd)), rng.standard_normal((1, nd))]
            assert_close(Fc.forward(nd)(x, u, h, y, *seeds), F.forward(nd)(x, u, h, y, *seeds))
            aseed = rng.standard_normal((12, nd))
            for a, b in zip(Fc.reverse(nd)(x, u, h, y, aseed), F.reverse(nd)(x, u, h, y, aseed)):
                assert_close(a, b)
        # Hessian of w'F(x,u,h) in (x, u): MX forward-over-reverse through the external
        xs, us, hs, ws = ca.MX.sym("x", 12), ca.MX.sym("u", 4), ca.MX.sym("h"), ca.MX.sym("w", 12)
        z = ca.vertcat(xs, us)
        H = [ca.Function("H", [xs, us, hs, ws], [ca.hessian(ca.dot(ws, G(xs, us, hs)), z)[0]])
             for G in (F, Fc)]
        w = rng.standard_normal(12)
        assert_close(H[1](x, u, h, w), H[0](x, u, h, w))
    for d in (Fc.forward(1), Fc.reverse(1), Fc.forward(1).reverse(1), Fc.reverse(1).forward(1),
              Fc.forward(1).forward(1), Fc.reverse(1).reverse(1)):
        assert d.class_name() == "External", d.name()


def test_missing_derivatives_raise_instead_of_finite_differences():
    F = rigid_body_step("Ffirst")
    Fc = compile_function(F, derivatives="first", opt_level=OPT)
    xs, us, hs = ca.MX.sym("x", 12), ca.MX.sym("u", 4), ca.MX.sym("h")
    e = ca.sumsqr(Fc(xs, us, hs))
    ca.Function("g", [xs, us, hs], [ca.gradient(e, xs)])  # first order: fine
    with pytest.raises(RuntimeError, match="Derivatives cannot be calculated"):
        ca.Function("H", [xs, us, hs], [ca.hessian(e, xs)[0]])


def _small_function_code():
    return ("import casadi as ca\n"
            "a = ca.SX.sym('a', 3)\n"
            "G = ca.Function('G', [a], [ca.sin(a) * ca.exp(a[0]) + a[1] * a[2]])\n")


def test_second_compile_hits_cache_in_process_and_across_processes(tmp_path):
    ns = {}
    exec(_small_function_code(), ns)
    G = ns["G"]
    before = compile_stats.snapshot()
    G1 = compile_function(G, cache_dir=tmp_path)
    assert compile_stats.compiles == before.compiles + 1
    G2 = compile_function(G, cache_dir=tmp_path)
    assert compile_stats.compiles == before.compiles + 1
    assert compile_stats.cache_hits == before.cache_hits + 1
    assert_close(G2([0.1, 0.2, 0.3]), G([0.1, 0.2, 0.3]))
    assert_close(G1([0.1, 0.2, 0.3]), G([0.1, 0.2, 0.3]))
    libs = list(tmp_path.glob("*.so"))
    assert len(libs) == 1 and len(libs[0].stem) == 64  # sha256 key
    code = _small_function_code() + (
        "from quadopt.codegen import compile_function, compile_stats\n"
        f"Gc = compile_function(G, cache_dir={str(tmp_path)!r})\n"
        "print(compile_stats.compiles, compile_stats.cache_hits, Gc.class_name())\n")
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True).stdout.split()
    assert out == ["0", "1", "External"]


def test_other_flags_are_another_entry(tmp_path):
    ns = {}
    exec(_small_function_code(), ns)
    compile_function(ns["G"], cache_dir=tmp_path, opt_level="-O1")
    compile_function(ns["G"], cache_dir=tmp_path, opt_level="-O2")
    assert len(list(tmp_path.glob("*.so"))) == 2


def _concurrent_worker(cache_dir, barrier, queue):
    F = rigid_body_step("Fconc")
    barrier.wait()
    Fc = compile_function(F, derivatives="first", opt_level="-O1", cache_dir=cache_dir)
    x = np.linspace(-0.3, 0.3, 12)
    queue.put((Fc.class_name(), compile_stats.compiles, np.asarray(Fc(x, np.ones(4), 0.01)).ravel()))


def test_concurrent_builders_leave_one_valid_library(tmp_path):
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_concurrent_worker, args=(str(tmp_path), barrier, queue)) for _ in range(2)]
    for p in procs:
        p.start()
    results = [queue.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    F = rigid_body_step("Fconc")
    expected = np.asarray(F(np.linspace(-0.3, 0.3, 12), np.ones(4), 0.01)).ravel()
    for cls, _, y in results:
        assert cls == "External"
        assert_close(y, expected)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert [n for n in names if n.startswith(".tmp-")] == []
    assert len([n for n in names if n.endswith(".so")]) == 1
    assert len([n for n in names if n.endswith(".c")]) == 1
    lib = next(tmp_path.glob("*.so"))
    assert_close(ca.external("Fconc", str(lib))(np.linspace(-0.3, 0.3, 12), np.ones(4), 0.01), expected)


@pytest.mark.parametrize("cc", ["/nonexistent/bin/cc", "false"])
def test_no_or_failing_compiler_falls_back_with_one_warning(monkeypatch, tmp_path, capsys, cc):
    monkeypatch.setenv("CC", cc)
    monkeypatch.setattr(codegen_compiler, "_warned", False)
    F = rigid_body_step("Ffb")
    ns = {}
    exec(_small_function_code(), ns)
    Fc = compile_function(F, cache_dir=tmp_path)
    Gc = compile_function(ns["G"], cache_dir=tmp_path)
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "casadi virtual machine" in ln]
    assert len(lines) == 1 and ("not found" in lines[0] if cc.startswith("/") else "exit code 1" in lines[0])
    assert Fc is F and Gc is ns["G"]
    assert list(tmp_path.glob("*.so")) == [] and list(tmp_path.glob(".tmp-*")) == []
    x, u, h = random_point(np.random.default_rng(3))
    assert np.array_equal(np.asarray(Fc(x, u, h)), np.asarray(F(x, u, h)))


def _solve_hop(F, N=12):
    opti = ca.Opti()
    X, U, T = opti.variable(12, N + 1), opti.variable(4, N), opti.variable()
    opti.subject_to(X[:, 1:] == F.map(N)(X[:, :-1], U, T / N))
    opti.subject_to(X[:, 0] == 0)
    opti.subject_to(X[0:3, -1] == ca.DM([2, 0, -1]))
    opti.subject_to(X[3:, -1] == 0)
    opti.subject_to(opti.bounded(0, U, 3))
    opti.subject_to(opti.bounded(0.2, T, 10))
    opti.subject_to(opti.bounded(-1, X[6:8, :], 1))
    opti.minimize(T + 1e-3 * ca.sumsqr(U))
    opti.set_initial(T, 2)
    opti.set_initial(U, 1.2)
    iterates = []
    opti.callback(lambda i: iterates.append(np.array(opti.debug.value(opti.x))))
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "hessian_approximation": "exact"})
    sol = opti.solve()
    return sol, np.array(iterates)


def test_mapped_external_nlp_same_iterates_as_vm(step_pair):
    F, Fc = step_pair
    sol0, it0 = _solve_hop(F)
    sol1, it1 = _solve_hop(Fc)
    assert sol1.stats()["success"] and sol0.stats()["success"]
    assert len(it0) == len(it1)
    np.testing.assert_allclose(it1, it0, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(sol1.value(sol1.opti.x), sol0.value(sol0.opti.x), rtol=1e-9, atol=1e-9)
    s0, s1 = sol0.opti.debug.casadi_solver, sol1.opti.debug.casadi_solver
    for name in ("nlp_jac_g", "nlp_hess_l"):
        f0, f1 = s0.get_function(name), s1.get_function(name)
        last = f0.n_out() - 1  # the Jacobian / Hessian is the last output
        assert f0.sparsity_out(last) == f1.sparsity_out(last)
        leaves = {g.name(): g.class_name() for g in f1.find_functions()
                  if g.class_name() not in ("Map", "MXFunction")}
        assert leaves and set(leaves.values()) == {"External"}, leaves
    hess_leaves = {g.name() for g in s1.get_function("nlp_hess_l").find_functions()}
    assert "fwd1_adj1_F" in hess_leaves


def test_same_name_different_libraries_do_not_collide():
    a = ca.SX.sym("a", 2)
    G1 = compile_function(ca.Function("Gsame", [a], [ca.sin(a)]), derivatives="none")
    G2 = compile_function(ca.Function("Gsame", [a], [ca.cos(a)]), derivatives="none")
    assert_close(G1([0.3, 0.4]), np.sin([0.3, 0.4]))
    assert_close(G2([0.3, 0.4]), np.cos([0.3, 0.4]))


def test_quadrotor_model_step_compiles_and_matches():
    dynamics = pytest.importorskip("quadopt.dynamics")
    from quadopt.vehicle import load_vehicle

    model = dynamics.build_model(load_vehicle("fpv250"))
    x, u, h = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("h")
    f = model.f
    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    k4 = f(x + h * k3, u)
    F = ca.Function("Fquad", [x, u, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)], ["x", "u", "h"], ["xn"])
    Fc = compile_function(F, opt_level=OPT)
    assert Fc.class_name() == "External"
    rng = np.random.default_rng(11)
    xh = np.asarray(model.x_hover()).ravel()
    for _ in range(3):
        xv = xh + rng.uniform(-0.3, 0.3, model.nx)
        uv = np.asarray(model.u_hover).ravel() * rng.uniform(0.8, 1.2, model.nu)
        y = F(xv, uv, 0.01)
        assert_close(Fc(xv, uv, 0.01), y)
        for a, b in zip(Fc.jacobian()(xv, uv, 0.01, y), F.jacobian()(xv, uv, 0.01, y)):
            assert_close(a, b)
