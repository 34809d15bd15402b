"""Scenario files: the shipped ones load; each user mistake is a load-time error naming file and key."""

import re
import subprocess
import sys

import numpy as np
import pytest

from quadopt.errors import ProblemError
from quadopt.scenario import list_scenarios, load_scenario
from quadopt.simulation import simulate

BASE = """schema_version = 1
name = "s"
description = "d"
vehicle = "fpv250"
attitude = "{attitude}"
inputs = "thrust"
duration_s = 1.0
step_s = {step_s}
method = "{method}"
switching = {switching}

[initial]
z = -5.0
{initial}

{schedule}
"""


def _write(tmp_path, attitude="euler123", step_s=0.01, method="rk4", switching="true", initial="",
           schedule=((0.0, [0.8, 0.8336, 0.87, 0.8336]), (0.1, [0.8336] * 4))):
    text = BASE.format(attitude=attitude, step_s=step_s, method=method, switching=switching, initial=initial,
                       schedule="\n".join(f"[[schedule]]\nfrom_s = {t}\nu = {list(u)}\n" for t, u in schedule))
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def _fails(path, key, *fragments):
    with pytest.raises(ProblemError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: key '{key}': expected "), msg
    assert "\n" not in msg and ", got " in msg, msg
    for fragment in fragments:
        assert fragment in msg, msg
    return msg


@pytest.mark.parametrize("name", sorted(list_scenarios()))
def test_shipped_scenarios_load(name):
    scenario = load_scenario(name)
    model = scenario.model()
    u = scenario.input_schedule(model)
    assert u.shape == (round(scenario.duration_s / scenario.step_s), model.nu)
    assert np.all(np.isfinite(scenario.x0(model)))


def test_the_template_of_these_tests_loads(tmp_path):
    assert load_scenario(_write(tmp_path)).schedule[1] == (0.1, (0.8336,) * 4)


@pytest.mark.parametrize("switching", ["true", "false"])
def test_euler121_level_start_is_rejected_at_its_singularity(tmp_path, switching):
    # Level hover is theta1 = 0 in the 121 sequence: the first step was NaN. Switching is 123-only.
    msg = _fails(_write(tmp_path, attitude="euler121", switching=switching), "attitude",
                 "euler121 singularity", "theta1 = 0 deg", 'attitude = "euler123"', "switching = true",
                 '"quaternion"')
    assert "divide by sin theta1" in msg
    _fails(_write(tmp_path, attitude="euler121", initial="theta1 = 0.01"), "initial.theta1", "theta1 = 0.573")
    assert load_scenario(_write(tmp_path, attitude="euler121", initial="theta1 = 0.5")).attitude == "euler121"


def test_euler123_start_at_90_deg_needs_switching(tmp_path):
    _fails(_write(tmp_path, switching="false", initial="theta = 1.5707963267948966"), "initial.theta",
           "euler123 singularity", "theta = 90 deg", "set switching = true")
    # With switching the simulation starts in 121 angles (no step near the 123 singularity): finite.
    scenario = load_scenario(_write(tmp_path, initial="theta = 1.5707963267948966"))
    model = scenario.model()
    traj = simulate(model, scenario.x0(model), scenario.duration_s, scenario.step_s,
                    inputs=scenario.input_schedule(model), method=scenario.method, compiled=False)
    assert np.all(np.isfinite(traj.x)) and traj.sequence[0] == "121"


def test_unknown_method_lists_the_integrators(tmp_path):
    _fails(_write(tmp_path, method="rk5"), "method", "one of euler, heun,", "rk4", "got 'rk5'")


def test_inputs_outside_the_vehicle_limits_are_rejected(tmp_path):
    path = _write(tmp_path, schedule=((0.0, [0.80, 0.8336, 5.0, 0.8336]),))
    _fails(path, "schedule[0].u[2]", "thrust3 within the limits of vehicle fpv250, [0, 2.35359] N", "got 5")
    _fails(_write(tmp_path, schedule=((0.0, [0.8, 0.8]),)), "schedule[0].u", "4 values (thrust1,", "got 2")


@pytest.mark.parametrize("times, bad", [((0.0, 0.5, 0.3), "schedule[2].from_s"),  # unsorted
                                        ((-0.1, 0.5), "schedule[0].from_s"),  # negative
                                        ((0.0, 0.0), "schedule[1].from_s"),  # not strictly increasing
                                        ((0.0, 1.0), "schedule[1].from_s")])  # at the end: never applied
def test_schedule_times_must_increase_within_the_duration(tmp_path, times, bad):
    path = _write(tmp_path, schedule=[(t, [0.8336] * 4) for t in times])
    msg = _fails(path, bad, "a time in [0, duration_s = 1.0) s", "increasing time")
    index = int(re.search(r"schedule\[(\d)\]", bad).group(1))
    if index:  # 0-based, and the message names the entry before
        assert f"after schedule[{index - 1}].from_s = {times[index - 1]} s" in msg


@pytest.mark.parametrize("step_s, hint", [(0.003, "e.g. 0.003003 s"), (2.0, "e.g. 1 s")])
def test_step_must_divide_the_duration(tmp_path, step_s, hint):
    _fails(_write(tmp_path, step_s=step_s), "step_s", "a whole number of steps in duration_s = 1.0 s", hint,
           f"got {step_s} s")


def test_cli_reports_a_bad_scenario_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "quadopt", "simulate",
                           str(_write(tmp_path, attitude="euler121")), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert re.match(r"error: .*s\.toml: key 'attitude': expected ", proc.stderr)
    assert not (tmp_path / "out").exists()  # nothing written


def test_wrench_inputs_must_be_producible_by_the_rotors(tmp_path):
    """Full thrust on every rotor leaves no margin for a roll moment: the allocation puts one rotor
    above thrust_max even though the wrench is inside its bounding box."""
    from quadopt.vehicle import load_vehicle
    v = load_vehicle("fpv250")
    full = v.n_rotors * v.thrust_max_N
    ok = _write(tmp_path, schedule=((0.0, [v.mass_kg * v.gravity_m_s2, 0.0, 0.0, 0.0]),))
    ok.write_text(ok.read_text().replace('inputs = "thrust"', 'inputs = "wrench"'))
    load_scenario(ok)  # hover: every rotor at m g / 4
    bad = _write(tmp_path, schedule=((0.0, [full, 0.01, 0.0, 0.0]),))
    bad.write_text(bad.read_text().replace('inputs = "thrust"', 'inputs = "wrench"'))
    _fails(bad, "schedule[0].u", "a wrench the rotors of vehicle fpv250 can produce", "from rotor")
