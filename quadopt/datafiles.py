"""Finding and reading the TOML data files (vehicles, problems, scenarios) by name or path."""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent  # a wheel holds quadopt/models, quadopt/problems
REPO_ROOT = PACKAGE_DIR.parent  # a checkout (editable install) holds models/, problems/


def search_dirs(env_var: str, subdir: str) -> list[Path]:
    """Folders searched for `NAME.toml`, first match wins: those in $env_var (os.pathsep-separated),
    ./subdir, then the installed package's copy and the repository's subdir, without repeats or
    missing folders."""
    dirs = [Path(p) for p in os.environ.get(env_var, "").split(os.pathsep) if p]
    dirs += [Path.cwd() / subdir, PACKAGE_DIR / subdir, REPO_ROOT / subdir]
    seen, unique = set(), []
    for d in dirs:
        try:
            key = d.resolve()
        except (OSError, RuntimeError):  # a too long or looping entry in $env_var: not a folder
            continue
        if key not in seen:
            seen.add(key)
            unique.append(d)
    return unique


def _stat_kind(p: Path) -> str:
    """"file", "folder", "missing", or the OS's reason it cannot be looked at (e.g. name too long)."""
    try:
        st = p.stat()
    except FileNotFoundError:
        return "missing"
    except NotADirectoryError:
        return "missing"
    except OSError as e:
        return e.strerror or str(e)
    return "folder" if stat.S_ISDIR(st.st_mode) else "file"


def is_file(p: Path) -> bool:
    """Path.is_file that is False, not an OSError, for a path the OS cannot look at (name too long)."""
    return _stat_kind(Path(p)) == "file"


def list_all(dirs: list[Path]) -> dict[str, list[Path]]:
    """Name (file stem) -> every `NAME.toml` in `dirs`, in search order: the first one is used, the
    others are shadowed by it."""
    found: dict[str, list[Path]] = {}
    for d in dirs:
        if _stat_kind(d) != "folder":
            continue
        for p in sorted(d.glob("*.toml")):
            found.setdefault(p.stem, []).append(p)
    return found


def list_named(dirs: list[Path]) -> dict[str, Path]:
    """Name (file stem) -> file for every `*.toml` in `dirs`; the first folder wins."""
    return {name: paths[0] for name, paths in list_all(dirs).items()}


def resolve(name_or_path: str | os.PathLike, dirs: list[Path], kind: str, error: type[Exception]) -> Path:
    """A path to an existing file, or a name looked up in `dirs`; `error` lists the known names.

    A string is a path when it ends in `.toml`, holds a path separator or names an existing file;
    otherwise it is a name (a folder `hop` in the working directory does not hide the problem `hop`)."""
    text = str(name_or_path)
    p = Path(name_or_path)
    where = _stat_kind(p)
    if p.suffix == ".toml" or os.sep in text or (os.altsep and os.altsep in text) or where == "file":
        if where == "folder":
            raise error(f"{p}: expected a {kind} file (.toml), but it is a folder")
        if where == "missing":
            raise error(f"{p}: {kind} file not found")
        if where != "file":
            raise error(f"{p}: cannot open the {kind} file ({where})")
        return p
    known = list_named(dirs)
    if text not in known:
        hint = f" (the folder '{text}' here is not a {kind} file)" if where == "folder" else ""
        raise error(f"unknown {kind} '{_short(text)}'{hint}; known: {', '.join(sorted(known)) or 'none'}")
    return known[text]


def _short(text: str, n: int = 80) -> str:
    return text if len(text) <= n else text[:n] + f"... ({len(text)} characters)"


def read_toml(path: Path, error: type[Exception]) -> dict:
    """Parse a UTF-8 TOML file (a byte-order mark is accepted); a file that cannot be read, is not
    text or is not TOML becomes `error` naming the file."""
    try:
        raw = Path(path).read_bytes()
    except IsADirectoryError:
        raise error(f"{path}: expected a TOML file, but it is a folder") from None
    except OSError as e:
        raise error(f"{path}: cannot read the file ({e.strerror or e})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise error(f"{path}: expected a UTF-8 TOML text file, but byte {e.start} is 0x{raw[e.start]:02x} "
                    f"(a binary file?)") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None
