"""Hostile and odd files: binary data, a byte-order mark, folders, path-like or non-ASCII names, very
long paths, dangling references. Each gives one `error:` line and exit 2 (no traceback), for
problems, vehicles and scenarios alike; a BOM and free-text names are accepted."""

import dataclasses
import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import casadi as ca
import pytest

from quadopt.cli import main
from quadopt.naming import c_identifier
from quadopt.ocp.spec import load_problem
from quadopt.scenario import load_scenario
from quadopt.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = {"problem": ROOT / "problems" / "hop.toml", "vehicle": ROOT / "models" / "fpv250.toml",
           "scenario": ROOT / "problems" / "simulate" / "hover-step.toml"}
# `name = "..."` as the shipped files spell it: the line a test replaces
NAME_LINE = {"problem": 'name = "hop"', "vehicle": 'name = "fpv250"', "scenario": 'name = "hover-step"'}
BINARY = b"\x7fELF\x02\x01\x01\x00\xff\xfe\x00\x80" + bytes(range(256))  # not UTF-8 (0xff never is)
LONG = "a" * 300  # one path component longer than NAME_MAX (255 on Linux and macOS)


def _argv(kind, target, out):
    """The command that loads `target` as a file of `kind`; `out` is a folder no test cares about."""
    return {"problem": ["solve", str(target), "--out", str(out)],
            "vehicle": ["model", "show", str(target)],
            "scenario": ["simulate", str(target), "--out", str(out)]}[kind]


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("quadopt: ")]
    assert len(lines) == 1 and lines[0].startswith("error: "), err  # "quadopt: compiling ..." notices aside
    return lines[0]


def _renamed(kind, tmp_path, name, filename="renamed.toml"):
    """A copy of the shipped file of `kind` with its name key replaced (a TOML basic string)."""
    text = SHIPPED[kind].read_text()
    assert NAME_LINE[kind] in text
    f = tmp_path / filename
    f.write_text(text.replace(NAME_LINE[kind], f"name = {json.dumps(name, ensure_ascii=False)}", 1))
    return f


KINDS = ["problem", "vehicle", "scenario"]


@pytest.mark.parametrize("kind", KINDS)
def test_binary_file(kind, tmp_path, capsys):
    f = tmp_path / "binary.toml"
    f.write_bytes(BINARY)
    assert main(_argv(kind, f, tmp_path / "o")) == 2
    line = _one_error_line(capsys)
    assert str(f) in line and "UTF-8" in line and "binary" in line, line


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("suffix", [".toml", ""])
def test_folder_given_as_a_file(kind, suffix, tmp_path, capsys):
    d = tmp_path / f"folder{suffix}"
    d.mkdir()
    assert main(_argv(kind, d, tmp_path / "o")) == 2
    line = _one_error_line(capsys)
    assert str(d) in line and "folder" in line and "not found" not in line, line


@pytest.mark.parametrize("kind", KINDS)
def test_very_long_file_path(kind, tmp_path, capsys):
    f = tmp_path / f"{LONG}.toml"
    assert main(_argv(kind, f, tmp_path / "o")) == 2
    line = _one_error_line(capsys)
    assert os.strerror(errno.ENAMETOOLONG) in line, line


@pytest.mark.parametrize("kind", ["problem", "scenario"])
def test_very_long_out_path(kind, tmp_path, capsys):
    assert main(_argv(kind, SHIPPED[kind], tmp_path / LONG / "x")) == 2
    line = _one_error_line(capsys)
    assert line.startswith("error: --out ") and os.strerror(errno.ENAMETOOLONG) in line, line
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("name", ["../escape", "a/b", "back\\slash", "..", "tab\there"])
def test_names_with_path_separators_are_refused(kind, name, tmp_path, capsys):
    f = _renamed(kind, tmp_path, name)
    assert main(_argv(kind, f, tmp_path / "o")) == 2
    line = _one_error_line(capsys)
    assert line.startswith(f"error: {f}: key 'name': expected a name without "), line


def test_bom_is_accepted(tmp_path):
    loaders = {"problem": load_problem, "vehicle": load_vehicle, "scenario": load_scenario}
    for kind, path in SHIPPED.items():
        f = tmp_path / f"bom-{kind}.toml"
        f.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
        plain, bom = loaders[kind](path), loaders[kind](f)
        assert bom.path == str(f)
        if kind == "vehicle":  # holds a numpy array: compare its fields
            assert (bom.name, bom.mass_kg, bom.rotors) == (plain.name, plain.mass_kg, plain.rotors)
            assert (bom.inertia_kg_m2 == plain.inertia_kg_m2).all()
        else:
            assert dataclasses.replace(bom, path=plain.path) == plain


def test_unknown_fixed_from_problem_names_file_and_key(tmp_path, capsys):
    f = tmp_path / "energy.toml"
    text = (ROOT / "problems" / "hop-energy.toml").read_text()
    f.write_text(text.replace('problem = "hop"', 'problem = "no-such-hop"'))
    assert main(["solve", str(f), "--out", str(tmp_path / "o")]) == 2
    line = _one_error_line(capsys)
    assert line.startswith(f"error: {f}: key 'time.fixed_from.problem': expected ") and "no-such-hop" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("kind", ["problem", "scenario"])
def test_a_binary_vehicle_named_by_a_problem_or_scenario(kind, tmp_path, capsys):
    bad = tmp_path / "binary-vehicle.toml"
    bad.write_bytes(BINARY)
    f = tmp_path / "uses.toml"
    f.write_text(SHIPPED[kind].read_text().replace('vehicle = "fpv250"', f'vehicle = "{bad.name}"', 1))
    assert main(_argv(kind, f, tmp_path / "o")) == 2
    line = _one_error_line(capsys)
    assert str(f) in line and str(bad) in line and "binary" in line, line


@pytest.mark.parametrize("kind", KINDS)
def test_subprocess_binary_file_exit_2_one_line(kind, tmp_path):
    f = tmp_path / "binary.toml"
    f.write_bytes(BINARY)
    r = subprocess.run([sys.executable, "-m", "quadopt", *_argv(kind, f, tmp_path / "o")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r
    assert r.stderr.startswith(f"error: {f}: ") and len(r.stderr.strip().splitlines()) == 1, r.stderr


# ---- free-text names: accepted, and the identifiers derived from them are valid -------------------
FREE_NAMES = ["mon saut é", "hop 2", "x-y_z", "  spaced  ", "jac", "9 lives", "ünïcødé ✈", "a__b", LONG[:200]]


def _casadi_accepts(name: str) -> bool:
    x = ca.SX.sym("x")
    try:
        ca.Function(name, [x], [2 * x])
    except RuntimeError:
        return False
    return True


def test_casadi_rejects_the_raw_names():
    """The point of c_identifier: casadi itself refuses such names as they are."""
    assert not _casadi_accepts("ocp_mon saut é") and not _casadi_accepts("jac")
    assert not _casadi_accepts("ocp_a__b") and not _casadi_accepts("9lives")


def test_c_identifier_is_valid_distinct_and_keeps_plain_names():
    idents = [c_identifier(f"ocp_{n}") for n in FREE_NAMES]
    assert all(_casadi_accepts(i) and i.isascii() and len(i) <= 80 for i in idents), idents
    assert len(set(idents)) == len(idents)
    assert c_identifier("jac") != "jac" and _casadi_accepts(c_identifier("jac"))
    # shipped names keep the spelling the compile cache has always keyed on
    assert c_identifier("ocp_hop-energy") == "ocp_hop_energy"
    assert c_identifier("ocp_step_fpv250_euler123_thrust_rk41") == "ocp_step_fpv250_euler123_thrust_rk41"
    assert c_identifier("my hop") != c_identifier("my_hop")  # distinct texts stay distinct


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_free_text_problem_and_vehicle_names_build(solver, tmp_path):
    """A problem and a vehicle whose names casadi would refuse build with both solvers (the
    transcription tags its functions with the vehicle name, the solver carries the problem name)."""
    from quadopt.ocp.solve import build_problem
    veh = _renamed("vehicle", tmp_path, "Mon drône n°1", "veh.toml")
    prob = _renamed("problem", tmp_path, "mon saut é", "prob.toml")
    p = build_problem(load_problem(prob), vehicle=str(veh), intervals=10, solver=solver, compiled=False,
                      cache=False)
    assert p.spec.name == "mon saut é" and p.model.vehicle.name == "Mon drône n°1"


def test_free_text_problem_name_solves(tmp_path, capsys):
    prob = _renamed("problem", tmp_path, "mon saut é", "prob.toml")
    out = tmp_path / "out"
    assert main(["solve", str(prob), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["problem"] == "mon saut é" and summary["status"] == "solved"


def test_free_text_scenario_name_loads(tmp_path):
    assert load_scenario(_renamed("scenario", tmp_path, "vol d'essai ✈")).name == "vol d'essai ✈"
