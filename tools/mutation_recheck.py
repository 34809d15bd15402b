"""Re-check the survivors of a finished mutmut run against the current tests (tools/mutation.sh --recheck).

    python tools/mutation_recheck.py SCRATCH MODULE EQUIVALENTS_FILE PYTEST_ARGS_JSON TEST_FILE ...

A full run repeats every mutant once a test file changes (mutmut resets the verdicts of every function
the changed tests cover); on a busy machine that is an hour for a module. Tests added to kill the
survivors only need the survivors run again: each is one pytest run of TEST_FILEs in the run's
mutants folder with MUTANT_UNDER_TEST set, as mutmut's own workers do (mutants no test covered are
run against every test of the files). A failing run (exit 1), or one whose tests cannot be collected
with the mutant on (exit 2; the clean run collects them), is a kill and is recorded in the run's meta
file (exit code 1); the others keep their verdict. The module's
source must be the one the mutants were made from (else the names mean other mutants). Mutants listed
in EQUIVALENTS_FILE are not run.
"""

import json
import os
import subprocess
import sys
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
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    killed = []
    for name in survivors:
        env["MUTANT_UNDER_TEST"] = name
        # --tb=native as mutmut's workers: pytest's own tracebacks parse the mutated module's source
        # (every mutant of it, megabytes) for each frame, a minute per failing run on a busy machine
        proc = subprocess.run([sys.executable, "-m", "pytest", "--tb=native", "-x", "-q", "-p", "no:randomly",
                               *json.loads(pytest_args),
                               *tests], cwd=scratch_dir / "mutants", env=env, capture_output=True, text=True)
        if proc.returncode in (1, 2):  # failed, or the tests cannot even be collected with the mutant on
            killed.append(name)
            codes[name] = 1
        elif proc.returncode != 0:
            print(f"  {name}: pytest exit {proc.returncode} (left as it was)\n{proc.stdout[-400:]}")
        print(f"  {name}: {'killed' if proc.returncode in (1, 2) else 'survives'}", flush=True)
    meta_path.write_text(json.dumps(meta))
    print(f"{len(killed)} of {len(survivors)} survivors killed by the current tests")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
