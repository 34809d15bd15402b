"""Scenario files: the shipped ones load; each user mistake is a load-time error naming file and key."""

import re
import subprocess
import sys
from pathlib import Path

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


# ---- what the loader returns, and each of its error branches (tools/mutation.sh scenario) ----------
def _text(**keys) -> str:
    """A scenario file: the template's keys with some replaced (a value None drops the key)."""
    base = {"schema_version": "1", "name": '"s"', "description": '"d"', "vehicle": '"fpv250"',
            "attitude": '"euler123"', "inputs": '"thrust"', "duration_s": "1.0", "step_s": "0.01",
            "method": '"rk4"'}
    base.update(keys)
    tables = base.pop("tables", "")
    return "\n".join(f"{k} = {v}" for k, v in base.items() if v is not None) + "\n" + tables


def _file(tmp_path, filename="s.toml", **keys):
    path = tmp_path / filename
    path.write_text(_text(**keys))
    return path


def _whole(path, key, expected):
    with pytest.raises(ProblemError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: key '{key}': expected {expected}"


def test_loaded_values_and_defaults(tmp_path):
    path = _file(tmp_path, duration_s="2.0", step_s="0.5", method='"heun"', substeps="3",
                 switching="false", tables="[initial]\nz = -5.0\nu = 1\n[[schedule]]\nfrom_s = 0.5\nu = [1, 1, 1, 1]\n")
    s = load_scenario(path)
    assert (s.name, s.description, s.path, s.vehicle, s.attitude, s.inputs) == (
        "s", "d", str(path), "fpv250", "euler123", "thrust")
    assert (s.duration_s, s.step_s, s.method, s.substeps, s.switching) == (2.0, 0.5, "heun", 3, False)
    assert s.initial == {"z": -5.0, "u": 1} and s.schedule == ((0.5, (1.0, 1.0, 1.0, 1.0)),)
    bare = load_scenario(_file(tmp_path, "bare.toml", tables="[initial]\ntheta = 0.1\n"))
    assert (bare.substeps, bare.switching, bare.schedule) == (1, True, ())


def test_initial_states_are_set_by_name_and_the_rest_is_hover(tmp_path):
    s = load_scenario(_file(tmp_path, tables="[initial]\nz = -5.0\nu = 1.5\nr = -0.25\n"))
    model = s.model()
    x = s.x0(model)
    expected = np.zeros(model.nx)
    for name, value in (("z", -5.0), ("u", 1.5), ("r", -0.25)):
        expected[model.state_names.index(name)] = value
    assert np.array_equal(x, expected)  # euler123 at rest: every other state is 0
    q = load_scenario(_file(tmp_path, "q.toml", attitude='"quaternion"', tables="[initial]\nqx = 0.0\n"))
    xq = q.x0(q.model())
    assert xq[q.model().state_names.index("qw")] == 1.0 and np.count_nonzero(xq) == 1


def test_the_input_switches_at_the_step_that_starts_at_from_s(tmp_path):
    """Step k starts at k * step_s: 3 * 0.3 is 0.8999999999999999 in floating point, still the start of
    the step at 0.9 s. Before the first entry the vehicle gets its hover input (m g / 4 per rotor)."""
    s = load_scenario(_file(tmp_path, duration_s="1.2", step_s="0.3",
                            tables="[[schedule]]\nfrom_s = 0.3\nu = [1, 1, 1, 1]\n"
                                   "[[schedule]]\nfrom_s = 0.9\nu = [2, 2, 2, 2]\n"))
    model = s.model()
    u = s.input_schedule(model)
    hover = 0.340 * 9.80665 / 4
    assert u.shape == (4, 4)
    assert u[0] == pytest.approx([hover] * 4, rel=1e-12)
    assert np.array_equal(u[1:], [[1.0] * 4, [1.0] * 4, [2.0] * 4])


def test_a_relative_vehicle_path_is_read_next_to_the_scenario(tmp_path):
    MODELS = Path(__file__).resolve().parent.parent / "models"
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "heavy.toml").write_text(
        (MODELS / "fpv250.toml").read_text().replace("value = 0.340", "value = 0.400").replace('"fpv250"', '"heavy"'))
    s = load_scenario(_file(tmp_path / "sub", vehicle='"heavy.toml"', tables="[initial]\nz = -1.0\n"))
    assert s.vehicle == "heavy.toml" and s.model().vehicle.mass_kg == 0.400
    absolute = load_scenario(_file(tmp_path, "abs.toml", vehicle=f'"{tmp_path / "sub" / "heavy.toml"}"'))
    assert absolute.model().vehicle.mass_kg == 0.400


def test_scenarios_are_found_by_name_in_QUADOPT_SCENARIOS(tmp_path, monkeypatch):
    _file(tmp_path, "mine.toml", name='"mine"')
    monkeypatch.setenv("QUADOPT_SCENARIOS", str(tmp_path))
    assert list_scenarios()["mine"] == tmp_path / "mine.toml"
    assert load_scenario("mine").path == str(tmp_path / "mine.toml")
    assert "hover-step" in list_scenarios()  # the shipped ones still follow


def test_top_level_errors(tmp_path):
    p = _file(tmp_path, schema_version="2")
    _whole(p, "schema_version", "the integer 1, got 2")
    p = _file(tmp_path, name='"a/b"')
    _whole(p, "name", "a name without path separators ('/' or '\\') and not '.' or '..' (it names the results "
                      "folder), got 'a/b'")
    p = _file(tmp_path, duration_s="1.0", step_s="2.0")
    _whole(p, "step_s", "a whole number of steps in duration_s = 1.0 s (e.g. 1 s), got 2.0 s")
    p = _file(tmp_path, duration_s="1.000001", step_s="1e-6")
    _whole(p, "step_s", "at most 1000000 steps in duration_s = 1.000001 s (these 1e+06 steps would need about "
                        "2 GB of memory), got 1e-06 s")
    p = _file(tmp_path, tables="[initial]\nz = 'low'\n")
    _whole(p, "initial.z", "a finite number, got 'low'")
    p = _file(tmp_path, tables="[initial]\nzz = 1.0\n")
    _whole(p, "initial.zz", "a state name, one of x, y, z, u, v, w, phi, theta, psi, p, q, r, got 'zz'")
    p = _file(tmp_path, attitude='"euler999"')
    with pytest.raises(ProblemError) as info:
        load_scenario(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}: ") and "euler999" in msg and "\n" not in msg


def test_schedule_entry_errors(tmp_path):
    p = _file(tmp_path, tables="[[schedule]]\nfrom_s = 0.0\nu = [1, 1, 1, 1]\nuntil_s = 1.0\n")
    _whole(p, "schedule[0]", "a table with exactly 'from_s' (s) and 'u' (list of inputs), got ['from_s', 'u', 'until_s']")
    p = _file(tmp_path, tables="schedule = [1]\n")
    _whole(p, "schedule[0]", "a table with exactly 'from_s' (s) and 'u' (list of inputs), got 1")
    p = _file(tmp_path, tables="[[schedule]]\nfrom_s = 0.0\nu = [1, 1, 'x', 1]\n")
    _whole(p, "schedule[0].u", "a list of finite numbers, got [1, 1, 'x', 1]")
    p = _file(tmp_path, tables="[[schedule]]\nfrom_s = 0.0\nu = 1.0\n")
    _whole(p, "schedule[0].u", "a list of finite numbers, got 1.0")
    p = _file(tmp_path, tables="[[schedule]]\nfrom_s = 'now'\nu = [1, 1, 1, 1]\n")
    _whole(p, "schedule[0].from_s", "a time in [0, duration_s = 1.0) s (entries in increasing time), got 'now'")
    p = _file(tmp_path, tables="[[schedule]]\nfrom_s = 0.5\nu = [1, 1, 1, 1]\n[[schedule]]\nfrom_s = 0.25\nu = [1, 1, 1, 1]\n")
    _whole(p, "schedule[1].from_s", "a time in [0, duration_s = 1.0) s, after schedule[0].from_s = 0.5 s "
                                    "(entries in increasing time), got 0.25")
    # The first entry may start later than 0 s (hover before it), the last one just before the end.
    ok = load_scenario(_file(tmp_path, tables="[[schedule]]\nfrom_s = 0.5\nu = [1, 1, 1, 1]\n"
                                              "[[schedule]]\nfrom_s = 0.99\nu = [1, 1, 1, 1]\n"))
    assert [t for t, _ in ok.schedule] == [0.5, 0.99]


def test_thrust_inputs_may_sit_on_the_rotor_limits(tmp_path):
    t_max = 2.35359  # motor.thrust_max_N of fpv250
    s = load_scenario(_file(tmp_path, tables=f"[[schedule]]\nfrom_s = 0.0\nu = [0.0, {t_max}, {t_max}, 0.0]\n"))
    assert s.schedule[0][1] == (0.0, t_max, t_max, 0.0)
    _whole(_file(tmp_path, tables=f"[[schedule]]\nfrom_s = 0.0\nu = [0.0, {t_max * (1 + 1e-6)}, 1, 1]\n"),
           "schedule[0].u[1]", f"thrust2 within the limits of vehicle fpv250, [0, 2.35359] N, got {t_max * (1 + 1e-6)!r}")
    _whole(_file(tmp_path, tables="[[schedule]]\nfrom_s = 0.0\nu = [-1e-6, 1, 1, 1]\n"),
           "schedule[0].u[0]", "thrust1 within the limits of vehicle fpv250, [0, 2.35359] N, got -1e-06")


def test_a_wrench_names_the_rotor_that_cannot_produce_it(tmp_path):
    """'+' layout (fpv250): l = d (T1 - T3) with d = 0.088388 m, and T = T1 + T2 + T3 + T4. With every
    rotor at full thrust but a roll moment of 0.01 N m, rotor 1 needs T_max + 0.01 / (2 d); with zero
    thrust, rotor 3 needs -0.01 / (2 d)."""
    t_max, d = 2.35359, 0.088388
    extra = 0.01 / (2 * d)
    for u, rotor, needs in (([4 * t_max, 0.01, 0.0, 0.0], 1, t_max + extra), ([0.0, 0.01, 0.0, 0.0], 3, -extra)):
        path = _file(tmp_path, inputs='"wrench"', tables=f"[[schedule]]\nfrom_s = 0.0\nu = {u}\n")
        with pytest.raises(ProblemError) as info:
            load_scenario(path)
        msg = str(info.value)
        assert msg.startswith(f"{path}: key 'schedule[0].u': expected a wrench the rotors of vehicle fpv250 can "
                              f"produce (each rotor within [0, 2.35359] N), got {u}, which needs "), msg
        assert msg.endswith(f" N from rotor {rotor}")
        assert float(msg.split("which needs ")[1].split()[0]) == pytest.approx(needs, rel=1e-5)
    # The same moment with the collective at the middle of the range is producible.
    load_scenario(_file(tmp_path, inputs='"wrench"', tables=f"[[schedule]]\nfrom_s = 0.0\nu = [{2 * t_max}, 0.01, 0.0, 0.0]\n"))


def test_quaternion_scenarios_have_no_singularity_to_refuse(tmp_path):
    for switching in ("true", "false"):
        s = load_scenario(_file(tmp_path, attitude='"quaternion"', switching=switching,
                                tables="[initial]\nqw = 0.7071067811865476\nqy = 0.7071067811865476\n"))
        assert s.attitude == "quaternion"


def test_the_singularity_message_in_full(tmp_path):
    p = _file(tmp_path, switching="false", tables="[initial]\ntheta = 1.5707963267948966\n")
    _whole(p, "initial.theta", "an initial attitude at least 1 deg from the euler123 singularity "
                               "(theta = ±90 deg: the angle rates divide by cos theta), got theta = 90 deg with "
                               'switching = false; set switching = true or use attitude = "quaternion"')


def test_unknown_names_missing_files_and_bad_toml_are_problem_errors(tmp_path):
    with pytest.raises(ProblemError, match=r"^unknown scenario 'nope'; known: .*hover-step"):
        load_scenario("nope")
    with pytest.raises(ProblemError, match="^" + re.escape(f"{tmp_path / 'gone.toml'}: scenario file not found")):
        load_scenario(tmp_path / "gone.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = = 1")
    with pytest.raises(ProblemError, match="^" + re.escape(f"{bad}: not valid TOML")):
        load_scenario(bad)


def test_one_step_and_exactly_the_step_cap_are_allowed(tmp_path, monkeypatch):
    s = load_scenario(_file(tmp_path, duration_s="0.5", step_s="0.5"))
    assert s.input_schedule(s.model()).shape == (1, 4)
    monkeypatch.setenv("QUADOPT_MEMORY_LIMIT_MB", "1000000")  # the check of the cap, not of this machine
    assert load_scenario(_file(tmp_path, "cap.toml", duration_s="1.0", step_s="1e-6")).step_s == 1e-6  # 10^6 steps


def test_the_memory_estimate_is_checked_before_anything_is_allocated(tmp_path, monkeypatch):
    from quadopt.errors import QuadoptError
    monkeypatch.setenv("QUADOPT_MEMORY_LIMIT_MB", "0.1")  # 100 kB: less than 100 steps of 2 kB
    p = _file(tmp_path)
    with pytest.raises(QuadoptError) as err:
        load_scenario(p)
    assert str(err.value).startswith(f"{p}: 100 steps of step_s = 0.01 s: needs about 200 kB of memory; the limit here "
                                     "is 100 kB")
    monkeypatch.setenv("QUADOPT_MEMORY_LIMIT_MB", "0.3")
    assert load_scenario(p).step_s == 0.01


def test_full_and_zero_collective_thrust_are_producible_wrenches(tmp_path):
    """Every rotor at thrust_max (4 T_max, no moment) or at 0 N: on the limits, not beyond them."""
    for u in ([4 * 2.35359, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]):
        s = load_scenario(_file(tmp_path, inputs='"wrench"', tables=f"[[schedule]]\nfrom_s = 0.0\nu = {u}\n"))
        assert s.schedule[0][1] == tuple(u)
