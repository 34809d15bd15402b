"""Embedded C export: host builds against the CasADi VM, clean-warning builds, and the cross build
running on an emulated STM32F405 (QEMU netduinoplus2, Cortex-M4F) on >= 100 random inputs."""
import dataclasses
import os
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from quadopt.codegen import firmware as fwm
from quadopt.codegen.embedded import (
    ArgDoc, ExportedFunction, _suffix_float_literals, _void_unused_parameters, export_package,
)

N_CASES = 128
REQUIRE = bool(os.environ.get("QUADOPT_REQUIRE_EMBEDDED"))
_TC = fwm.toolchain()
_CROSS_OK = all(_TC[t] for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.ARM_SIZE, fwm.QEMU))


@pytest.fixture
def cross():
    if not _CROSS_OK:
        missing = [t for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.ARM_SIZE, fwm.QEMU) if not _TC[t]]
        if REQUIRE:
            pytest.fail(f"QUADOPT_REQUIRE_EMBEDDED is set but {missing} are missing")
        pytest.skip(f"embedded toolchain missing: {missing}")


@pytest.fixture
def host_cc():
    if not _TC["gcc"]:
        if REQUIRE:
            pytest.fail("QUADOPT_REQUIRE_EMBEDDED is set but gcc is missing")
        pytest.skip("no host gcc")


# ------------------------------------------------------------------ a small nonlinear test model

STATES = [("x", "m"), ("y", "m"), ("z", "m"), ("u", "m/s"), ("v", "m/s"), ("w", "m/s"), ("phi", "rad"),
          ("theta", "rad"), ("psi", "rad"), ("p", "rad/s"), ("q", "rad/s"), ("r", "rad/s")]


def rigid_body_rk4(mass=0.5, name="rk4_step"):
    """12-state rigid body (Euler 123, NED, thrust along -z_body), one RK4 step, sin/cos/tan inline."""
    x, u, h = ca.SX.sym("x", 12), ca.SX.sym("u", 4), ca.SX.sym("h")
    g, J = 9.81, (2.3e-3, 2.3e-3, 4.0e-3)

    def f(x, u):
        phi, th, psi, p, q, r = x[6], x[7], x[8], x[9], x[10], x[11]
        cph, sph, cth, sth, cps, sps = ca.cos(phi), ca.sin(phi), ca.cos(th), ca.sin(th), ca.cos(psi), ca.sin(psi)
        R = ca.vertcat(ca.horzcat(cth * cps, sph * sth * cps - cph * sps, cph * sth * cps + sph * sps),
                       ca.horzcat(cth * sps, sph * sth * sps + cph * cps, cph * sth * sps - sph * cps),
                       ca.horzcat(-sth, sph * cth, cph * cth))          # body -> NED
        vb, w = x[3:6], x[9:12]
        acc = ca.mtimes(R.T, ca.vertcat(0, 0, g)) + ca.vertcat(0, 0, -u[0] / mass) - ca.cross(w, vb)
        rates = ca.vertcat(p + (q * sph + r * cph) * ca.tan(th), q * cph - r * sph, (q * sph + r * cph) / cth)
        wdot = ca.vertcat(((J[1] - J[2]) * q * r + u[1]) / J[0], ((J[2] - J[0]) * p * r + u[2]) / J[1],
                          ((J[0] - J[1]) * p * q + u[3]) / J[2])
        return ca.vertcat(ca.mtimes(R, vb), acc, rates, wdot)

    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    k4 = f(x + h * k3, u)
    return ca.Function(name, [x, u, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)], ["x", "u", "h"], ["x_next"])


def mixer_fn():
    """A second, small function with a matrix output (column-major flattening) and exp/sqrt/atan2."""
    t = ca.SX.sym("t", 4)
    M = ca.vertcat(ca.horzcat(ca.sum1(t), ca.sqrt(t[0] ** 2 + t[1] ** 2 + 1e-3)),
                   ca.horzcat(ca.atan2(t[2], t[3] + 3), ca.exp(-t[0] * t[1])))
    return ca.Function("mix", [t], [M], ["t"], ["m"])


def exported(mass=0.5):
    x_docs = [(n, u, f"state {n}") for n, u in STATES]
    rk4 = ExportedFunction(
        rigid_body_rk4(mass), "One RK4 step of a 12-state rigid-body quadrotor (test model).",
        [ArgDoc("x", 12, x_docs),
         ArgDoc("u", 4, [("T", "N", "total thrust"), ("l", "N*m", "roll moment"),
                         ("m", "N*m", "pitch moment"), ("n", "N*m", "yaw moment")]),
         ArgDoc("h", 1, [("h", "s", "step length")])],
        [ArgDoc("x_next", 12, [(n, u, f"{m} after one step") for n, u, m in x_docs])])
    mix = ExportedFunction(
        mixer_fn(), "Test function with a 2x2 output.",
        [ArgDoc("t", 4, [(f"t{i}", "N", f"rotor {i} thrust") for i in range(1, 5)])],
        [ArgDoc("m", 4, [("m00", "-", "a"), ("m10", "-", "b"), ("m01", "-", "c"), ("m11", "-", "d")])])
    return [rk4, mix]


def random_inputs(n=N_CASES, seed=1):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2, 2, (n, 12))
    x[:, 6:8] = rng.uniform(-1.2, 1.2, (n, 2))
    x[:, 9:12] = rng.uniform(-5, 5, (n, 3))
    u = np.column_stack([rng.uniform(0, 10, n), rng.uniform(-0.05, 0.05, (n, 3))])
    h = rng.uniform(1e-3, 2e-2, (n, 1))
    t = rng.uniform(0, 2.4, (n, 4))
    return {"rk4_step": [x, u, h], "mix": [t]}


def suites_for(pkg, inputs, symbols=None):
    dtype = np.float32 if pkg.precision == "float" else np.float64
    return [fwm.make_cases(s, inputs[_short(pkg, s)], dtype) for s in (symbols or pkg.symbols)]


def _short(pkg, sym):
    return sym.c_name[len(pkg.package_name) + 1:]


def normwise(a, b):
    return np.max(np.linalg.norm(a - b, axis=1) / np.maximum(np.linalg.norm(b, axis=1), 1e-30))


# ------------------------------------------------------------------ post-processing, validation


def test_float_literals_get_suffix_outside_strings_and_comments():
    code = '/* CasADi 3.8.2, 1.5 */\n#if X < 1.5\na=5.0000000000000000e-01; b=(1./c); d=2e3*x1; s="1.5";\n'
    out = _suffix_float_literals(code)
    assert "a=5.0000000000000000e-01f;" in out and "b=(1.f/c)" in out and "d=2e3f*x1" in out
    assert '"1.5"' in out and "3.8.2, 1.5 */" in out and "#if X < 1.5\n" in out


def test_unused_parameters_are_voided_only_where_unused():
    code = "static int g(const float** arg, float* w, int mem) {\n  return arg[0][0] > 0;\n}\n" \
           "void h(int mem) {\n}\nint k(void) { return 0; }\n"
    out = _void_unused_parameters(code)
    assert "(void)w; (void)mem;" in out and "(void)arg" not in out
    assert "void h(int mem) {\n  (void)mem;" in out


def test_docs_must_match_the_function(tmp_path):
    good = exported()[1]
    bad = dataclasses.replace(good, inputs=[ArgDoc("t", 3, good.inputs[0].elements[:3])])
    with pytest.raises(ValueError, match="size 3"):
        export_package([bad], tmp_path, package_name="p")
    with pytest.raises(ValueError, match="precision"):
        export_package([good], tmp_path, package_name="p", precision="half")


# ------------------------------------------------------------------ host builds


@pytest.fixture(scope="module")
def host_results(tmp_path_factory):
    if not _TC["gcc"]:
        return None
    out = {}
    inputs = random_inputs()
    for prec in ("double", "float"):
        d = tmp_path_factory.mktemp(f"host_{prec}")
        pkg = export_package(exported(), d / "pkg", precision=prec, target="host", package_name="qt")
        suites = suites_for(pkg, inputs)
        exe = fwm.build_harness(pkg, suites, d / "build", platform="host",
                                rtol=1e-12 if prec == "double" else 1e-5, atol=1e-14 if prec == "double" else 1e-6)
        out[prec] = (pkg, suites, fwm.run_harness(exe, platform="host", timeout=30))
    return out


def test_host_double_equals_casadi_vm(host_cc, host_results):
    pkg, suites, res = host_results["double"]
    assert res.exit_code == 0 and res.failures == 0 and res.errors == 0, res.stdout[-500:]
    for s in suites:
        got = res.suites[s["symbol"].c_name].outputs
        assert got.shape == (N_CASES, s["expected"].shape[1])
        assert normwise(got, s["expected"]) < 1e-12


def test_host_float_within_1e5_of_double(host_cc, host_results):
    _, suites_d, res_d = host_results["double"]
    _, suites_f, res_f = host_results["float"]
    assert res_f.exit_code == 0, res_f.stdout[-500:]
    for sd, sf in zip(suites_d, suites_f):
        name = sd["symbol"].c_name
        # against the VM on the (float-rounded) inputs, and against the double build
        assert normwise(res_f.suites[name].outputs, sf["expected"]) < 1e-5
        err_vs_double = normwise(res_f.suites[name].outputs, res_d.suites[name].outputs)
        assert 1e-9 < err_vs_double < 1e-3  # float really is float; inputs differ by float rounding


@pytest.mark.parametrize("prec", ["float", "double"])
def test_host_makefile_builds_clean_with_strict_warnings(host_cc, tmp_path, prec):
    pkg = export_package(exported(), tmp_path / "pkg", precision=prec, target="host", package_name="qt")
    mk = (tmp_path / "pkg" / "Makefile").read_text()
    assert "-Wextra" in mk and "-Werror" in mk and "-Wdouble-promotion" in mk and "-Wno-" not in mk
    p = subprocess.run(["make", "-C", str(pkg.out_dir), "all", "example"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr
    assert (pkg.out_dir / "libqt.a").is_file()
    run = subprocess.run([str(pkg.out_dir / "example" / "main")], capture_output=True, text=True, timeout=10)
    assert run.returncode == 0 and "qt_rk4_step" in run.stdout


# ------------------------------------------------------------------ cross builds, QEMU


@pytest.fixture(scope="module")
def m4f(tmp_path_factory):
    if not _CROSS_OK:
        return None
    d = tmp_path_factory.mktemp("m4f")
    pkg = export_package(exported(), d / "pkg", precision="float", target="stm32f4", package_name="qt")
    suites = suites_for(pkg, random_inputs())
    elf = fwm.build_harness(pkg, suites, d / "build", platform="qemu")
    return d, pkg, suites, elf, fwm.run_harness(elf, platform="qemu", timeout=60)


@pytest.mark.embedded
def test_qemu_m4f_agrees_with_casadi(cross, m4f):
    _, pkg, suites, elf, res = m4f
    assert res.exit_code == 0, (res.exit_code, res.stdout[-800:], res.stderr[-800:])
    assert res.failures == 0 and res.errors == 0
    for s in suites:
        got = res.suites[s["symbol"].c_name]
        assert got.outputs.shape == (N_CASES, s["expected"].shape[1]) and not got.rcs.any()
        assert normwise(got.outputs, s["expected"]) < 1e-5
        assert 0 < got.stack_bytes < 2048  # measured by stack painting on target
    assert fwm.elf_forbidden_symbols(elf) == []  # the whole firmware: no printf, no soft double


@pytest.mark.embedded
def test_qemu_on_target_check_catches_a_wrong_model(cross, m4f, tmp_path):
    _, pkg, _, _, _ = m4f
    sym = pkg.symbol("qt_rk4_step")
    wrong = dataclasses.replace(sym, function=rigid_body_rk4(mass=0.55, name="qt_rk4_step_casadi"))
    suite = fwm.make_cases(wrong, random_inputs(n=N_CASES)["rk4_step"], np.float32)
    res = fwm.run_harness(fwm.build_harness(pkg, [suite], tmp_path, platform="qemu"), timeout=60)
    assert res.exit_code == 1 and res.failures > N_CASES // 2
    assert normwise(res.suites["qt_rk4_step"].outputs, suite["expected"]) > 1e-4


@pytest.mark.embedded
def test_nm_guard_float_export_is_clean_and_double_is_caught(cross, m4f, tmp_path):
    _, pkg, _, _, _ = m4f
    g = fwm.forbidden_symbols(pkg, tmp_path / "f")
    assert g["forbidden"] == [] and g["writable_bytes"] == 0
    assert set(g["undefined"]) <= {"sinf", "cosf", "tanf", "sqrtf", "atan2f", "expf"}
    dpkg = export_package(exported(), tmp_path / "dpkg", precision="double", target="stm32f4", package_name="qd")
    gd = fwm.forbidden_symbols(dpkg, tmp_path / "d")
    assert any(s.startswith("__aeabi_d") for s in gd["forbidden"])


@pytest.mark.embedded
def test_cross_makefile_builds_clean_and_sizes(cross, m4f, tmp_path):
    _, pkg, _, _, _ = m4f
    p = subprocess.run(["make", "-C", str(pkg.out_dir), "all", "example"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "-mfloat-abi=hard" in p.stdout and "-Wno-" not in p.stdout
    sizes = fwm.export_sizes(pkg, tmp_path)
    # the export holds no .data/.bss itself (nm guard test); linked RAM is newlib's: expf's errno
    # wrapper pulls in the 1 KiB reentrancy struct (impure_data)
    assert sizes["ram"] < 2048 and 0 < sizes["flash"] < 64 * 1024
    stack = fwm.stack_usage(pkg, tmp_path)
    assert all(0 < v["bound"] < 2048 for v in stack.values())


def test_harness_sources_are_package_data(monkeypatch):
    import quadopt

    monkeypatch.delenv("QUADOPT_FIRMWARE_DIR", raising=False)
    d = fwm.firmware_dir()
    assert d.resolve() == (Path(quadopt.__file__).parent / "data" / "firmware").resolve()
    assert {p.name for p in d.iterdir()} >= {"main.c", "startup.c", "semihost.c", "host_io.c", "qh_harness.h",
                                             "stm32f405.ld"}


def test_instruction_counter_is_package_data_built_into_the_compile_cache(host_cc):
    import quadopt
    from quadopt.codegen import cache

    src = fwm.plugin_source()
    assert src.resolve().is_relative_to(Path(quadopt.__file__).parent.resolve())  # no outside folder
    lib = fwm.plugin_library()
    before = cache.compile_stats.snapshot()
    assert fwm.plugin_library() == lib and lib.is_file()  # second use: a cache hit, no compile
    assert cache.compile_stats.cache_hits == before.cache_hits + 1
    assert cache.compile_stats.compiles == before.compiles
    assert lib.parent == cache.default_cache_dir()


def test_insn_count_returns_none_without_qemu(monkeypatch, tmp_path):
    monkeypatch.setattr(fwm, "toolchain", lambda: {fwm.ARM_GCC: None, fwm.ARM_NM: None, fwm.QEMU: None})
    pkg = export_package(exported()[1:], tmp_path / "pkg", package_name="qt")
    assert fwm.count_instructions(pkg, "qt_mix", [np.zeros((1, 4))], tmp_path / "b") is None


@pytest.mark.embedded
def test_instruction_counts_are_per_call_and_repeatable(cross, m4f, tmp_path):
    """One emulator run counts every call of a table, one window per call; the same case twice
    costs the same."""
    _, pkg, _, _, _ = m4f
    t = random_inputs(n=5)["mix"]
    counts = fwm.count_instructions_many(pkg, "qt_mix", t, tmp_path / "b")
    assert counts.shape == (5,) and counts.min() > 20
    # atan2f/expf take data-dependent paths; the same case twice gives the same count
    again = fwm.count_instructions_many(pkg, "qt_mix", [np.vstack([t[0][:1], t[0][:1]])], tmp_path / "c")
    assert again[0] == again[1] == counts[0]


# ------------------------------------------------------------------ the real model


def _real_rk4():
    try:
        from quadopt.dynamics import build_model
        from quadopt.integrators import discretise
        from quadopt.vehicle import load_vehicle
    except ImportError as e:  # pragma: no cover - only while the modules are being written
        pytest.skip(f"real model not available: {e}")
    model = build_model(load_vehicle("fpv250"), inputs="thrust")
    F = discretise(model.f, "rk4", 1)
    xs = F.sx_in()
    F = ca.Function("rk4_step", xs, F.call(xs), ["x", "u", "h"], ["x_next"])
    units = dict(STATES)
    ef = ExportedFunction(
        F, "One RK4 step of the FPV250 '+' model (Euler 123, per-rotor thrust inputs).",
        [ArgDoc("x", 12, [(n, units[n], f"state {n}") for n in model.state_names]),
         ArgDoc("u", 4, [(n, u, f"rotor thrust {n}") for n, u in zip(model.input_names, model.input_units)]),
         ArgDoc("h", 1, [("h", "s", "step length")])],
        [ArgDoc("x_next", 12, [(n, units[n], f"state {n} after one step") for n in model.state_names])])
    return model, ef


@pytest.mark.embedded
def test_qemu_real_fpv250_rk4_step(cross, tmp_path):
    model, ef = _real_rk4()
    pkg = export_package([ef], tmp_path / "pkg", precision="float", target="stm32f4", package_name="fpv250")
    rng = np.random.default_rng(7)
    x = np.tile(model.x_hover(), (N_CASES, 1)) + rng.uniform(-1, 1, (N_CASES, 12))
    u = rng.uniform(model.u_lb, model.u_ub, (N_CASES, 4))
    h = rng.uniform(1e-3, 2e-2, (N_CASES, 1))
    suite = fwm.make_cases(pkg.symbol("fpv250_rk4_step"), [x, u, h], np.float32)
    res = fwm.run_harness(fwm.build_harness(pkg, [suite], tmp_path / "b", platform="qemu"), timeout=60)
    assert res.exit_code == 0, res.stdout[-800:]
    assert normwise(res.suites["fpv250_rk4_step"].outputs, suite["expected"]) < 1e-5
    assert fwm.forbidden_symbols(pkg, tmp_path / "nm")["forbidden"] == []


def test_bounded_trig_is_accurate_to_8192_rad_and_finite_beyond(host_cc, tmp_path):
    """The float package's own sin/cos/tan (Cody-Waite reduction, fixed polynomials) against numpy
    in double on the same float inputs: within 3e-7 (sin, cos) and 1e-6 relative (tan) up to 8192 rad,
    finite and in [-1, 1] (sin, cos) far beyond."""
    from quadopt.codegen.embedded import TRIG_ACCURATE_RAD

    a = ca.SX.sym("a", 8)
    f = ca.Function("trig", [a], [ca.vertcat(ca.sin(a), ca.cos(a), ca.tan(a))], ["a"], ["y"])
    ef = ExportedFunction(f, "sin, cos, tan", [ArgDoc("a", 8, [(f"a{i}", "rad", "angle") for i in range(8)])],
                          [ArgDoc("y", 24, [(f"y{i}", "-", "value") for i in range(24)])])
    pkg = export_package([ef], tmp_path / "pkg", precision="float", target="host", package_name="qt")
    rng = np.random.default_rng(0)
    n = 500
    x = np.concatenate([rng.uniform(-7, 7, (n // 2, 8)),
                        rng.choice([-1, 1], (n // 2, 8)) * 10 ** rng.uniform(-40, np.log10(TRIG_ACCURATE_RAD), (n // 2, 8))])
    x = x.astype(np.float32).astype(float)
    far = rng.choice([-1, 1], (50, 8)) * 10 ** rng.uniform(4, 38, (50, 8))
    suite = fwm.make_cases(pkg.symbol("qt_trig"), [np.vstack([x, far])], np.float32)
    res = fwm.run_harness(fwm.build_harness(pkg, [suite], tmp_path / "b", platform="host", rtol=1e30, atol=1e30),
                          platform="host")
    y = res.suites["qt_trig"].outputs
    s, c, t = y[:n, :8], y[:n, 8:16], y[:n, 16:]
    assert np.max(np.abs(s - np.sin(x))) < 3e-7 and np.max(np.abs(c - np.cos(x))) < 3e-7
    ok = np.abs(np.cos(x)) > 0.1
    assert np.max(np.abs(t - np.tan(x))[ok] / np.abs(np.tan(x))[ok].clip(1e-30)) < 1e-6
    beyond = y[n:, :16]
    assert np.all(np.isfinite(beyond)) and np.all(np.abs(beyond) <= 1.0)
