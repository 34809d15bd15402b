"""Finding and reading the TOML data files (vehicles, problems, scenarios) by name or path."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent  # a wheel holds quadopt/models, quadopt/problems
REPO_ROOT = PACKAGE_DIR.parent  # a checkout (editable install) holds models/, problems/


def search_dirs(env_var: str, subdir: str) -> list[Path]:
    """Folders searched for `NAME.toml`: those in $env_var (os.pathsep-separated), ./subdir, then the
    installed package's copy and the repository's subdir, without repeats or missing folders."""
    dirs = [Path(p) for p in os.environ.get(env_var, "").split(os.pathsep) if p]
    dirs += [Path.cwd() / subdir, PACKAGE_DIR / subdir, REPO_ROOT / subdir]
    seen, unique = set(), []
    for d in dirs:
        if d.resolve() not in seen:
            seen.add(d.resolve())
            unique.append(d)
    return unique


def list_named(dirs: list[Path]) -> dict[str, Path]:
    """Name (file stem) -> file for every `*.toml` in `dirs`; the first folder wins."""
    found: dict[str, Path] = {}
    for d in dirs:
        for p in sorted(d.glob("*.toml")) if d.is_dir() else []:
            found.setdefault(p.stem, p)
    return found


def resolve(name_or_path: str | os.PathLike, dirs: list[Path], kind: str, error: type[Exception]) -> Path:
    """A path to an existing file, or a name looked up in `dirs`; `error` lists the known names."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or os.sep in str(name_or_path) or p.is_file():
        if not p.is_file():
            raise error(f"{p}: {kind} file not found")
        return p
    known = list_named(dirs)
    if str(name_or_path) not in known:
        raise error(f"unknown {kind} '{name_or_path}'; known: {', '.join(sorted(known)) or 'none'}")
    return known[str(name_or_path)]


def read_toml(path: Path, error: type[Exception]) -> dict:
    """Parse a TOML file; a syntax error becomes `error` naming the file."""
    try:
        return tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None
