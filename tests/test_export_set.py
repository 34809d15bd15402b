"""`quadopt export-c --out DIR` writes its package as one set (quadopt.fileio.result_set): a rerun
leaves nothing of the previous export beside it, an interrupted one leaves the previous byte-identical,
and a folder of foreign files or of another vehicle's export is refused (exit 2, one line)."""

import shutil
from pathlib import Path

import pytest

from cli_inprocess import run_cli
from quadopt import export as export_module

ROOT = Path(__file__).resolve().parents[1]


def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _export(capsys, out, *extra):
    return run_cli(capsys, "export-c", "--model", "fpv250", "--out", out, "--no-cost", *extra)


def test_a_rerun_replaces_the_package_whole(tmp_path, capsys):
    """An stm32f4 export, then a host one into the same folder: no firmware/ of the first (the host
    target has none), no build product of the first, no staging folder."""
    out = tmp_path / "pkg"
    assert _export(capsys, out).returncode == 0
    assert (out / "firmware").is_dir()
    (out / "libfpv250.a").write_bytes(b"built from the previous sources")  # as `make` leaves it
    (out / "src" / "fpv250_rhs.o").write_bytes(b"object")
    r = _export(capsys, out, "--target", "host")
    assert r.returncode == 0, r.stderr
    names = set(_tree(out))
    assert not (out / "firmware").exists() and "libfpv250.a" not in names and "src/fpv250_rhs.o" not in names
    assert {"Makefile", "README.md", "include/fpv250.h", "src/fpv250_rhs.c"} <= names
    listed = {line.strip() for line in r.stdout.splitlines() if line.startswith("  ")}
    assert listed == names - {".quadopt-result.json"}  # what it says it wrote is what is there
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []


def test_an_interrupted_export_leaves_the_previous_one_byte_identical(tmp_path, capsys, monkeypatch):
    out = tmp_path / "pkg"
    assert _export(capsys, out).returncode == 0
    before = _tree(out)
    real = export_module.export_package

    def half_then_ctrl_c(functions, out_dir, **kw):
        real(functions, out_dir, **kw)  # every file written into the staging folder ...
        raise KeyboardInterrupt  # ... then Ctrl-C before the export finishes

    monkeypatch.setattr(export_module, "export_package", half_then_ctrl_c)
    assert _export(capsys, out, "--target", "host").returncode == 130
    assert _tree(out) == before
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []


def test_foreign_files_and_another_vehicle_are_refused(tmp_path, capsys):
    project = tmp_path / "project"
    project.mkdir()
    (project / "main.c").write_text("int main(void) { return 0; }\n")
    r = _export(capsys, project)
    assert r.returncode == 2 and "did not write" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert _tree(project) == {"main.c": b"int main(void) { return 0; }\n"}

    out = tmp_path / "pkg"
    assert _export(capsys, out).returncode == 0
    other = tmp_path / "other.toml"
    shutil.copy(ROOT / "models" / "fpv250.toml", other)
    before = _tree(out)
    args = ["export-c", "--model", other, "--out", out, "--no-cost"]
    r = run_cli(capsys, *args)
    assert r.returncode == 2 and "--force" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert _tree(out) == before
    assert run_cli(capsys, *args, "--force").returncode == 0


def test_an_export_written_by_an_older_quadopt_is_replaced(tmp_path, capsys):
    """No `.quadopt-result.json`, only the names an export (and its build) leaves: taken as ours."""
    out = tmp_path / "pkg"
    assert _export(capsys, out).returncode == 0
    (out / ".quadopt-result.json").unlink()
    (out / "libfpv250.a").write_bytes(b"old build")
    assert _export(capsys, out).returncode == 0
    assert not (out / "libfpv250.a").exists()
