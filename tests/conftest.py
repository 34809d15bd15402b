"""Shared pytest fixtures."""

import pytest


@pytest.fixture(scope="session", autouse=True)
def codegen_cache_dir(tmp_path_factory):
    """One compiled-code cache per test session (QUADOPT_CACHE_DIR), so a session compiles each
    function once and never touches the user's ~/.cache/quadopt."""
    path = tmp_path_factory.mktemp("codegen_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("QUADOPT_CACHE_DIR", str(path))
        yield path
