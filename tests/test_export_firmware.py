"""The example firmware of the STM32 package (`quadopt.export_firmware`): the board files as shipped,
and a main.c whose initial state, hover command, rate and step counts are the documented ones and
which compiles for the Cortex-M4F (arm-none-eabi-gcc -fsyntax-only). Booting it in QEMU is
tests/test_export_flight.py (hover) and tests/test_export_track.py (a tracked flight)."""
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from quadopt import export_firmware
from quadopt.codegen import firmware as fwm
from quadopt.codegen.embedded import compile_flags
from quadopt.dynamics import build_model
from quadopt.export import export_model
from quadopt.export_firmware import CORE_HZ, MAKE_RULES, N_STEPS, RATE_HZ, TRACK_SUBSTEPS, firmware_files
from quadopt.vehicle import load_vehicle
from toolchain_gate import need

V = load_vehicle("fpv250")
BOARD = Path(export_firmware.__file__).parent / "data" / "firmware_loop"


def _need():
    need(fwm.ARM_GCC)


def _compiles(pkg):
    out = pkg.out_dir
    r = subprocess.run([fwm.ARM_GCC, *compile_flags("float", "stm32f4"), "-fsyntax-only", f"-I{out / 'firmware'}",
                        f"-I{out / 'include'}", f"-I{out / 'src'}", str(out / "firmware" / "main.c")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def _floats(text, name):
    body = re.search(rf"\b{name}\[[A-Z0-9_]+\] = \{{([^}}]*)\}};", text).group(1)
    return np.array([float.fromhex(s.strip()[:-1]) if "0x" in s else float(s.strip()[:-1]) for s in body.split(",")])


def test_board_files_are_the_package_data_and_main_is_generated():
    model, wm = build_model(V, "euler123", "thrust"), build_model(V, "euler123", "wrench")
    files = firmware_files("quad", model, wm)
    board = {f"firmware/{p.name}": p.read_text() for p in BOARD.iterdir()}
    assert sorted(files) == sorted([*board, "firmware/main.c"]) and len(board) == 4
    assert all(files[k] == v for k, v in board.items())
    assert "firmware/fw.elf" in MAKE_RULES and "-M netduinoplus2" in MAKE_RULES


@pytest.mark.parametrize("attitude, parameters", [("euler123", "baked"), ("quaternion", "runtime")])
def test_hover_loop_main_holds_the_trim_at_the_documented_rate(tmp_path, attitude, parameters):
    _need()
    pkg = export_model(V, tmp_path / "p", attitude=attitude, parameters=parameters, measure_cost=False)
    text = (pkg.out_dir / "firmware" / "main.c").read_text()
    model = build_model(V, attitude, "thrust")
    np.testing.assert_array_equal(_floats(text, "x"), model.x_hover())
    np.testing.assert_array_equal(_floats(text, "x_ref"), model.x_hover())
    u_ref = _floats(text, "u_ref")
    assert u_ref[0] == pytest.approx(V.weight_N, rel=1e-15) and list(u_ref[1:]) == [0.0] * 3  # moments exactly 0
    assert "{3.3342610000000024f, 0.0f, 0.0f, 0.0f}; /* hover wrench */" in text
    assert f"#define CORE_HZ {CORE_HZ}u" in text and CORE_HZ == 168_000_000
    assert f"#define RATE_HZ {RATE_HZ}u" in text and f"#define N_STEPS {N_STEPS}" in text
    par = ", &fpv250_params_default" if parameters == "runtime" else ""
    assert f"fpv250_mixer(u{par}, thrust, omega_sq, pwm, &mixer_work);" in text
    assert f"fpv250_rk4_step(x, thrust, h{par}, x_next, &step_work);" in text
    assert "static char text[96];" in text and "FPV250_RK4_STEP_X_SIZE" in text
    _compiles(pkg)


@pytest.mark.parametrize("parameters", ["baked", "runtime"])
def test_tracked_flight_main_starts_at_the_plan_and_runs_its_steps(tmp_path, parameters):
    _need()
    from quadopt.export_track import track_tables
    from quadopt.lqr.tvlqr import Plan
    m = build_model(V, "euler123", "thrust")
    x0 = m.x_hover((0.3, -0.1, -1.0), yaw=0.1)
    plan = Plan(np.linspace(0, 0.2, 6), np.tile(x0, (6, 1)), np.tile(m.u_hover, (5, 1)), m)
    pkg = export_model(V, tmp_path / "p", track=plan, controller_rate_hz=249.6, parameters=parameters,
                       measure_cost=False)
    text = (pkg.out_dir / "firmware" / "main.c").read_text()
    tab = track_tables(plan, 249.6)
    np.testing.assert_array_equal(_floats(text, "x"), np.float32(tab.schedule.x_ref[0]))
    assert all(re.fullmatch(r"-?0x[0-9a-f.p+-]+f", s.strip()) for s in
               re.search(r"float x\[\w+\] = \{([^}]*)\}", text).group(1).split(","))  # exact hex floats
    assert f"#define N_STEPS {tab.n_steps}" in text and tab.n_steps == 50
    assert "#define RATE_HZ 250u" in text and f"#define SUBSTEPS {TRACK_SUBSTEPS}" in text  # rounded to whole Hz
    assert "(250 control steps" not in text and "(50 control steps at 250 Hz)" in text
    assert "fpv250_track_step((float)k / (float)RATE_HZ, x, pwm, thrust, &track_work)" in text
    par = ", &fpv250_params_default" if parameters == "runtime" else ""
    assert f"fpv250_rk4_step(x, thrust, h{par}, x_next, &step_work)" in text and "static char text[160];" in text
    _compiles(pkg)
    assert firmware_files("fpv250", m, m, par, tab)["firmware/main.c"] == text


def test_literals_are_c_floats():
    lit = export_firmware._lit
    assert lit(0) == "0.0f" and lit(-0.0) == "0.0f" and lit(1.5) == "1.5f" and lit(-2) == "-2.0f"
    assert float(lit(0.1)[:-1]) == 0.1


def test_hover_command_keeps_per_rotor_thrusts_and_cleans_round_off():
    """u_ref is the hover command of the control model: per-rotor thrusts (0.83 N each) as they are,
    the hover wrench's round-off moments (1e-17 N*m from the pseudo-inverse) as exact zeros."""
    model, wm = build_model(V, "euler123", "thrust"), build_model(V, "euler123", "wrench")
    assert np.abs(wm.u_hover[1:]).max() < 1e-12  # round-off of the pseudo-inverse at most
    thrust_main = firmware_files("quad", model, model)["firmware/main.c"]
    np.testing.assert_array_equal(_floats(thrust_main, "u_ref"), model.u_hover)
    assert "/* hover thrust */" in thrust_main and "QUAD_RK4_STEP_X_SIZE" in thrust_main
    # without runtime parameters (the default) the calls take none
    assert "quad_mixer(u, thrust, omega_sq, pwm, &mixer_work);" in thrust_main
    assert "quad_rk4_step(x, thrust, h, x_next, &step_work);" in thrust_main
    wrench_main = firmware_files("quad", model, wm)["firmware/main.c"]
    assert list(_floats(wrench_main, "u_ref")[1:]) == [0.0] * 3 and "0.0f, 0.0f, 0.0f}; /* hover wrench */" in wrench_main
