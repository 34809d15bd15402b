"""The model export (`quadopt.export`, `quadopt export-c`): the FPV250 package built with the commands its
README gives, checked against references built here from the library (not from the export), on the
host in double and float and cross-compiled on an emulated STM32F405 (QEMU netduinoplus2, M4F).

Each package is exported and built once per session (session fixtures)."""
import dataclasses
import re
import subprocess

import casadi as ca
import numpy as np
import pytest

from quadopt import propulsion
from quadopt.cli import main as cli_main
from quadopt.codegen import firmware as fwm
from quadopt.codegen.embedded import ArgDoc, ExportedFunction
from quadopt.dynamics import build_model
from quadopt.export import export_model
from quadopt.integrators import discretise
from quadopt.vehicle import load_vehicle
from toolchain_gate import need

N = 128
SUBSTEPS = 1
CROSS_TOOLS = (fwm.ARM_GCC, fwm.ARM_NM, fwm.ARM_SIZE, fwm.QEMU)
FUNCTIONS = ("rhs", "rk4_step", "mixer", "pwm_to_thrust", "control_law")


def _need(tools):
    need(*tools)


# ------------------------------------------------------------------ references and inputs


def references(vehicle, substeps=SUBSTEPS):
    """What each exported function must compute, built from the library here (not by quadopt.export)."""
    model = build_model(vehicle, "euler123", "thrust")
    pwm = ca.SX.sym("pwm", vehicle.n_rotors)
    clamped = ca.fmin(ca.fmax(pwm, vehicle.pwm_min_us), vehicle.pwm_max_us)
    x, xr, ur = ca.SX.sym("x", 12), ca.SX.sym("xr", 12), ca.SX.sym("ur", 4)
    return {
        "rhs": model.f,
        "rk4_step": discretise(model.f, "rk4", substeps),
        "mixer": propulsion.allocation_function(vehicle),
        "pwm_to_thrust": ca.Function("p2t", [pwm], [propulsion.pwm_to_thrust(vehicle, clamped)]),
        "control_law": ca.Function("pass", [x, xr, ur], [ur]),  # the documented default: u = u_ref
    }


def random_inputs(vehicle, n=N, seed=11):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-5, 5, (n, 3)), rng.uniform(-3, 3, (n, 3)), rng.uniform(-1.2, 1.2, (n, 2)),
                         rng.uniform(-np.pi, np.pi, n), rng.uniform(-4, 4, (n, 3))])
    u = rng.uniform(vehicle.thrust_min_N, vehicle.thrust_max_N, (n, 4))
    h = rng.uniform(1e-3, 1e-2, (n, 1))
    t_max = vehicle.thrust_max_N
    # wrenches reaching beyond what the rotors can give, so saturation is hit on many cases
    w = np.column_stack([rng.uniform(0, 1.2 * 4 * t_max, n), rng.uniform(-0.3, 0.3, (n, 2)),
                         rng.uniform(-0.06, 0.06, n)])
    w[: n // 4, 1:] *= 0.05  # and a quarter close to hover, mostly unsaturated
    w[: n // 4, 0] = rng.uniform(1.0, 3 * t_max, n // 4)
    pwm = rng.uniform(vehicle.pwm_min_us - 100, vehicle.pwm_max_us + 100, (n, 4))
    xr = x + rng.normal(0, 0.3, (n, 12))
    ur = w
    return {"rhs": [x, u], "rk4_step": [x, u, h], "mixer": [w], "pwm_to_thrust": [pwm], "control_law": [x, xr, ur]}


def suites_for(pkg, inputs, refs):
    dtype = np.float32 if pkg.precision == "float" else np.float64
    out = []
    for name in FUNCTIONS:
        sym = pkg.symbol(f"{pkg.package_name}_{name}")
        out.append(fwm.make_cases(dataclasses.replace(sym, function=refs[name]), inputs[name], dtype))
    return out


def per_output_normwise(pkg, name, got, expected):
    """Largest normwise relative error over cases, for each output argument of function `name`."""
    sym = pkg.symbol(f"{pkg.package_name}_{name}")
    errs, off = {}, 0
    for d in sym.outputs:
        g, e = got[:, off:off + d.size], expected[:, off:off + d.size]
        errs[d.name] = float(np.max(np.linalg.norm(g - e, axis=1) / np.maximum(np.linalg.norm(e, axis=1), 1e-30)))
        off += d.size
    return errs


# ------------------------------------------------------------------ export + README build, once


def readme_build_commands(readme: str) -> list:
    """Shell lines of the code blocks in the README's '## Build' section."""
    section = readme.split("## Build", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)```", section, re.S)
    return [ln for b in blocks for ln in b.splitlines() if ln.strip()]


def _export_and_build(tmp_path_factory, target, precision):
    tools = ["gcc"] if target == "host" else [*CROSS_TOOLS]
    _need(tools)
    d = tmp_path_factory.mktemp(f"export_{target}_{precision or 'default'}")
    pkg = export_model(load_vehicle("fpv250"), d / "fpv250_c", target=target, precision=precision,
                       substeps=SUBSTEPS, measure_cost=False)  # the cost: test_export_flight.py
    cmds = readme_build_commands((pkg.out_dir / "README.md").read_text())
    log = []
    for cmd in cmds:
        p = subprocess.run(cmd, shell=True, cwd=pkg.out_dir, capture_output=True, text=True, timeout=180)
        assert p.returncode == 0, f"README command failed: {cmd}\n{p.stdout}\n{p.stderr}"
        log.append(p.stdout + p.stderr)
    return {"pkg": pkg, "dir": d, "commands": cmds, "log": "\n".join(log),
            "lib": pkg.out_dir / f"lib{pkg.package_name}.a"}


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle("fpv250")


@pytest.fixture(scope="session")
def inputs(vehicle):
    return random_inputs(vehicle)


@pytest.fixture(scope="session")
def refs(vehicle):
    return references(vehicle)


@pytest.fixture(scope="session")
def host_double(tmp_path_factory):
    return _export_and_build(tmp_path_factory, "host", "double")


@pytest.fixture(scope="session")
def host_float(tmp_path_factory):
    return _export_and_build(tmp_path_factory, "host", "float")


@pytest.fixture(scope="session")
def stm32(tmp_path_factory):
    return _export_and_build(tmp_path_factory, "stm32f4", None)  # the target's default precision


def _run_harness(built, inputs, refs, platform, rtol, atol):
    suites = suites_for(built["pkg"], inputs, refs)
    exe = fwm.build_harness(built["pkg"], suites, built["dir"] / f"harness_{platform}", platform=platform,
                            rtol=rtol, atol=atol, library=built["lib"])
    return suites, exe, fwm.run_harness(exe, platform=platform, timeout=120)


@pytest.fixture(scope="session")
def host_double_run(host_double, inputs, refs):
    return _run_harness(host_double, inputs, refs, "host", 1e-12, 1e-14)


@pytest.fixture(scope="session")
def host_float_run(host_float, inputs, refs):
    return _run_harness(host_float, inputs, refs, "host", 1e-5, 1e-6)


@pytest.fixture(scope="session")
def qemu_run(stm32, inputs, refs):
    return _run_harness(stm32, inputs, refs, "qemu", 1e-5, 1e-6)


# ------------------------------------------------------------------ the package itself


def test_readme_build_is_the_makefile_with_strict_flags(host_double):
    assert host_double["commands"][:2] == ["make            # -> libfpv250.a", "make example    # example/main"]
    assert host_double["lib"].is_file()
    mk = (host_double["pkg"].out_dir / "Makefile").read_text()
    for flag in ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wdouble-promotion", "-Werror"):
        assert flag in mk
    assert "-Wno-" not in mk and "-Wno-" not in host_double["log"]


@pytest.mark.parametrize("which", ["host_double", "host_float"])
def test_example_holds_hover_through_control_law_mixer_and_step(which, request):
    """example/main.c runs the default law (u = hover wrench) -> mixer -> RK4 for 1 s: it must stay put."""
    built = request.getfixturevalue(which)
    run = subprocess.run([str(built["pkg"].out_dir / "example" / "main")], capture_output=True, text=True, timeout=10)
    assert run.returncode == 0, run.stderr
    m = re.search(r"x = (\S+) m, y = (\S+) m, z = (\S+) m \(NED\); pwm1 = (\S+) us", run.stdout)
    pos, pwm1 = np.array([float(v) for v in m.groups()[:3]]), float(m.group(4))
    assert np.all(np.abs(pos) < (1e-9 if which == "host_double" else 1e-3)), run.stdout
    v = load_vehicle("fpv250")
    assert pwm1 == pytest.approx(float(propulsion.thrust_to_pwm(v, v.weight_N / 4)), rel=1e-5)


def test_headers_document_every_element_with_units_and_frames(host_double):
    pkg = host_double["pkg"]
    step = (pkg.out_dir / "include" / "fpv250_rk4_step.h").read_text()
    model = build_model(load_vehicle("fpv250"), "euler123", "thrust")
    units = ["m"] * 3 + ["m/s"] * 3 + ["rad"] * 3 + ["rad/s"] * 3
    for i, (name, unit) in enumerate(zip(model.state_names, units)):
        assert re.search(rf"\[{i:2d}\] {name}\s+\[{re.escape(unit)}\]", step), name
    assert "NED" in step and "front-right-down" in step and "1 equal RK4 substep" in step
    assert "#define FPV250_RK4_STEP_X_SIZE 12" in step and "#define FPV250_RK4_STEP_X_THETA_IDX 7" in step
    mixer = (pkg.out_dir / "include" / "fpv250_mixer.h").read_text()
    assert re.search(r"\[ 1\] l\s+\[N\*m\]\s+roll moment about body x", mixer)
    assert re.search(r"\[ 3\] pwm4\s+\[us\]", mixer)
    law = (pkg.out_dir / "include" / "fpv250_control_law.h").read_text()
    assert "u = u_ref" in law and "int fpv250_control_law(const double x[12], const double x_ref[12]," in law


# ------------------------------------------------------------------ host


def test_host_double_equals_casadi_vm(host_double_run, host_double):
    suites, _, res = host_double_run
    assert res.exit_code == 0 and res.failures == 0 and res.errors == 0, res.stdout[-800:]
    for s, name in zip(suites, FUNCTIONS):
        got = res.suites[f"fpv250_{name}"]
        assert got.real_bytes == 8 and got.outputs.shape == (N, s["expected"].shape[1])
        errs = per_output_normwise(host_double["pkg"], name, got.outputs, s["expected"])
        assert max(errs.values()) < 1e-12, (name, errs)


def test_host_float_within_1e5_of_double(host_float_run, host_double_run, host_float):
    suites_f, _, res_f = host_float_run
    _, _, res_d = host_double_run
    assert res_f.exit_code == 0 and res_f.failures == 0, res_f.stdout[-800:]
    for s, name in zip(suites_f, FUNCTIONS):
        got = res_f.suites[f"fpv250_{name}"]
        assert got.real_bytes == 4
        errs = per_output_normwise(host_float["pkg"], name, got.outputs, s["expected"])
        assert max(errs.values()) < 1e-5, (name, errs)
        if name != "control_law":  # a copy is exact; everything else really is float arithmetic
            vs_double = per_output_normwise(host_float["pkg"], name, got.outputs, res_d.suites[f"fpv250_{name}"].outputs)
            assert 1e-10 < max(vs_double.values()) < 1e-4, (name, vs_double)


# ------------------------------------------------------------------ the emulated STM32F405


@pytest.mark.embedded
def test_qemu_step_and_mixer_agree_with_python(qemu_run, stm32, vehicle):
    suites, elf, res = qemu_run
    assert stm32["pkg"].precision == "float"
    assert res.exit_code == 0 and res.failures == 0 and res.errors == 0, (res.exit_code, res.stdout[-800:], res.stderr[-800:])
    for s, name in zip(suites, FUNCTIONS):
        got = res.suites[f"fpv250_{name}"]
        assert got.real_bytes == 4, "the STM32 export must be single precision"
        assert got.outputs.shape == (N, s["expected"].shape[1])
        assert set(got.rcs) <= ({0, 1} if name == "mixer" else {0}), (name, set(got.rcs))  # OK or SATURATED
        errs = per_output_normwise(stm32["pkg"], name, got.outputs, s["expected"])
        assert max(errs.values()) < 1e-5, (name, errs)
        assert 0 <= got.stack_bytes < 1024, (name, got.stack_bytes)  # painted stack, libm included
        assert got.stack_bytes > 0 or name == "control_law"  # (a copy may fit in the unpainted 32 bytes)
    # the mixer on target: saturation hit on some cases, and where not saturated it inverts the mixer
    thrust = res.suites["fpv250_mixer"].outputs[:, :4]
    wrench = suites[2]["inputs"][0]
    at_limit = np.isclose(thrust, vehicle.thrust_min_N, atol=1e-6) | np.isclose(thrust, vehicle.thrust_max_N, rtol=1e-6)
    saturated = at_limit.any(axis=1)
    assert 10 < saturated.sum() < N - 10
    # the status says so, case by case: 1 (SATURATED) exactly where a rotor is at a limit
    np.testing.assert_array_equal(res.suites["fpv250_mixer"].rcs, saturated.astype(int))
    assert np.all(thrust >= vehicle.thrust_min_N) and np.all(thrust <= vehicle.thrust_max_N * (1 + 1e-6))
    M = propulsion.mixer_matrix(vehicle)
    free = ~saturated
    np.testing.assert_allclose((M @ thrust[free].T).T, wrench[free], rtol=1e-4, atol=2e-5)
    assert fwm.elf_forbidden_symbols(elf) == []  # the whole firmware: no printf, malloc or soft double


@pytest.mark.embedded
def test_qemu_check_fails_for_a_wrong_model(stm32, inputs, tmp_path):
    """The same firmware, expecting a slightly different vehicle (5 % heavier, 5 % longer arms): the
    on-target check must fail most cases of the step and of the mixer."""
    v = load_vehicle("fpv250")
    wrong = dataclasses.replace(v, mass_kg=v.mass_kg * 1.05, rotors=tuple(
        dataclasses.replace(r, position_m=tuple(1.05 * c for c in r.position_m)) for r in v.rotors))
    suites = [s for s in suites_for(stm32["pkg"], inputs, references(wrong))
              if s["symbol"].c_name in ("fpv250_rk4_step", "fpv250_mixer")]
    res = fwm.run_harness(fwm.build_harness(stm32["pkg"], suites, tmp_path, platform="qemu", library=stm32["lib"]),
                          timeout=120)
    assert res.exit_code == 1 and res.failures > N, (res.failures, res.stdout[-400:])


@pytest.mark.embedded
def test_nm_guards_and_sizes(stm32, tmp_path):
    pkg = stm32["pkg"]
    g = fwm.forbidden_symbols(pkg, tmp_path / "nm")
    assert g["forbidden"] == [] and g["writable_bytes"] == 0
    assert set(g["undefined"]) <= {"sinf", "cosf", "tanf", "sqrtf", "fminf", "fmaxf"}, g["undefined"]
    lib_syms = subprocess.run([fwm.ARM_NM, "-u", str(stm32["lib"])], capture_output=True, text=True).stdout
    assert not [s for s in lib_syms.split() if fwm.FORBIDDEN.match(s)]  # the README-built archive too
    sizes = fwm.export_sizes(pkg, tmp_path / "size")
    assert 0 < sizes["flash"] < 16 * 1024 and sizes["ram"] == 0, sizes
    assert fwm.elf_forbidden_symbols(sizes["elf"]) == []  # libm as linked: no soft double, no heap
    stack = fwm.stack_usage(pkg, tmp_path / "stack")
    assert all(0 < v["bound"] < 1024 for v in stack.values()), stack


@pytest.mark.embedded
def test_double_export_for_stm32_is_caught(tmp_path):
    _need(CROSS_TOOLS)
    pkg = export_model("fpv250", tmp_path / "d", target="stm32f4", precision="double")
    forbidden = fwm.forbidden_symbols(pkg, tmp_path / "nm")["forbidden"]
    assert any(s.startswith("__aeabi_d") for s in forbidden), forbidden


# ------------------------------------------------------------------ API and CLI (no compiler needed)


def test_plugged_control_law_is_exported_and_checked(tmp_path):
    x, xr, ur = ca.SX.sym("x", 12), ca.SX.sym("xr", 12), ca.SX.sym("ur", 4)
    K = np.arange(48.0).reshape(4, 12) * 1e-3
    law = ca.Function("lqr", [x, xr, ur], [ur + ca.mtimes(ca.DM(K), xr - x)])
    pkg = export_model("fpv250", tmp_path / "p", target="host", control_law=law)
    sym = pkg.symbol("fpv250_control_law")
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(size=12), rng.normal(size=12), rng.normal(size=4)
    np.testing.assert_allclose(np.array(sym.function(a, b, c)).ravel(), c + K @ (b - a), rtol=1e-14)
    assert "'lqr'" in (pkg.out_dir / "include" / "fpv250_control_law.h").read_text()
    with pytest.raises(ValueError, match="must be"):
        export_model("fpv250", tmp_path / "q", target="host", control_law=ca.Function("bad", [x], [x[:4]]))
    # a law with its own signature and docs (e.g. the gain as an input)
    k = ca.SX.sym("k", 48)
    custom = ExportedFunction(
        ca.Function("any", [x, k], [ca.mtimes(ca.reshape(k, 4, 12), x)]), "u = K x with K an input.",
        [ArgDoc("x", 12, [(f"x{i}", "-", "state") for i in range(12)]),
         ArgDoc("gain", 48, [(f"k{i}", "-", "gain, column-major") for i in range(48)])],
        [ArgDoc("u", 4, [(f"u{i}", "N", "wrench") for i in range(4)])])
    pkg = export_model("fpv250", tmp_path / "r", target="host", control_law=custom)
    assert pkg.symbol("fpv250_control_law").function.name_in() == ["x", "gain"]


def test_substeps_are_fixed_at_export(tmp_path, vehicle):
    pkg = export_model(vehicle, tmp_path / "p", target="host", substeps=4)
    F = pkg.symbol("fpv250_rk4_step").function
    ref4, ref1 = discretise(build_model(vehicle).f, "rk4", 4), discretise(build_model(vehicle).f, "rk4", 1)
    x, u = np.r_[np.zeros(6), 0.5, -0.4, 0.3, 2.0, -1.0, 0.5], np.array([0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(F(x, u, 0.05), ref4(x, u, 0.05), rtol=1e-14, atol=1e-15)
    assert np.max(np.abs(np.array(F(x, u, 0.05) - ref1(x, u, 0.05)))) > 1e-6
    assert "4 equal RK4 substep" in (pkg.out_dir / "include" / "fpv250_rk4_step.h").read_text()


def test_cli_export_c_writes_the_package(tmp_path, capsys):
    out = tmp_path / "fpv250_c"
    assert cli_main(["export-c", "--model", "fpv250", "--target", "stm32f4", "--out", str(out), "--substeps", "2",
                     "--no-cost"]) == 0
    text = capsys.readouterr().out
    assert "make -C" in text and "src/fpv250_casadi.c" in text and "include/fpv250_mixer.h" in text
    umbrella = (out / "include" / "fpv250.h").read_text()
    assert "FPV250_PRECISION_FLOAT" in umbrella and "sinf" in (out / "src" / "fpv250_math.h").read_text()
    assert "2 equal RK4 substep" in (out / "include" / "fpv250_rk4_step.h").read_text()
    assert "Not measured at export" in (out / "README.md").read_text()
    assert cli_main(["export-c", "--model", "fpv250", "--out", str(tmp_path / "q"), "--attitude", "quaternion",
                     "--parameters", "runtime", "--no-cost"]) == 0
    q_step = (tmp_path / "q" / "include" / "fpv250_rk4_step.h").read_text()
    assert "renormalised" in q_step and "const fpv250_params_t *params" in q_step and "[ 6] qw" in q_step
    assert cli_main(["export-c", "--model", "fpv250", "--target", "host", "--out", str(tmp_path / "h")]) == 0
    assert "FPV250_PRECISION_DOUBLE" in (tmp_path / "h" / "include" / "fpv250.h").read_text()


def test_cli_export_c_unknown_model_exits_2(tmp_path, capsys):
    assert cli_main(["export-c", "--model", "nope", "--target", "host", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: unknown vehicle 'nope'") and err.count("\n") == 1 and "fpv250" in err
    assert not (tmp_path / "x").exists()
    assert cli_main(["export-c", "--model", "fpv250", "--out", str(tmp_path / "y"), "--substeps", "0"]) == 2


def test_bench_registers_the_codegen_benchmarks(capsys):
    assert cli_main(["bench", "--list"]) == 0
    listed = capsys.readouterr().out
    assert "host-sim" in listed and "stm32" in listed


@pytest.mark.parametrize("target, precision", [("host", "double"), ("host", "float"), ("stm32f4", "float")])
def test_documented_work_struct_sizes_are_what_the_compiler_lays_out(tmp_path, target, precision):
    """The README's work-struct sizes (`ExportedFunction.work_bytes`) against the compiler's own
    sizeof, checked at compile time with _Static_assert for the target's pointer and real sizes."""
    import ctypes

    from quadopt.codegen.embedded import compile_flags
    cc = "gcc" if target == "host" else fwm.ARM_GCC
    _need([cc])
    pkg = export_model("fpv250", tmp_path / "pkg", target=target, precision=precision, measure_cost=False)
    pointer = ctypes.sizeof(ctypes.c_void_p) if target == "host" else 4
    real = 4 if precision == "float" else 8
    lines = [f'#include "{pkg.package_name}.h"']
    for s in pkg.symbols:
        n = s.work_bytes(pointer, real)
        lines.append(f'_Static_assert(sizeof({s.c_name}_work_t) == {n}, "{s.c_name}: documented {n} bytes");')
        assert f"{n} bytes on" in (tmp_path / "pkg" / "README.md").read_text()
    src = tmp_path / "sizes.c"
    src.write_text("\n".join(lines) + "\n")
    flags = [f for f in compile_flags(precision, target) if f != "-Werror"]
    r = subprocess.run([cc, *flags, "-fsyntax-only", "-I", str(tmp_path / "pkg" / "include"),
                        "-I", str(tmp_path / "pkg" / "src"), str(src)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


# ------------------------------------------------------------------ the exported functions (no compiler needed)
#
# The C of each function is generated from the casadi Function of its ExportedFunction, so these
# evaluate that Function against the library's model and the seed's rotor formulas, written out
# here; the compiled code is checked against the same references above (host, QEMU).

IDLE_RPM = 3000.0  # an ESC that idles (both shipped files idle at 0 rpm, where idle thrust is 0)


def _idle_vehicle():
    v = load_vehicle("fpv250")
    k = propulsion.thrust_coeff_N_per_rpm2(v)
    return dataclasses.replace(v, rpm_at_pwm_min=IDLE_RPM, thrust_min_N=k * IDLE_RPM**2)


def _rotor_maps(v, k=None):
    """The seed's rotor chain written out: T = k rpm^2 (eq. 2.38), rpm linear in pwm from the idle rpm
    at pwm_min to the rpm of thrust_max at pwm_max, omega = rpm 2 pi / 60."""
    k_file = propulsion.thrust_coeff_N_per_rpm2(v)
    k = k_file if k is None else k
    slope = (np.sqrt(v.thrust_max_N / k_file) - v.rpm_at_pwm_min) / (v.pwm_max_us - v.pwm_min_us)
    rpm_of_pwm = lambda pwm: v.rpm_at_pwm_min + slope * (np.clip(pwm, v.pwm_min_us, v.pwm_max_us) - v.pwm_min_us)  # noqa: E731
    pwm_of_thrust = lambda t: v.pwm_min_us + (np.sqrt(t / k) - v.rpm_at_pwm_min) / slope  # noqa: E731
    omega_sq = lambda t: (np.sqrt(t / k) * 2 * np.pi / 60) ** 2  # noqa: E731
    return rpm_of_pwm, pwm_of_thrust, omega_sq


def _random_state(model, rng):
    x = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3), np.zeros(model.nx - 9), rng.uniform(-2, 2, 3)]
    if model.attitude == "quaternion":
        q = rng.normal(size=4)
        x[6:10] = q / np.linalg.norm(q)
    else:
        x[6:9] = rng.uniform(-1, 1, 3)
    return x


def _fns(vehicle, **kw):
    from quadopt.export import model_functions
    return {f.function.name(): f for f in model_functions(vehicle, **kw)}


def _ev(fn, *args):
    return [np.asarray(o, float).ravel() for o in fn(*args)] if fn.n_out() > 1 else np.asarray(fn(*args), float).ravel()


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_exported_functions_compute_the_model_and_the_rotor_chain(attitude):
    v = _idle_vehicle()
    fns = _fns(v, attitude=attitude, substeps=3)
    assert list(fns) == ["rhs", "rk4_step", "mixer", "pwm_to_thrust", "control_law"]
    model = build_model(v, attitude, "thrust")
    rng = np.random.default_rng(3)
    step_ref = discretise(model.f, "rk4", 3)
    rpm_of_pwm, pwm_of_thrust, omega_sq = _rotor_maps(v)
    k = propulsion.thrust_coeff_N_per_rpm2(v)
    A = np.linalg.pinv(propulsion.mixer_matrix(v))
    for _ in range(4):
        x, u = _random_state(model, rng), rng.uniform(v.thrust_min_N, v.thrust_max_N, 4)
        np.testing.assert_allclose(_ev(fns["rhs"].function, x, u), _ev(model.f, x, u), rtol=1e-12, atol=1e-12)
        want = _ev(step_ref, x, u, 0.01)
        if attitude == "quaternion":  # renormalised inside the step; a drifted input comes back unit too
            want[6:10] /= np.linalg.norm(want[6:10])
            x_long = x.copy()
            x_long[6:10] *= 1.25
            q = _ev(fns["rk4_step"].function, x_long, u, 0.01)[6:10]
            assert abs(np.linalg.norm(q) - 1) < 1e-14
        np.testing.assert_allclose(_ev(fns["rk4_step"].function, x, u, 0.01), want, rtol=1e-12, atol=1e-12)
        # the mixer: pseudo-inverse of the mixer, clipped to the rotor limits, then omega^2 and pwm
        w = np.r_[rng.uniform(0, 12), rng.uniform(-0.4, 0.4, 2), rng.uniform(-0.05, 0.05)]
        thrust, om2, pwm = _ev(fns["mixer"].function, w)
        t_want = np.clip(A @ w, v.thrust_min_N, v.thrust_max_N)
        np.testing.assert_allclose(thrust, t_want, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(om2, omega_sq(t_want), rtol=1e-10)
        np.testing.assert_allclose(pwm, pwm_of_thrust(t_want), rtol=1e-10)
        # pwm -> thrust: the pulse clamped to the ESC range, then the rpm map and eq. 2.38
        pulses = rng.uniform(v.pwm_min_us - 300, v.pwm_max_us + 300, 4)
        np.testing.assert_allclose(_ev(fns["pwm_to_thrust"].function, pulses), k * rpm_of_pwm(pulses) ** 2, rtol=1e-12)
        # the default law passes u_ref through, whatever x and x_ref
        u_ref = rng.normal(size=4)
        np.testing.assert_array_equal(_ev(fns["control_law"].function, x, x + 1, u_ref), u_ref)
    saturating = np.array([40.0, 0.0, 0.0, 0.0])  # beyond 4 thrust_max: every rotor at its limit
    assert np.allclose(_ev(fns["mixer"].function, saturating)[0], v.thrust_max_N, rtol=1e-14)
    # the C signatures: argument names in the model's order
    assert [fns[n].function.name_in() for n in fns] == [
        ["x", "u"], ["x", "u", "h"], ["wrench"], ["pwm_us"], ["x", "x_ref", "u_ref"]]
    assert [fns[n].function.name_out() for n in fns] == [
        ["xdot"], ["x_next"], ["thrust_N", "omega_sq", "pwm_us"], ["thrust_N"], ["u"]]


def test_thrust_control_input_makes_the_law_a_per_rotor_thrust():
    v = load_vehicle("fpv250")
    fns = _fns(v, control_input="thrust")
    law = fns["control_law"]
    assert [d.size for d in law.inputs] == [12, 12, 4] and law.outputs[0].size == 4
    assert [e[0] for e in law.outputs[0].elements] == ["thrust1", "thrust2", "thrust3", "thrust4"]
    assert all(e[1] == "N" for e in law.outputs[0].elements)
    np.testing.assert_allclose(law.guard.safe["u"], [v.weight_N / 4] * 4, rtol=1e-12)
    assert "per-rotor thrust" in law.doc and "0.833565" in law.doc  # 0.340 kg * g / 4 N
    with pytest.raises(ValueError, match=r"u_ref\[4\]\) -> u\[4\] \(per-rotor thrust\)"):
        y = ca.SX.sym("x", 12)
        _fns(v, control_input="thrust", control_law=ca.Function("bad", [y], [y[:4]]))


def test_runtime_parameters_are_those_of_the_retuned_vehicle():
    """rhs, step, mixer and pwm_to_thrust with the params struct of another vehicle compute that
    vehicle's model and rotor chain (mass, inertia, torque ratio and thrust coefficient), and its
    default is the file's."""
    v = _idle_vehicle()
    fns = _fns(v, parameters="runtime", package_name="quad")
    k = propulsion.thrust_coeff_N_per_rpm2(v)
    new_I = np.diag([4e-4, 3.5e-4, 7e-4])
    new = dataclasses.replace(v, mass_kg=0.42, inertia_kg_m2=new_I, torque_to_thrust_m=0.02,
                              thrust_coeff_N_per_rpm2=1.3 * k)
    p = np.array([0.42, 4e-4, 3.5e-4, 7e-4, 0.02, 1.3 * k])
    par = fns["rhs"].inputs[-1]
    assert (par.name, par.size, par.struct) == ("params", 6, "quad_params_t")
    np.testing.assert_allclose(par.default, [v.mass_kg, *np.diag(v.inertia_kg_m2), v.torque_to_thrust_m, k], rtol=1e-15)
    assert [e[0] for e in par.elements] == ["mass_kg", "Ixx_kg_m2", "Iyy_kg_m2", "Izz_kg_m2", "torque_to_thrust_m",
                                            "thrust_coeff_N_per_rpm2"]
    assert [e[1] for e in par.elements] == ["kg", "kg*m^2", "kg*m^2", "kg*m^2", "m", "N/rpm^2"]
    assert [e[2] for e in par.elements] == ["vehicle mass", "inertia about body x", "inertia about body y",
                                            "inertia about body z", "rotor drag torque / thrust (yaw moment coefficient)",
                                            "static thrust coefficient, T = k rpm^2"]
    for name in ("rhs", "rk4_step", "mixer", "pwm_to_thrust"):
        assert fns[name].function.name_in()[-1] == "params" and fns[name].inputs[-1] is not None
    assert fns["control_law"].function.name_in() == ["x", "x_ref", "u_ref"]
    ref = build_model(new, "euler123", "thrust")
    rng = np.random.default_rng(5)
    x, u = _random_state(ref, rng), rng.uniform(0.5, 2.0, 4)
    np.testing.assert_allclose(_ev(fns["rhs"].function, x, u, p), _ev(ref.f, x, u), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(_ev(fns["rk4_step"].function, x, u, 0.01, p),
                               _ev(discretise(ref.f, "rk4", 1), x, u, 0.01), rtol=1e-12, atol=1e-12)
    # the mixer with the new torque ratio and thrust coefficient; the ESC's pwm -> rpm map stays the file's
    w = np.array([3.0, 0.02, -0.03, 0.01])
    thrust, om2, pwm = _ev(fns["mixer"].function, w, p)
    t_want = np.clip(np.linalg.pinv(propulsion.mixer_matrix(new)) @ w, v.thrust_min_N, v.thrust_max_N)
    rpm_of_pwm, _, omega_sq = _rotor_maps(v, 1.3 * k)
    np.testing.assert_allclose(thrust, t_want, rtol=1e-12)
    np.testing.assert_allclose(om2, omega_sq(t_want), rtol=1e-10)
    np.testing.assert_allclose(rpm_of_pwm(pwm), np.sqrt(t_want / (1.3 * k)), rtol=1e-10)
    pulses = np.array([900.0, 1200.0, 1700.0, 2100.0])
    np.testing.assert_allclose(_ev(fns["pwm_to_thrust"].function, pulses, p), 1.3 * k * rpm_of_pwm(pulses) ** 2,
                               rtol=1e-12)


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_guards_give_the_physical_safe_outputs(attitude):
    """The safe output of each function: the trim for the step, every motor at pwm_min for the
    mixer (the idle thrust T = k rpm_idle^2 and its omega^2), the hover command for the law."""
    from quadopt.export import SINGULAR_COS
    v = _idle_vehicle()
    fns = _fns(v, attitude=attitude, h_max=0.02)
    model = build_model(v, attitude, "thrust")
    k = propulsion.thrust_coeff_N_per_rpm2(v)
    idle = k * IDLE_RPM**2
    theta = (("x", 7),) if attitude == "euler123" else ()
    rhs, step, mixer, p2t, law = (fns[n].guard for n in fns)
    assert rhs.singular == theta and rhs.singular_margin == SINGULAR_COS and rhs.safe == {}
    assert step.singular == ((theta + (("x_next", 7),)) if theta else ())
    assert step.step == ("h", 0.02) and step.hold == {"x_next": "x"}
    np.testing.assert_array_equal(step.safe["x_next"], model.x_hover())
    assert mixer.saturation == ("thrust_N", v.thrust_min_N, v.thrust_max_N)
    np.testing.assert_allclose(mixer.safe["thrust_N"], [idle] * 4, rtol=1e-12)
    np.testing.assert_allclose(mixer.safe["omega_sq"], [(IDLE_RPM * 2 * np.pi / 60) ** 2] * 4, rtol=1e-12)
    assert mixer.safe["pwm_us"] == [v.pwm_min_us] * 4
    np.testing.assert_allclose(p2t.safe["thrust_N"], [idle] * 4, rtol=1e-12)
    assert law.hold == {"u": "u_ref"} and law.safe["u"][0] == pytest.approx(v.weight_N, rel=1e-12)
    assert law.safe["u"][1:] == [0.0, 0.0, 0.0]  # the pseudo-inverse's 1e-17 N*m of hover moment, cleaned
    assert f"{idle:.6g} N" in mixer.doc and f"{v.pwm_min_us:g} us" in mixer.doc and f"{idle:.6g} N" in p2t.doc
    sing = "Status SINGULAR when |cos(theta)| < 0.01 (theta within 0.57 deg of +-90 deg)"
    assert (sing in fns["rhs"].doc) == (sing in fns["rk4_step"].doc) == (attitude == "euler123")
    assert ("renormalised" in fns["rk4_step"].doc) == (attitude == "quaternion")


def test_element_docs_name_units_and_frames():
    v = load_vehicle("fpv250")
    fns = _fns(v, substeps=2, h_max=0.025)
    rhs, step, mixer, p2t, law = fns.values()
    units = ["m"] * 3 + ["m/s"] * 3 + ["rad"] * 3 + ["rad/s"] * 3
    names = ["x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r"]
    assert [e[:2] for e in rhs.inputs[0].elements] == list(zip(names, units))
    # the time derivative of each state, in that state's unit per second
    d_units = ["m/s"] * 3 + ["m/s^2"] * 3 + ["rad/s"] * 3 + ["rad/s^2"] * 3
    assert [e[:2] for e in rhs.outputs[0].elements] == [(f"d{n}", u) for n, u in zip(names, d_units)]
    assert all(e[2].startswith(f"time derivative of {n} (") for e, n in zip(rhs.outputs[0].elements, names))
    assert "NED" in rhs.inputs[0].elements[0][2] and "body frame FRD" in rhs.inputs[0].elements[3][2]
    assert [e[2].endswith(" at t") for e in step.inputs[0].elements] == [True] * 12
    assert [e[2].endswith(" at t + h") for e in step.outputs[0].elements] == [True] * 12
    assert step.inputs[2].elements == [("h", "s", "step length, 0 < h <= 0.025")]
    # rotor elements: where the rotor is and which way it spins (the vehicle file's geometry)
    t1 = rhs.inputs[1].elements[0]
    assert t1[:2] == ("thrust1", "N")
    assert "rotor 1 at (0, -0.088388, 0) m body FRD, spins ccw seen from above, along -z_body" in t1[2]
    assert "rotor 2 at (0.088388, 0, 0) m body FRD, spins cw" in rhs.inputs[1].elements[1][2]
    assert [e[:2] for e in mixer.inputs[0].elements] == [("T", "N"), ("l", "N*m"), ("m", "N*m"), ("n", "N*m")]
    assert [[e[:2] for e in o.elements][0] for o in mixer.outputs] == [("thrust1", "N"), ("omega1_sq", "(rad/s)^2"),
                                                                       ("pwm1", "us")]
    assert p2t.inputs[0].elements[3][:2] == ("pwm4", "us") and p2t.outputs[0].elements[0][:2] == ("thrust1", "N")
    assert [d.name for d in law.inputs] == ["x", "x_ref", "u_ref"] and law.outputs[0].name == "u"
    assert law.inputs[1].elements[6][2].endswith(" (reference state)")
    assert law.inputs[2].elements[0] == ("T", "N", "total rotor thrust, acting along -z_body (feed-forward reference)")
    for f in (rhs, step, mixer):
        assert "NED inertial frame, body frame front-right-down (FRD), thrust along -z_body" in f.doc
    assert "fpv250" in rhs.doc and "(file fpv250.toml)" in rhs.doc and "euler123 attitude" in rhs.doc
    assert "split into 2 equal RK4 substep(s)" in step.doc
    assert "[0, 2.35359] N" in mixer.doc and "[1000, 2000] us" in mixer.doc and "[1000, 2000] us" in p2t.doc
    assert "u = u_ref" in law.doc and "(3.33426, 0, 0, 0)" in law.doc
    a, b, c = ca.SX.sym("a", 12), ca.SX.sym("b", 12), ca.SX.sym("c", 4)
    custom = ca.Function("mylaw", [a, b, c], [c])
    assert "'mylaw'" in _fns(v, control_law=custom)["control_law"].doc


def test_bad_choices_are_refused_with_the_valid_ones(tmp_path):
    from quadopt.errors import QuadoptError
    v = load_vehicle("fpv250")
    for kw, msg in [({"control_input": "pwm"}, "unknown control input 'pwm'; valid: wrench, thrust"),
                    ({"attitude": "euler121"}, "attitude 'euler121' is not exported; valid: euler123, quaternion"),
                    ({"parameters": "live"}, "unknown parameters 'live'; valid: baked, runtime"),
                    ({"target": "avr"}, "unknown target 'avr'; valid: stm32f4, host"),
                    ({"precision": "half"}, "unknown precision 'half'; valid: float, double"),
                    ({"controller": "pid"}, "unknown controller 'pid'; valid: lqr")]:
        with pytest.raises(QuadoptError) as e:
            export_model(v, tmp_path / "x", target=kw.pop("target", "host"), **kw)
        assert str(e.value) == msg
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(QuadoptError, match="substeps must be an integer >= 1"):
            export_model(v, tmp_path / "x", target="host", substeps=bad)
    for bad in (0, -0.01, float("nan"), float("inf"), "0.01"):
        with pytest.raises(QuadoptError, match="h_max must be a positive number of seconds"):
            export_model(v, tmp_path / "x", target="host", h_max=bad)
    with pytest.raises(TypeError, match="control_law must be None, a casadi.Function or an ExportedFunction, got int"):
        export_model(v, tmp_path / "x", target="host", control_law=3)
    assert not (tmp_path / "x").exists()
    pkg = export_model(v, tmp_path / "ok", target="host", substeps=np.int64(2), h_max=1)  # numpy and int are fine
    step_h = (pkg.out_dir / "include" / "fpv250_rk4_step.h").read_text()
    assert "2 equal RK4 substep" in step_h and "0 < h <= 1" in step_h


def test_package_name_is_a_c_identifier():
    from quadopt.export import package_name_for
    v = load_vehicle("fpv250")
    assert package_name_for(v) == "fpv250"
    assert package_name_for(dataclasses.replace(v, name="FPV-250 x")) == "fpv_250_x"
    assert package_name_for(dataclasses.replace(v, name="250quad")) == "q_250quad"
    assert package_name_for(dataclasses.replace(v, name="_q")) == "_q"


def _c_array(text, name):
    body = re.search(rf"\b{name}\[[A-Z0-9_]+\] = \{{([^}}]*)\}};", text).group(1)
    return np.array([float(s.strip().rstrip("f")) for s in body.split(",")])


@pytest.mark.parametrize("target, precision, control_input, parameters",
                         [("host", "double", "wrench", "baked"), ("host", "float", "thrust", "runtime"),
                          ("stm32f4", "float", "wrench", "runtime")])
def test_example_main_starts_at_the_trim_and_compiles(tmp_path, target, precision, control_input, parameters):
    """example/main.c: the trim state, the hover command and h = 2 ms as literals of the package's
    real type, 500 steps through the documented chain, and it compiles under the package's strict
    flags (-fsyntax-only: the build and run are test_example_holds_hover_...)."""
    cc = "gcc" if target == "host" else fwm.ARM_GCC
    _need([cc])
    v = load_vehicle("fpv250")
    pkg = export_model(v, tmp_path / "p", target=target, precision=precision, control_input=control_input,
                       parameters=parameters, attitude="quaternion", measure_cost=False)
    text = (pkg.out_dir / "example" / "main.c").read_text()
    f = "f" if precision == "float" else ""
    model = build_model(v, "quaternion", control_input)
    np.testing.assert_array_equal(_c_array(text, "x"), model.x_hover())
    np.testing.assert_array_equal(_c_array(text, "x_ref"), model.x_hover())
    hover = model.u_hover if control_input == "thrust" else [v.weight_N, 0, 0, 0]
    np.testing.assert_allclose(_c_array(text, "u_ref"), hover, rtol=1e-15, atol=0)
    assert f"  {precision} x[FPV250_RK4_STEP_X_SIZE] = {{0.0{f}, " in text
    assert f"const {precision} h = 0.002{f}; /* s */" in text and "for (k = 0; k < 500; k++)" in text
    assert ("#include <stdio.h>" in text) == ("printf(" in text) == (target == "host")
    for name in ("x", "x_ref", "u_ref"):  # literals of the real type: no double constant in a float build
        items = re.search(rf"\b{name}\[\w+\] = \{{([^}}]*)\}}", text).group(1).split(",")
        assert all(i.strip().endswith("f") == (precision == "float") for i in items), (name, items)
    if target == "host":  # the report the build-and-run test reads: pwm from the mixer, or the thrust itself
        last = "pwm1 = %g us\\n\", 500, (double)x[0], (double)x[1], (double)x[2], (double)pwm[0]);" \
            if control_input == "wrench" else "thrust1 = %g N\\n\", 500, (double)x[0], (double)x[1], (double)x[2], " \
            "(double)thrust[0]);"
        assert 'printf("after %d steps: x = %g m, y = %g m, z = %g m (NED); ' + last in text, text
    else:
        assert "(void)pwm;" in text
    par = ", &fpv250_params_default" if parameters == "runtime" else ""
    assert f"fpv250_rk4_step(x, thrust, h{par}, x_next, &rk4_step_work) < 0" in text
    assert (f"fpv250_mixer(u{par}, thrust, omega_sq, pwm, &mixer_work) < 0" in text) == (control_input == "wrench")
    assert "fpv250_control_law(x, x_ref, u_ref, u, &control_law_work) < 0" in text
    from quadopt.codegen.embedded import compile_flags
    r = subprocess.run([cc, *compile_flags(precision, target), "-fsyntax-only", "-I", str(pkg.out_dir / "include"),
                        "-I", str(pkg.out_dir / "src"), str(pkg.out_dir / "example" / "main.c")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_readme_describes_the_model_and_the_firmware_where_there_is_one(tmp_path, monkeypatch):
    """The package README: vehicle, states, rotor and pwm limits, hover; the firmware section and
    folder only for a float RK4 STM32 export with wrench control (what firmware/main.c runs); the
    instruction counts measured there by default (export_cost.measure) and written as a table."""
    from quadopt import export_cost
    calls = []
    counts = {n: {"hover": 1000, "typical_mean": 1000.0, "typical_max": 1000, "worst": 1100, "n_adversarial": 5}
              for n in FUNCTIONS}
    monkeypatch.setattr(export_cost, "measure", lambda pkg, v, att, d: calls.append(att) or counts)
    v = load_vehicle("fpv250")
    pkg = export_model(v, tmp_path / "s", substeps=3, attitude="quaternion")
    readme = (pkg.out_dir / "README.md").read_text()
    assert calls == ["quaternion"] and "| `fpv250_mixer` | 1000 | 1000 / 1000 | 1100 (5 cases) | 1122 | 1.12 |" in readme
    assert ("Vehicle `fpv250`: FPV250 V2, seed chapter '+' model: 340 g, 5x3 in props, 240 g max thrust per motor "
            "(file `fpv250.toml`). Attitude `quaternion`; state `x y z u v w qw qx qy qz p q r`.") in readme
    assert "the step splits h into 3 RK4 substep(s)" in readme
    assert "Rotor limits [0, 2.35359] N, pwm [1000, 2000] us." in readme
    assert ("u is the wrench (T, l, m, n). Hover: u_ref = (3.33426, 0, 0, 0); per-rotor hover thrust "
            "(0.833565, 0.833565, 0.833565, 0.833565) N.") in readme
    assert "## Firmware: a fixed-rate loop on the STM32F405" in readme and "`fpv250_control_law` by your law" in readme
    assert (pkg.out_dir / "firmware" / "main.c").is_file() and "\nqemu: firmware/fw.elf" in (pkg.out_dir / "Makefile").read_text()
    assert "## Accuracy on the STM32F405" in readme
    for i, kw in enumerate([{"target": "host"}, {"control_input": "thrust"}, {"precision": "double"},
                            {"measure_cost": False}]):
        pkg = export_model(v, tmp_path / str(i), **kw)
        readme = (pkg.out_dir / "README.md").read_text()
        firmware = "measure_cost" in kw
        assert ("## Firmware" in readme) == (pkg.out_dir / "firmware").is_dir() == firmware, kw
        assert ("qemu:" in (pkg.out_dir / "Makefile").read_text()) == firmware
        float_stm32 = kw.get("target") != "host" and "precision" not in kw
        assert ("## Accuracy on the STM32F405" in readme) == float_stm32, kw
        assert ("Not measured at export" in readme) == float_stm32, kw
        assert "the step splits h into 1 RK4 substep(s)" in readme  # the default: one substep
    assert "u is the thrust (thrust1, thrust2, thrust3, thrust4)" in (tmp_path / "1" / "README.md").read_text()
    assert calls == ["quaternion"]  # measured once: only for the rk4, wrench, float STM32 export not told otherwise


def test_docs_are_refused_for_states_and_inputs_without_them():
    from quadopt import export
    model = build_model(load_vehicle("fpv250"), "euler123", "thrust")
    with pytest.raises(ValueError, match=r"no documentation for state 'zeta'; add it to quadopt.export.STATE_DOCS"):
        export._state_docs(dataclasses.replace(model, state_names=(*model.state_names[:-1], "zeta")))
    with pytest.raises(ValueError, match=r"no element docs for input kind 'omega_sq'"):
        export._input_docs(build_model(load_vehicle("fpv250"), "euler123", "omega_sq"))


def test_other_integrators_and_package_names_reach_every_file(tmp_path):
    """method: the step is that Butcher tableau (here Heun, 2 substeps), named after it in C, in the
    example and in the README; package_name: every C name and the params struct take it."""
    v = load_vehicle("fpv250")
    pkg = export_model(v, tmp_path / "p", target="host", method="heun", substeps=2, package_name="quad",
                       parameters="runtime")
    F = pkg.symbol("quad_heun_step").function
    x, u = np.r_[np.zeros(6), 0.5, -0.4, 0.3, 2.0, -1.0, 0.5], np.array([0.5, 1.0, 1.5, 2.0])
    p0 = pkg.symbol("quad_heun_step").inputs[-1].default
    ref = discretise(build_model(v).f, "heun", 2)
    np.testing.assert_allclose(np.asarray(F(x, u, 0.02, p0), float), np.asarray(ref(x, u, 0.02), float), rtol=1e-13,
                               atol=1e-15)
    assert np.abs(np.asarray(F(x, u, 0.02, p0) - discretise(build_model(v).f, "rk4", 2)(x, u, 0.02))).max() > 1e-8
    header = (pkg.out_dir / "include" / "quad_heun_step.h").read_text()
    assert "One HEUN step" in header and "2 equal HEUN substep(s)" in header and "const quad_params_t *params" in header
    assert "quad_heun_step(x, thrust, h, &quad_params_default, x_next, &heun_step_work)" in \
        (pkg.out_dir / "example" / "main.c").read_text()
    readme = (pkg.out_dir / "README.md").read_text()
    assert "- `quad_rhs`, `quad_heun_step`: per-rotor thrust inputs (N); the step splits h into 2 HEUN substep(s)." in readme
    assert "runs the same chain against `quad_heun_step` as a simulation." in readme
    # the model section: a heading, then paragraphs and a list separated by blank lines (Markdown)
    section = readme.split("\n## The model\n\n", 1)[1].split("\n## ", 1)[0]
    paragraphs = section.strip("\n").split("\n\n")
    assert paragraphs[0].startswith("Vehicle `fpv250`: ") and paragraphs[0].endswith("SI units.")
    assert [ln[:9] for ln in paragraphs[1].splitlines()] == ["- `quad_r", "- `quad_m", "- `quad_c"]
    assert paragraphs[2].startswith("A flight-controller loop: `control_law` -> `mixer` -> write `pwm_us` to the ESCs; ")
    assert len(paragraphs) == 3 and section.endswith("as a simulation.\n")


# ------------------------------------------------------------------ the controller and the tracker, through export_model


def _rotor_elements_ok(arg, unit, what, v):
    """Each element of a per-rotor argument: its name, unit, and the rotor it is (the file's geometry)."""
    for i, (name, u, meaning) in enumerate(arg.elements):
        pos = ", ".join(f"{c:g}" for c in v.rotors[i].position_m)
        assert (name, u) == (f"{arg.name.split('_')[0]}{i + 1}", unit) and what in meaning, arg.elements[i]
        assert f"rotor {i + 1} at ({pos}) m body FRD, spins {v.rotors[i].spin}" in meaning, meaning


def test_hover_controller_export_is_the_lqr_at_the_asked_rate_for_the_exported_attitude(tmp_path):
    """export_model(controller="lqr", controller_rate_hz=125, attitude="quaternion"): <pkg>_lqr_hover is
    quadopt.lqr's hover law with the gain designed at 125 Hz (not the 250 Hz default) on the quaternion
    model, its elements documented with that model's 13 states and the vehicle's rotors."""
    from quadopt.export import STATE_DOCS
    from quadopt.lqr import hover_law, hover_lqr
    v = load_vehicle("fpv250")
    pkg = export_model(v, tmp_path / "p", target="host", attitude="quaternion", controller="lqr",
                       controller_rate_hz=125.0)
    sym = pkg.symbol("fpv250_lqr_hover")
    model = build_model(v, "quaternion", "thrust")
    for arg, what in zip(sym.inputs[:2], (" (current state)", " (reference state)")):
        assert arg.elements == [(n, *STATE_DOCS[n][:1], STATE_DOCS[n][1] + what) for n in model.state_names]
    assert [e[:2] for e in sym.inputs[2].elements] == [("T", "N"), ("l", "N*m"), ("m", "N*m"), ("n", "N*m")]
    _rotor_elements_ok(sym.outputs[0], "us", "pwm pulse width", v)
    _rotor_elements_ok(sym.outputs[1], "N", "thrust", v)
    assert "[ 6] qw" in (pkg.out_dir / "include" / "fpv250_lqr_hover.h").read_text()
    readme = (pkg.out_dir / "README.md").read_text()
    assert "\n## Hover controller (LQR)\n" in readme and "discrete LQR at 125 Hz" in readme
    assert "`fpv250_lqr_hover(x, x_ref, u_ref, pwm_us, thrust_N, &work)`" in readme
    # the law itself: off hover (unsaturated), the pwm of the 125 Hz gain, which differs from 250 Hz's
    xh = model.x_hover()
    x = xh + 0.1 * np.r_[0.1, -0.1, 0.05, 0.2, -0.1, 0.1, np.zeros(4), 0.3, -0.2, 0.1]
    x[6:10] /= np.linalg.norm(x[6:10])
    w = build_model(v, "quaternion", "wrench").u_hover
    pwm = np.asarray(sym.function(x, xh, w)[0], float).ravel()
    pwm_model = build_model(v, "quaternion", "pwm")
    u_ref = np.asarray(propulsion.thrust_to_pwm(v, model.u_hover), float)
    want = {r: np.asarray(hover_law(pwm_model, hover_lqr(v, r, attitude="quaternion")[0].K)(x, xh, u_ref), float).ravel()
            for r in (125.0, 250.0)}
    assert (want[125.0] > v.pwm_min_us).all() and (want[125.0] < v.pwm_max_us).all()
    np.testing.assert_allclose(pwm, want[125.0], rtol=0, atol=1e-6)
    assert np.abs(want[125.0] - want[250.0]).max() > 1e-3


def _wiggle(v, attitude, n_steps, rate):
    """A plan whose per-rotor thrusts vary in time, about hover at (1, -2, -3) m, heading 0.2 rad."""
    from quadopt.lqr.tvlqr import Plan
    m = build_model(v, attitude, "thrust")
    t = np.linspace(0, n_steps / rate, 11)
    u = m.u_hover * (1 + 0.1 * np.sin(np.outer(np.arange(10), [1.0, 2.0, 3.0, 4.0])))
    return Plan(t, np.tile(m.x_hover((1.0, -2.0, -3.0), yaw=0.2), (11, 1)), u, m, name="wiggle2")


def _c_table(source, name):
    body = source.split(f"{name}[", 1)[1].split("= {", 1)[1].split("};", 1)[0]
    return [s.strip() for s in body.replace("\n", "").split(",") if s.strip()]


@pytest.mark.parametrize("target, precision", [("host", "double"), ("stm32f4", "float")])
def test_tracker_export_holds_the_plan_at_the_asked_spacing_in_the_package_real(tmp_path, target, precision):
    """export_model(track=plan, controller_rate_hz=125, track_every=3, track_gain_every=5): the plan's
    TVLQR schedule at 125 Hz as knots every 3 steps (x*, u*) and every 5 (K), each an exact literal of
    the package's real type (float: the value rounded to float, with the f suffix), in
    <pkg>_track_step.{h,c}; the law documented with the exported attitude's states and the rotors."""
    from quadopt.export import STATE_DOCS
    from quadopt.export_track import track_tables
    v = load_vehicle("fpv250")
    plan = _wiggle(v, "quaternion", 20, 125.0)
    pkg = export_model(v, tmp_path / "p", target=target, precision=precision, attitude="quaternion", track=plan,
                       controller_rate_hz=125.0, track_every=3, track_gain_every=5, measure_cost=False)
    header = (pkg.out_dir / "include" / "fpv250_track_step.h").read_text()
    source = (pkg.out_dir / "src" / "fpv250_track_step.c").read_text()
    # steps 0..19: reference knots at 0, 3, ..., 18 and the last (19); gain knots at 0, 5, 10, 15, 19
    for define in ("X_SIZE 13", "RATE_HZ 125", "N_STEPS 20", "EVERY 3", "N_REF_KNOTS 8", "GAIN_EVERY 5",
                   "N_GAIN_KNOTS 5"):
        assert f"#define FPV250_TRACK_STEP_{define}\n" in header, define
    assert "the flight 'wiggle2'" in header
    assert ("`fpv250_track_step(t, x, pwm_us, thrust_N, &work)` flies the plan `wiggle2` (20 control steps at "
            "125 Hz, 0.160 s)") in (pkg.out_dir / "README.md").read_text()
    tab = track_tables(plan, 125.0, 3, 5)
    for name, knots in (("ref_table", tab.ref_knots), ("gain_table", tab.gain_knots)):
        items = _c_table(source, name)
        assert all(s.endswith("f") == (precision == "float") for s in items), (name, items[:3])
        want = knots.ravel().astype(np.float32) if precision == "float" else knots.ravel()
        np.testing.assert_array_equal([float.fromhex(s.rstrip("f")) for s in items], want)
    sym = pkg.symbol("fpv250_track_law")
    model = build_model(v, "quaternion", "thrust")
    assert sym.inputs[0].elements == [(n, *STATE_DOCS[n][:1], STATE_DOCS[n][1] + " (current state)")
                                      for n in model.state_names]
    assert [e[:2] for e in sym.inputs[2].elements] == [("T", "N"), ("l", "N*m"), ("m", "N*m"), ("n", "N*m")]
    _rotor_elements_ok(sym.outputs[0], "us", "pwm pulse width", v)
    _rotor_elements_ok(sym.outputs[1], "N", "thrust", v)
    if target == "stm32f4":  # the firmware flies the plan, and its main.c compiles under the package's flags
        _need([fwm.ARM_GCC])
        main = pkg.out_dir / "firmware" / "main.c"
        assert "fpv250_track_step(" in main.read_text()
        from quadopt.codegen.embedded import compile_flags
        r = subprocess.run([fwm.ARM_GCC, *compile_flags(precision, target), "-fsyntax-only", "-I", str(pkg.out_dir / "include"),
                            "-I", str(pkg.out_dir / "src"), "-I", str(pkg.out_dir / "firmware"), str(main)],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr


def test_costs_are_measured_on_the_package_written_and_reach_the_readme(tmp_path, monkeypatch):
    """A float STM32 export measures by default the model's functions (export_cost.measure), the
    controller (export_lqr.lqr_cost) and the tracker (export_track.track_cost): each is handed the
    package just written, the vehicle, the attitude (the tracker: its tables) and a scratch folder
    that exists while it measures and is removed afterwards, and its counts go into the README."""
    from pathlib import Path

    from quadopt import export_cost, export_lqr, export_track
    v = load_vehicle("fpv250")
    seen = {}

    def fake(what, result):
        def measure(pkg, second, third, build_dir):  # the positional arguments of the real ones
            assert Path(build_dir).is_dir(), build_dir
            seen[what] = (pkg, second, third, Path(build_dir))
            return result
        return measure

    counts = {n: {"hover": 1000, "typical_mean": 1000.0, "typical_max": 1000, "worst": 1100, "n_adversarial": 5}
              for n in FUNCTIONS}
    lqr = {"hover": 600, "unsaturated_max": 610, "n_unsaturated": 150, "saturated_max": 640, "n_saturated": 50,
           "worst": 650, "n_adversarial": 1000}
    monkeypatch.setattr(export_cost, "measure", fake("model", counts))
    monkeypatch.setattr(export_lqr, "lqr_cost", fake("lqr", lqr))
    monkeypatch.setattr(export_track, "track_cost", fake("track", {"n": 9, "median": 512.0, "max": 700}))
    pkg = export_model(v, tmp_path / "p", attitude="quaternion", controller="lqr",
                       track=_wiggle(v, "quaternion", 20, 250.0))
    assert sorted(seen) == ["lqr", "model", "track"]
    assert seen["model"][:3] == (pkg, v, "quaternion") and seen["lqr"][:3] == (pkg, v, "quaternion")
    assert seen["track"][0] is pkg and seen["track"][2] is v
    assert (seen["track"][1].n_steps, seen["track"][1].rate_hz, seen["track"][1].nx) == (20, 250.0, 13)
    assert not any(d.exists() for *_, d in seen.values())
    readme = (pkg.out_dir / "README.md").read_text()
    assert "| `fpv250_mixer` | 1000 | 1000 / 1000 | 1100 (5 cases) | 1122 | 1.12 |" in readme
    assert "Instructions per update on the emulated STM32F405: hover 600;" in readme
    assert "median 512, max 700." in readme
    # Markdown: each section a heading of its own after a blank line, in the order they were measured
    heads = ["## The model", "## Firmware: a fixed-rate loop on the STM32F405", "## Accuracy on the STM32F405",
             "## Hover controller (LQR)", "## Tracking a planned flight (TVLQR)"]
    assert all(f"\n\n{h}\n\n" in readme for h in heads), [h for h in heads if f"\n\n{h}\n\n" not in readme]
    assert [readme.index(f"\n{h}\n") for h in heads] == sorted(readme.index(f"\n{h}\n") for h in heads)
    assert readme.endswith("max 700.\n")


def test_a_package_without_firmware_is_a_valid_makefile_for_its_own_compiler(tmp_path):
    """The host package's Makefile (no firmware rules) is one make can read, and it builds with the
    host's gcc; the STM32 one with the cross compiler (make -n: the commands, nothing built)."""
    for target in ("host", "stm32f4"):
        pkg = export_model("fpv250", tmp_path / target, target=target, measure_cost=False)
        r = subprocess.run(["make", "-n", "-C", str(pkg.out_dir)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        compiles = [ln for ln in r.stdout.splitlines() if " -c " in ln]
        cc = "gcc " if target == "host" else "arm-none-eabi-gcc "
        assert compiles and all(ln.startswith(cc) for ln in compiles), compiles


def test_the_exported_euler_functions_evaluate_each_angles_sine_and_cosine_once():
    """The model builds cos and sin of an angle once per rotation factor (5 each in rhs); the exported
    functions are flat SX graphs with those repeats merged: 3 of each in rhs (one per Euler angle),
    4 x 3 in the RK4 step (one per angle and stage), each a libm call on the MCU."""
    v = load_vehicle("fpv250")
    fns = _fns(v)

    def count(f, op):
        return sum(f.instruction_id(k) == op for k in range(f.n_instructions()))

    model_f = build_model(v, "euler123", "thrust").f
    assert count(model_f, ca.OP_COS) > 3 and count(model_f, ca.OP_SIN) > 3  # the repeats are there to merge
    for name, n in (("rhs", 3), ("rk4_step", 12)):
        f = fns[name].function
        assert f.is_a("SXFunction"), f.class_name()
        assert (count(f, ca.OP_COS), count(f, ca.OP_SIN)) == (n, n), name


def test_control_law_docs_refusals_and_the_plugged_laws_names_and_guard():
    """The default law's docs name the wrench (or the per-rotor thrust) and the hover command it holds;
    a casadi law of another signature is refused with the signature it must have; a plugged casadi law
    takes the documented C argument names; an ExportedFunction keeps its own guard."""
    from quadopt.codegen.embedded import Guard
    v = load_vehicle("fpv250")
    law = _fns(v)["control_law"]
    assert ("u is the wrench for the mixer. With u_ref = the hover wrench (3.33426, 0, 0, 0) it holds hover at the "
            "trim state only. Replace it with export_model(..., control_law=K).") in law.doc
    assert law.guard.doc == "u = u_ref if u_ref is finite, else the hover wrench (3.33426, 0, 0, 0)."
    assert all(e[2].endswith(" (current state)") for e in law.inputs[0].elements)
    assert [e[2] for e in law.outputs[0].elements] == [m + " (command)" for m in (
        "total rotor thrust, acting along -z_body", "roll moment about body x (front), body frame FRD",
        "pitch moment about body y (right), body frame FRD", "yaw moment about body z (down), body frame FRD")]
    x, xr, ur = ca.SX.sym("x", 12), ca.SX.sym("xr", 12), ca.SX.sym("ur", 4)
    for bad, got in ((ca.Function("bad", [x, xr, ur], [ur[:3]]), "(12, 12, 4) -> (3,)"),
                     (ca.Function("bad", [x, xr, ur], [ur, ur]), "(12, 12, 4) -> (4, 4)")):
        with pytest.raises(ValueError) as e:
            _fns(v, control_law=bad)
        assert str(e.value) == ("control_law 'bad' must be (x[12], x_ref[12], u_ref[4]) -> u[4] (wrench); it is "
                                f"{got}; pass an ExportedFunction with its own docs for any other signature")
    plugged = _fns(v, control_law=ca.Function("k", [x, xr, ur], [ur + 0.1 * (xr[:4] - x[:4])], ["a", "b", "c"], ["d"]))
    fn = plugged["control_law"].function
    assert (fn.name_in(), fn.name_out()) == (["x", "x_ref", "u_ref"], ["u"])
    np.testing.assert_allclose(np.asarray(fn(np.ones(12), np.full(12, 2.0), np.arange(4.0)), float).ravel(),
                               np.arange(4.0) + 0.1, rtol=1e-15)
    guard = Guard(safe={"u": [1.0, 2.0, 3.0, 4.0]}, doc="u = (1, 2, 3, 4) N.")
    custom = ExportedFunction(ca.Function("any", [x], [x[:4]]), "u = x[:4].",
                              [ArgDoc("x", 12, [(f"x{i}", "-", "state") for i in range(12)])],
                              [ArgDoc("u", 4, [(f"u{i}", "N", "thrust") for i in range(4)])], guard)
    assert _fns(v, control_law=custom)["control_law"].guard == guard


def test_model_functions_alone_name_the_params_struct_after_the_vehicle_and_state_the_frames():
    """model_functions without a package name (export_model always passes one) names the runtime
    parameters' struct after the vehicle; each doc states the frames as a sentence of its own."""
    v = load_vehicle("fpv250")
    fns = _fns(v, parameters="runtime")
    assert {fns[n].inputs[-1].struct for n in ("rhs", "rk4_step", "mixer", "pwm_to_thrust")} == {"fpv250_params_t"}
    frames = " NED inertial frame, body frame front-right-down (FRD), thrust along -z_body."
    assert f"(euler123 attitude, per-rotor thrust inputs).{frames} Vehicle: " in fns["rhs"].doc
    assert f"(fixed at export).{frames} Status SINGULAR" in fns["rk4_step"].doc
    assert f"us).{frames} Status SATURATED" in fns["mixer"].doc


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_docs_name_the_c_arguments_and_say_what_each_function_guards(attitude):
    """Each documented argument is the C argument of that name (the Function's own names, in order),
    with per-element meanings; the guards' docs say the safe output and the singular margin is the one
    the docs state; each doc ends where its last sentence does."""
    from quadopt.export import SINGULAR_COS
    v = load_vehicle("fpv250")
    for parameters in ("baked", "runtime"):
        for f in _fns(v, attitude=attitude, parameters=parameters).values():
            assert [d.name for d in f.inputs] == f.function.name_in(), f.function.name()
            assert [d.name for d in f.outputs] == f.function.name_out(), f.function.name()
    rhs, step, mixer, p2t, _ = _fns(v, attitude=attitude).values()
    rotor = [f"rotor {i + 1} at ({', '.join(f'{c:g}' for c in r.position_m)}) m body FRD, spins {r.spin} seen from above"
             for i, r in enumerate(v.rotors)]
    assert [e[2] for e in step.inputs[1].elements] == [f"thrust of {r}, along -z_body, held over the step" for r in rotor]
    assert [[e[2] for e in d.elements] for d in mixer.outputs] == [
        [f"{what} of {r}" for r in rotor] for what in ("saturated thrust", "squared speed", "pwm pulse width")]
    assert [e[2] for e in p2t.inputs[0].elements] == [f"pwm pulse width of {r}" for r in rotor]
    assert [e[2] for e in p2t.outputs[0].elements] == [f"static thrust along -z_body of {r}" for r in rotor]
    from quadopt.export import STATE_DOCS
    model = build_model(v, attitude, "thrust")
    assert [e[2] for e in rhs.inputs[0].elements] == [STATE_DOCS[n][1] for n in model.state_names]
    assert [e[2] for e in rhs.inputs[1].elements] == [f"thrust of {r}, along -z_body" for r in rotor]
    assert p2t.doc.endswith("mapped to rpm linearly (an assumption of the vehicle file) and to thrust by eq. 2.38 at "
                            "zero airspeed.")
    assert rhs.guard.doc == "xdot = 0." and rhs.guard.safe == {}  # the default safe output: zeros
    assert step.guard.doc == ("x_next = x (the state held) if x is finite, else the trim state (at rest at the origin, "
                              "level, heading 0).")
    frames = "NED inertial frame, body frame front-right-down (FRD), thrust along -z_body."
    assert mixer.doc.endswith(f"{frames} Status SATURATED when a rotor is at a thrust limit.")
    if attitude == "euler123":
        sing = " Status SINGULAR when |cos(theta)| < 0.01 (theta within 0.57 deg of +-90 deg), where the Euler rates blow up."
        assert rhs.doc.endswith(f"(file fpv250.toml).{sing}") and step.doc.endswith(f"{frames}{sing}")
        assert rhs.guard.singular_margin == step.guard.singular_margin == SINGULAR_COS == 0.01
    else:
        assert rhs.doc.endswith("(file fpv250.toml).")
        assert step.doc.endswith(f"{frames} The quaternion of x_next is renormalised to unit length inside the step.")


def test_clean_zeroes_round_off_relative_to_the_largest_element_at_least_one():
    """Round-off zeros (below 1e-12 of the largest magnitude, or of 1 for small vectors) shown as 0."""
    from quadopt.export import _clean
    np.testing.assert_array_equal(_clean([3.3, 1e-17, -2e-13, 0.5]), [3.3, 0.0, 0.0, 0.5])
    np.testing.assert_array_equal(_clean([1e6, 1e-7, -2e-5]), [1e6, 0.0, -2e-5])  # 1e-6 here
    np.testing.assert_array_equal(_clean([1.0, 1.5e-12]), [1.0, 1.5e-12])  # the floor of 1: 1e-12 here
    np.testing.assert_array_equal(_clean([0.5, 5e-13]), [0.5, 0.0])
    assert _clean([]).shape == (0,)
