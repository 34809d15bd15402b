"""The one toolchain gate of the embedded and compiled tests: a missing tool skips the test, or fails
it when QUADOPT_REQUIRE_EMBEDDED is set (CI: a missing toolchain is a failure, not a skip)."""

import os

import pytest

from quadopt.codegen import firmware as fwm

REQUIRE = bool(os.environ.get("QUADOPT_REQUIRE_EMBEDDED"))


def need(*tools: str) -> None:
    """Skip (or, under QUADOPT_REQUIRE_EMBEDDED, fail) unless every tool of fwm.toolchain() is found."""
    found = fwm.toolchain()
    missing = [t for t in tools if not found[t]]
    if missing:
        if REQUIRE:
            pytest.fail(f"QUADOPT_REQUIRE_EMBEDDED is set but {missing} are missing")
        pytest.skip(f"toolchain missing: {missing}")
