"""Listing data files by name: one broken file is reported on its own line and the rest still listed."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable, Iterator

from ..errors import QuadoptError


def each_loaded(named: dict[str, Path], load: Callable, kind: str) -> Iterator[tuple[str, Path, object]]:
    """(name, path, load(path)) for every entry of `named` (name -> file) that loads; a file that does
    not (QuadoptError) gives `warning: KIND 'NAME' skipped: <the one-line error>` on stderr instead."""
    for name, path in named.items():
        try:
            item = load(path)
        except QuadoptError as e:
            print(f"warning: {kind} '{name}' skipped: {e}", file=sys.stderr)
            continue
        yield name, path, item
