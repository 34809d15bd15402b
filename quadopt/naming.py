"""Names in data files are free text; identifiers for C and CasADi are derived from them here.

A `name` key (of a problem, vehicle or scenario) may hold spaces, accents or punctuation: it is a
label. It must not hold a path separator, since results are written to `results/<kind>/NAME`.
C symbols and CasADi Function names need `[A-Za-z][A-Za-z0-9_]*` without double underscores;
`c_identifier` maps any text onto that, keeping the old `-` -> `_` spelling for plain names (so the
compile cache keys of the shipped problems do not change) and adding a short hash of the original
text whenever characters were dropped, so that distinct names stay distinct.
"""

from __future__ import annotations

import hashlib
import re

_CASADI_KEYWORDS = ("null", "jac", "hess")  # not valid as Function names
_MAX_IDENTIFIER = 64  # characters kept from the text before the hash: symbol names stay readable


def name_error(value: object) -> str | None:
    """What is wrong with `value` as a `name` key, or None when it is a usable name."""
    if not isinstance(value, str) or not value.strip():
        return "a non-empty string"
    if "/" in value or "\\" in value or value.strip() in (".", ".."):
        return "a name without path separators ('/' or '\\') and not '.' or '..' (it names the results folder)"
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in value):
        return "a name without control characters (newlines, tabs, NUL)"
    return None


def c_identifier(text: str) -> str:
    """A C identifier / CasADi Function name made from `text` (deterministic, never empty).

    `ocp_hop-energy` -> `ocp_hop_energy`; `ocp_my hop` -> `ocp_my_hop_<8 hex digits of a hash>`."""
    plain = text.replace("-", "_")
    ident = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9]+", "_", text)).strip("_")
    if (ident != plain or len(ident) > _MAX_IDENTIFIER or not ident[:1].isalpha()
            or ident in _CASADI_KEYWORDS):
        digest = hashlib.sha1(text.encode("utf-8", "surrogatepass")).hexdigest()[:8]
        ident = "_".join(p for p in (ident[:_MAX_IDENTIFIER].strip("_"), digest) if p)
        if not ident[:1].isalpha():
            ident = "q_" + ident
    return ident
