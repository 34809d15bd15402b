"""`quadopt solve` / `quadopt list`: JSON keys, exit codes 0 / 1 / 2, files written, last iterate on failure."""

import json

import numpy as np

from quadopt.cli import main

KEYS = {"problem", "model", "status", "objective", "final_time_s", "energy_J", "iterations", "solve_time_s",
        "max_resimulation_error_m", "open_loop_drift_m", "output_dir"}


def test_list_json(capsys):
    assert main(["list", "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert {"hop", "hop-energy", "climb", "flip", "recover"} <= set(found)
    assert all(v["description"] for v in found.values())


def test_solve_json_and_plots(tmp_path, capsys):
    out = tmp_path / "climb"
    assert main(["solve", "climb", "--intervals", "50", "--json", "--plot", "--animate", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary) == KEYS
    assert summary["status"] == "solved" and summary["output_dir"] == str(out) and summary["problem"] == "climb"
    for f in ("solution.npz", "states.csv", "inputs.csv", "summary.json", "path.png", "states.png",
              "rotors.png", "convergence.png", "resimulation.png", "animation.gif"):
        assert (out / f).stat().st_size > 0
    details = json.loads((out / "summary.json").read_text())
    assert details["solver"] == "fatrop" and "fallback" not in details  # the default on a uniform grid
    # the convergence plot's data: fatrop's per-iteration rows, one per iteration and iteration 0
    with np.load(out / "solution.npz") as z:
        assert len(z["history_obj"]) == len(z["history_mu"]) == details["iterations"] + 1


def test_the_cli_default_solver_is_the_library_default():
    from quadopt.cli import build_parser
    from quadopt.ocp.solve import DEFAULT_SOLVER

    assert build_parser().parse_args(["solve", "hop"]).solver == DEFAULT_SOLVER == "auto"


def test_bad_input_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('schema_version = 1\nname = "bad"\ndescription = "x"\nvehicle = "fpv250"\nspeed = 3\n')
    assert main(["solve", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "'speed'" in err and len(err.strip().splitlines()) == 1
    assert main(["solve", "no-such-problem"]) == 2


def test_infeasible_problem_exits_1_and_saves_last_iterate(tmp_path, capsys):
    """10 m straight up in 0.5 s is beyond the rotors (the bang-bang minimum is 1.78 s)."""
    f = tmp_path / "impossible.toml"
    f.write_text("""schema_version = 1
name = "impossible"
description = "too fast"
vehicle = "fpv250"
[grid]
intervals = 20
[time]
fixed_s = 0.5
[objective]
effort = 1.0
[initial]
hover = true
position_m = [0.0, 0.0, 0.0]
[final]
hover = true
position_m = [0.0, 0.0, -10.0]
""")
    out = tmp_path / "out"
    assert main(["solve", str(f), "--json", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert json.loads(captured.out)["status"] == "failed"
    assert "last iterate is saved" in captured.err
    assert (out / "solution.npz").is_file()


def test_bad_out_folder_exits_2_before_solving(tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("")
    assert main(["solve", "hop", "--out", str(blocker)]) == 2
    # a cold compile cache may announce its builds first (quadopt.codegen.cache); then one error line
    err = "\n".join(ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("quadopt: compil"))
    assert err.startswith("error: --out") and "solving" not in err and len(err.strip().splitlines()) == 1


def test_rest_to_rest_with_a_vehicle_that_cannot_hover_exits_2(tmp_path, capsys):
    """Thrust-to-weight < 1: from rest the vertical speed only grows downward, so no flight can end
    at rest; that is bad input (exit 2, before any solve), not a solver failure."""
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "models" / "fpv250.toml").read_text()
    weak = tmp_path / "weak.toml"
    weak.write_text(re.sub(r"(thrust_max_N\s*=\s*\{\s*value\s*=\s*)[0-9.]+", r"\g<1>0.5", text, count=1))
    assert main(["solve", "hop", "--model", str(weak), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "cannot hover" in errors[0] and "final.hover" in errors[0]
    assert "compiling" not in err and not (tmp_path / "o").exists()
