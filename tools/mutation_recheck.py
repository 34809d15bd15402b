"""Re-check the survivors of a finished mutmut run against the current tests (tools/mutation.sh --recheck).

    python tools/mutation_recheck.py SCRATCH MODULE EQUIVALENTS_FILE PYTEST_ARGS_JSON TEST_FILE ...

A full run repeats every mutant once a test file changes (mutmut resets the verdicts of every function
the changed tests cover); on a busy machine that is an hour for a module. Tests added to kill the
survivors only need the survivors run again: each is one pytest run of TEST_FILEs in the run's
mutants folder with the mutant switched on, in a child forked from a process that collected the tests
once, as mutmut's own workers do (mutants no test covered are run against every test of the files). A failing run (exit 1), or one whose tests cannot be collected
with the mutant on (exit 2; the clean run collects them), is a kill and is recorded in the run's meta
file (exit code 1); the others keep their verdict. The module's
source must be the one the mutants were made from (else the names mean other mutants). Mutants listed
in EQUIVALENTS_FILE are not run.
"""

import json
import os
import sys
import tempfile
from pathlib import Path


def main(scratch: str, module: str, equivalents: str, pytest_args: str, *tests: str) -> int:
    scratch_dir = Path(scratch)
    rel = f"quadopt/{module.replace('.', '/')}.py"
    meta_path = scratch_dir / "mutants" / f"{rel}.meta"
    meta = json.loads(meta_path.read_text())
    codes = meta["exit_code_by_key"]
    listed = {line.split()[0] for line in Path(equivalents).read_text().splitlines()
              if line.strip() and not line.startswith("#")}
    # survived, or no test covered it; the listed ones are not counted anyway
    survivors = sorted(k for k, c in codes.items() if c in (0, 5, 33) and k not in listed)
    print(f"{rel}: re-checking {len(survivors)} survivors against {', '.join(tests)}")
    # As mutmut's workers: the parent imports the mutated package and collects the tests once, and each
    # mutant runs in a forked child with it switched on (a fresh interpreter per mutant spends most of
    # its time importing casadi). --tb=native as theirs: pytest's own tracebacks parse the mutated
    # module's source (every mutant of it, megabytes) for each frame.
    mutants = scratch_dir / "mutants"
    os.chdir(mutants)
    sys.path.insert(0, str(mutants))
    os.environ["PYTHONDONTWRITEBYTECODE"] = "1"
    import pytest
    from mutmut.mutation.trampoline import set_mutant_under_test
    selection = [*json.loads(pytest_args), *tests]
    with tempfile.TemporaryFile("w+") as log:
        _quiet(log, lambda: pytest.main(["--collect-only", "-q", *selection]))
    killed = []
    for name in survivors:
        with tempfile.TemporaryFile("w+") as log:
            pid = os.fork()
            if pid == 0:
                set_mutant_under_test(name)
                os._exit(int(_quiet(log, lambda: pytest.main(["--tb=native", "-x", "-q", "-p", "no:randomly",
                                                                   *selection]))))
            code = os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
            log.seek(0)
            tail = log.read()[-400:]
        if code in (1, 2):  # failed, or the tests cannot even be collected with the mutant on
            killed.append(name)
            codes[name] = 1
        elif code != 0:
            print(f"  {name}: pytest exit {code} (left as it was)\n{tail}")
        print(f"  {name}: {'killed' if code in (1, 2) else 'survives'}", flush=True)
    meta_path.write_text(json.dumps(meta))
    print(f"{len(killed)} of {len(survivors)} survivors killed by the current tests")
    return 0


def _quiet(log, run):
    """run() with the process's stdout and stderr (file descriptors 1, 2) written to log."""
    sys.stdout.flush(), sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    os.dup2(log.fileno(), 1), os.dup2(log.fileno(), 2)
    try:
        return run()
    finally:
        sys.stdout.flush(), sys.stderr.flush()
        os.dup2(saved[0], 1), os.dup2(saved[1], 2)
        os.close(saved[0]), os.close(saved[1])


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
