#!/usr/bin/env bash
# Mutation testing of one quadopt module against its own test file(s), opt-in (never in pytest).
#
#   tools/mutation.sh [--resume] MODULE [TEST_FILE ...]     e.g. tools/mutation.sh rotations
#   tools/mutation.sh ocp/spec                               a module of a subpackage
#   tools/mutation.sh lqr/riccati tests/test_lqr.py          tests that live in another file
#   tools/mutation.sh -k "not model_show" vehicle           only the tests pytest -k selects
#
# MODULE is a file quadopt/MODULE.py (a subpackage module as ocp/spec); the tests default to
# tests/test_MODULE.py with '/' read as '_' (ocp/spec: tests/test_ocp_spec.py). The package, the
# data folders, pyproject.toml and only those tests are copied to a scratch folder
# ($QUADOPT_MUTATION_DIR/NAME, NAME being MODULE with '/' read as '.', default
# /tmp/quadopt-mutation/NAME), where mutmut (pip install
# -e '.[mutation]') runs under `nice -n 19` with $QUADOPT_MUTATION_JOBS workers (default 1) and the
# hypothesis profile "mutation" (fewer, derandomised examples). The score printed at the end does
# not count the mutants listed in tests/mutation/equivalent.txt. --resume keeps the scratch folder of
# an interrupted run (with fresh copies of the package and tests) and checks only the mutants without
# a result yet. --recheck re-runs only the survivors of the last run against the current tests
# (tools/mutation_recheck.py: one pytest run each in the run's folder, as mutmut's workers do) and
# prints the score again: after adding tests, instead of a full run that would repeat every mutant.
set -euo pipefail
# The whole script is one block, read before it runs: editing this file during a run (hours) cannot
# make bash read the rest of the new text at an old offset.
{
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
python="${PYTHON:-$here/.venv/bin/python}"
[ -x "$python" ] || python="$(command -v python3)"
resume=0
select=""
while [ $# -gt 0 ]; do
    case "$1" in
        --resume) resume=1; shift ;;
        --recheck) resume=2; shift ;;
        -k) [ $# -ge 2 ] || { echo "error: -k needs a pytest expression" >&2; exit 2; }; select="$2"; shift 2 ;;
        *) break ;;
    esac
done
if [ $# -lt 1 ]; then
    echo "usage: tools/mutation.sh [--resume|--recheck] [-k PYTEST_EXPR] MODULE [TEST_FILE ...]  (MODULE: quadopt/MODULE.py, e.g. rotations, ocp/spec)" >&2
    exit 2
fi
module="${1%.py}"; shift
module="${module#quadopt/}"
if [ ! -f "$here/quadopt/$module.py" ] || [ "$(basename "$module")" = __init__ ]; then
    echo "error: quadopt/$module.py: no such module; valid: $(cd "$here/quadopt" && find . -name '*.py' ! -name '__*' | sed 's|^\./||; s/\.py$//' | sort | tr '\n' ' ')" >&2
    exit 2
fi
dotted="${module//\//.}"  # ocp/spec -> ocp.spec: mutmut's names are quadopt.ocp.spec.x_...
tests=("$@")
[ ${#tests[@]} -gt 0 ] || tests=("tests/test_${module//\//_}.py")
for t in "${tests[@]}"; do
    [ -f "$here/$t" ] || { echo "error: $t: no such test file (name the tests: tools/mutation.sh $module TEST_FILE ...)" >&2; exit 2; }
done
"$python" -c "import mutmut" 2>/dev/null || {
    echo "error: mutmut is not installed: pip install -e '.[mutation]'" >&2; exit 2; }

scratch="${QUADOPT_MUTATION_DIR:-/tmp/quadopt-mutation}/$dotted"
if [ $resume = 2 ]; then
    [ -f "$scratch/mutants/quadopt/$module.py.meta" ] || { echo "error: no finished run in $scratch to re-check" >&2; exit 2; }
    # the same code (docstrings aside, which mutmut does not mutate), or the names mean other mutants
    "$python" - "$here/quadopt/$module.py" "$scratch/quadopt/$module.py" <<'PY' || {
import ast, sys
def code(path):
    tree = ast.parse(open(path).read())
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) and isinstance(
                getattr(body[0], "value", None), ast.Constant) and isinstance(body[0].value.value, str):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)
sys.exit(code(sys.argv[1]) != code(sys.argv[2]))
PY
        echo "error: quadopt/$module.py changed since the run in $scratch (not only docstrings): its mutant names mean other mutants; run again" >&2; exit 2; }
    for t in "${tests[@]}"; do cp "$here/$t" "$scratch/tests/"; cp "$here/$t" "$scratch/mutants/tests/"; done
    find "$here/tests" -maxdepth 1 -name '*.py' ! -name 'test_*' -exec cp {} "$scratch/mutants/tests/" \;
    args='["-p", "no:cacheprovider"]'
    [ -z "$select" ] || args="[\"-p\", \"no:cacheprovider\", \"-k\", \"$select\"]"
    export QUADOPT_HYPOTHESIS_PROFILE=mutation QUADOPT_HYPOTHESIS_EXAMPLES="${QUADOPT_HYPOTHESIS_EXAMPLES:-10}"
    nice -n 19 "$python" "$here/tools/mutation_recheck.py" "$scratch" "$dotted" "$here/tests/mutation/equivalent.txt" "$args" "${tests[@]}"
    nice -n 19 "$python" "$here/tools/mutation_score.py" "$scratch/mutants" "$dotted" "$here/tests/mutation/equivalent.txt"
    exit 0
fi
[ $resume = 1 ] || rm -rf "$scratch"  # (--recheck exited above)
rm -rf "$scratch/quadopt" "$scratch/tests" "$scratch/models" "$scratch/problems"
mkdir -p "$scratch/tests"
cp -r "$here/quadopt" "$here/models" "$here/problems" "$here/pyproject.toml" "$scratch/"
find "$scratch/quadopt" -name __pycache__ -prune -exec rm -rf {} +
# conftest.py and the helper modules the test files import (cli_inprocess.py, ...), not other tests
find "$here/tests" -maxdepth 1 -name '*.py' ! -name 'test_*' -exec cp {} "$scratch/tests/" \;
# Mutate only MODULE (mutmut would otherwise generate mutants of the whole package, minutes of work).
# -k EXPR: only the tests pytest -k selects (e.g. -k 'not model_show' leaves out tests that spend a
# minute in subprocesses, so that a run fits on a busy machine; say so next to the score).
"$python" - "$scratch/pyproject.toml" "$module" "$select" <<'PY'
import json, sys, tomllib
path, module, select = sys.argv[1:]
text = open(path).read()
mutmut = tomllib.loads(text)["tool"]["mutmut"]
assert "[tool.mutmut]\n" in text and "only_mutate" not in mutmut
lines = f'only_mutate = ["quadopt/{module}.py"]\n'
if select:
    old = next(line for line in text.splitlines() if line.startswith("pytest_add_cli_args"))
    text = text.replace(old + "\n", "")
    lines += f"pytest_add_cli_args = {json.dumps(mutmut.get('pytest_add_cli_args', []) + ['-k', select])}\n"
open(path, "w").write(text.replace("[tool.mutmut]\n", "[tool.mutmut]\n" + lines, 1))
PY
for t in "${tests[@]}"; do cp "$here/$t" "$scratch/tests/"; done

cd "$scratch"
export QUADOPT_HYPOTHESIS_PROFILE=mutation
export QUADOPT_HYPOTHESIS_EXAMPLES="${QUADOPT_HYPOTHESIS_EXAMPLES:-10}"  # test_rotations's own number of examples
# No mutant names: mutmut then runs every mutant of only_mutate that has no result yet (--resume).
nice -n 19 "$python" -m mutmut run --max-children "${QUADOPT_MUTATION_JOBS:-1}" \
    >> "$scratch/mutmut-run.log" 2>&1 || { tail -30 "$scratch/mutmut-run.log" >&2; exit 1; }
nice -n 19 "$python" "$here/tools/mutation_score.py" "$scratch/mutants" "$dotted" "$here/tests/mutation/equivalent.txt"
exit 0
}
