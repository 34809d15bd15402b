"""The problem search path: `quadopt list` survives a broken file and marks shadowed names;
`quadopt --version`."""

import json
import re
import tomllib
from pathlib import Path

import pytest

from quadopt.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def local_problems(tmp_path, monkeypatch):
    """A working directory with ./problems holding a broken file and a local copy of hop."""
    d = tmp_path / "problems"
    d.mkdir()
    (d / "broken.toml").write_text("schema_version = 1\nname = [oops\n")
    (d / "binary.toml").write_bytes(b"\xff\xfe\x00garbage")
    (d / "hop.toml").write_text((ROOT / "problems" / "hop.toml").read_text()
                                .replace('description = "', 'description = "LOCAL COPY: ', 1))
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("QUADOPT_PROBLEMS", raising=False)
    return d


def test_list_reports_broken_files_and_goes_on(local_problems, capsys):
    assert main(["list"]) == 0
    out, err = capsys.readouterr()
    listed = {line.split()[0] for line in out.splitlines()}
    shipped = {p.stem for p in (ROOT / "problems").glob("*.toml")}
    assert shipped <= listed and not {"broken", "binary"} & listed
    warnings = err.strip().splitlines()
    assert len(warnings) == 2 and "Traceback" not in err
    for name in ("broken", "binary"):
        line, = (w for w in warnings if f"'{name}'" in w)
        assert line.startswith("warning: ") and str(local_problems / f"{name}.toml") in line, line


def test_list_marks_a_shadowed_name(local_problems, capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    hop, = (line for line in out.splitlines() if line.split()[0] == "hop")
    assert "LOCAL COPY" in hop and "shadows" in hop and str(ROOT / "problems" / "hop.toml") in hop
    climb, = (line for line in out.splitlines() if line.split()[0] == "climb")
    assert "shadows" not in climb

    assert main(["list", "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert Path(found["hop"]["file"]) == local_problems / "hop.toml"
    assert [Path(p) for p in found["hop"]["shadows"]] == [ROOT / "problems" / "hop.toml"]
    assert found["climb"]["shadows"] == []
    assert found["broken"]["broken"] is True and "not valid TOML" in found["broken"]["error"]


def test_quadopt_problems_variable_comes_first(local_problems, tmp_path, monkeypatch, capsys):
    first = tmp_path / "first"
    first.mkdir()
    (first / "hop.toml").write_text((ROOT / "problems" / "hop.toml").read_text()
                                    .replace('description = "', 'description = "FROM VARIABLE: ', 1))
    monkeypatch.setenv("QUADOPT_PROBLEMS", str(first))
    assert main(["list", "--json"]) == 0
    hop = json.loads(capsys.readouterr().out)["hop"]
    assert hop["description"].startswith("FROM VARIABLE: ")
    assert [Path(p) for p in hop["shadows"]] == [local_problems / "hop.toml", ROOT / "problems" / "hop.toml"]


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert re.fullmatch(rf"quadopt {re.escape(version)} \(casadi [0-9.]+\S*, python [0-9.]+\S*\)\n", out), out


@pytest.mark.parametrize("command,subdir,shipped_dir", [
    (["models"], "models", ROOT / "models"),
    (["simulate", "--list"], "problems/simulate", ROOT / "problems" / "simulate"),
])
def test_models_and_scenario_lists_report_broken_files_and_go_on(command, subdir, shipped_dir, tmp_path,
                                                                 monkeypatch, capsys):
    """Before: one broken file in ./models (./problems/simulate) made `quadopt models` (`simulate
    --list`) fail with that file's error and list nothing."""
    d = tmp_path / subdir
    d.mkdir(parents=True)
    (d / "broken.toml").write_text("schema_version = 1\nname = [oops\n")
    (d / "binary.toml").write_bytes(b"\xff\xfe\x00garbage")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("QUADOPT_MODELS", raising=False)
    monkeypatch.delenv("QUADOPT_SCENARIOS", raising=False)
    assert main(command) == 0
    out, err = capsys.readouterr()
    listed = {line.split()[0] for line in out.splitlines()}
    assert {p.stem for p in shipped_dir.glob("*.toml")} <= listed and not {"broken", "binary"} & listed
    warnings = err.strip().splitlines()
    assert len(warnings) == 2 and "Traceback" not in err
    for name in ("broken", "binary"):
        line, = (w for w in warnings if f"'{name}'" in w)
        assert line.startswith("warning: ") and "skipped" in line and str(d / f"{name}.toml") in line, line
