"""The `quadopt` command run in-process for tests (a subprocess costs seconds of imports)."""

from types import SimpleNamespace

from quadopt.cli import main


def run_cli(capsys, *args):
    """Exit code, stdout and stderr of `quadopt ARGS` run through `quadopt.cli.main`."""
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return SimpleNamespace(returncode=rc, stdout=out.out, stderr=out.err)
