"""Shared pytest fixtures, and the hypothesis profile of mutation runs."""

import os
import signal

import pytest
from hypothesis import settings

# tools/mutation.sh sets QUADOPT_HYPOTHESIS_PROFILE=mutation: derandomised examples (every mutant
# meets the same ones), no example database, no deadline (the CPU is shared), fewer examples where a
# test does not set its own number.
settings.register_profile("mutation", max_examples=20, derandomize=True, database=None, deadline=None)
if os.environ.get("QUADOPT_HYPOTHESIS_PROFILE"):
    settings.load_profile(os.environ["QUADOPT_HYPOTHESIS_PROFILE"])

# A test run started in the background (`pytest &`, nohup, some CI runners) inherits SIGINT ignored,
# and every quadopt child would then ignore the Ctrl-C the interrupt tests send. The tests stand for a
# user at a terminal: give this process Python's own handler, so children start with the default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session", autouse=True)
def codegen_cache_dir(tmp_path_factory):
    """One compiled-code cache per test session (QUADOPT_CACHE_DIR), so a session compiles each
    function once and never touches the user's ~/.cache/quadopt."""
    path = tmp_path_factory.mktemp("codegen_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("QUADOPT_CACHE_DIR", str(path))
        yield path
