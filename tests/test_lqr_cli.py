"""The CLI of quadopt.lqr: `quadopt lqr`, `quadopt track`, `quadopt simulate --controller lqr`."""

import json

import numpy as np
import pytest

from quadopt.cli import main


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_lqr_json_has_the_documented_keys_and_a_stable_loop(capsys):
    code, out, _ = _run(capsys, "lqr", "--model", "fpv250", "--rate", "1000", "--json")
    assert code == 0
    d = json.loads(out)
    assert {"K", "closed_loop_eigenvalues", "Q", "R", "rate_hz", "riccati_residual"} <= set(d)
    assert np.array(d["K"]).shape == (4, 12) and d["rate_hz"] == 1000.0
    ev = np.array(d["closed_loop_eigenvalues"])
    assert np.all(np.hypot(ev[:, 0], ev[:, 1]) < 1) and d["riccati_residual"] < 1e-9


@pytest.mark.parametrize("argv,message", [
    (["lqr", "--rate", "0"], "rate must be > 0"),
    (["lqr", "--rate", "-5"], "rate must be > 0"),
    (["lqr", "--Q=-1,1,1,1,1,1,1,1,1,1,1,1"], "Q must be positive semi-definite"),
    (["lqr", "--R=1,1,1,0"], "R must be positive definite"),
    (["lqr", "--R=1,1"], "--R: expected 4"),
    (["track", "/nonexistent/result"], "result folder not found"),
    (["track", "hop", "--rate", "0"], "--rate: expected a control rate > 0"),
    (["track", "hop", "--wind-N", "1,2"], "--wind-N: expected 3"),
    (["track", "hop", "--mass-scale", "0"], "mass-scale must be a number > 0"),
    (["track", "hop", "--gate-margin", "0.05"], "--gate-margin: applies to waypoint problems; hop has no"),
    # circuit.toml: every tolerance_m is 0.3 m, less the 2 cm re-simulation margin leaves 0.28 m
    (["track", "circuit", "--gate-margin", "0.28"], "--gate-margin: expected a margin in [0, 0.28) m"),
    (["track", "circuit", "--gate-margin", "-0.01"], "--gate-margin: expected a margin in [0, 0.28) m"),
    (["track", "circuit", "--gate-margin", "nan"], "--gate-margin: expected a margin in [0, 0.28) m"),
    (["simulate", "hover-step", "--controller", "lqr", "--rate", "0"], "rate must be > 0"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, message, tmp_path):
    code, out, err = _run(capsys, *argv, *(["--out", str(tmp_path / "o")] if argv[0] != "lqr" else []))
    assert code == 2
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_track_gate_margin_reaches_the_planned_problem_and_not_a_result_folder(capsys, monkeypatch, tmp_path):
    import importlib

    ocp_solve = importlib.import_module("quadopt.ocp.solve")  # the module: quadopt.ocp.solve is also a function

    planned = []

    class _Unsolved:
        success, return_status = False, "Infeasible_Problem_Detected"

    class _Problem:
        def __init__(self, spec, **_):
            planned.append(spec)

        def solve(self):
            return _Unsolved()

    monkeypatch.setattr(ocp_solve, "build_problem", _Problem)
    code, _, err = _run(capsys, "track", "circuit", "--gate-margin", "0.1", "--json", "--out", str(tmp_path / "o"))
    assert code == 1 and "not solved (Infeasible_Problem_Detected)" in err
    assert [s.gate_margin_m for s in planned] == [0.1] and planned[0].name == "circuit"
    folder = tmp_path / "res"
    folder.mkdir()
    (folder / "solution.npz").write_bytes(b"")
    code, _, err = _run(capsys, "track", str(folder), "--gate-margin", "0.1", "--out", str(tmp_path / "o"))
    assert code == 2 and "--gate-margin: applies to a problem that is solved here, not to a result folder" in err


def test_track_refuses_a_corrupt_result_folder(capsys, tmp_path):
    folder = tmp_path / "res"
    folder.mkdir()
    (folder / "solution.npz").write_bytes(b"garbage")
    (folder / "summary.json").write_text('{"model": "fpv250", "attitude": "euler123"}')
    code, _, err = _run(capsys, "track", str(folder), "--out", str(tmp_path / "o"))
    assert code == 2 and "solution.npz: corrupt" in err and err.count("\n") == 1


def test_simulate_with_lqr_recovers_from_45_deg_and_1_m(capsys, tmp_path):
    code, out, _ = _run(capsys, "simulate", "hover-step", "--controller", "lqr", "--tilt-deg", "45",
                        "--offset-m", "1,0,0", "--json", "--out", str(tmp_path / "rec"))
    assert code == 0
    d = json.loads(out)
    assert d["final_position_error_m"] < 0.01 and d["final_attitude_error_deg"] < 1.0
    assert (tmp_path / "rec" / "trajectory.png").is_file()


def test_track_a_saved_result_folder(capsys, tmp_path):
    code, _, err = _run(capsys, "solve", "hop", "--out", str(tmp_path / "hop"), "--json")
    assert code == 0, err
    code, out, _ = _run(capsys, "track", str(tmp_path / "hop"), "--json", "--plot", "--out", str(tmp_path / "t"))
    d = json.loads(out)
    assert code == 0 and d["closed_loop"]["max_deviation_m"] > 0  # figures are reported...
    assert {"max_deviation_m", "final_deviation_m", "waypoint_passes_m"} <= set(d["open_loop"])
    assert sorted(p.name for p in (tmp_path / "t").glob("*.png")) == [
        "tracking_error.png", "tracking_path.png", "tracking_rotors.png"]
