"""Every ```toml snippet in README.md loads with the loader of the README section it stands in.

A snippet is a complete file: the `## ...` heading above it picks the loader (problems, vehicles or
scenarios). A snippet under any other heading fails this test until the mapping below names it."""

import re
from pathlib import Path

import pytest

from quadopt.ocp.spec import load_problem
from quadopt.scenario import load_scenario
from quadopt.sweep import load_sweep
from quadopt.vehicle import load_vehicle

README = Path(__file__).resolve().parents[1] / "README.md"
LOADERS = {"Optimal-control problems": load_problem, "Vehicle files": load_vehicle, "Design sweeps": load_sweep,
           "Simulation scenarios": load_scenario}


def _snippets():
    """(heading, first line number, text) of every ```toml block."""
    heading, found, block, start = None, [], None, 0
    for n, line in enumerate(README.read_text().splitlines(), 1):
        if block is not None:
            if line.startswith("```"):
                found.append((heading, start, "\n".join(block) + "\n"))
                block = None
            else:
                block.append(line)
        elif line.startswith("```toml"):
            block, start = [], n
        elif line.startswith("## "):
            heading = line[3:].split("(")[0].strip()
    return found


def test_the_readme_has_toml_snippets():
    assert len(_snippets()) >= 1


@pytest.mark.parametrize("heading, line, text", _snippets(), ids=lambda v: str(v) if isinstance(v, int) else None)
def test_readme_toml_snippet_loads(heading, line, text, tmp_path, capsys):
    assert heading in LOADERS, f"README.md line {line}: a toml snippet under '## {heading}': name its loader"
    f = tmp_path / f"readme_line_{line}.toml"
    f.write_text(text)
    loaded = LOADERS[heading](f)
    assert loaded.path == str(f)
    assert capsys.readouterr().err == "", "the README shows the current schema (no deprecation notice)"
