"""Mutation score of one module from a finished mutmut run (called by tools/mutation.sh).

    python tools/mutation_score.py MUTANTS_DIR MODULE EQUIVALENTS_FILE      (MODULE: rotations, ocp.spec, ...)

Killed = killed, timeout or crash. The score is killed / (mutants - listed), where the listed
mutants are the lines `NAME  CATEGORY: reason` of EQUIVALENTS_FILE, CATEGORY being `equivalent`
(computes the same) or `import-time` (code that runs once at import, before mutmut activates a mutant,
so no test can see it). Listed mutants that no longer exist, or that the tests kill, are reported (the
list is out of date) and not taken out. The diff of every survivor is
written to MUTANTS_DIR/../survivors-MODULE.txt.
"""

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

KILLED = {1: "killed", 3: "killed", 36: "timeout", 24: "timeout", -24: "timeout", 152: "timeout",
          255: "timeout", -11: "crash", -9: "crash"}
NOT_KILLED = {0: "survived", 5: "no tests", 33: "no tests", 35: "suspicious", None: "not checked"}


def load_equivalents(path: Path, module: str) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines() if path.exists() else []:
        line = line.strip()
        if line and not line.startswith("#") and line.startswith(f"quadopt.{module}."):
            name, _, reason = line.partition(" ")
            reason = reason.strip()
            if reason.split(":", 1)[0] not in ("equivalent", "import-time"):
                raise SystemExit(f"error: {path}: {name}: expected 'equivalent: reason' or 'import-time: reason'")
            out[name] = reason
    return out


def main(mutants_dir: str, module: str, equivalents_file: str) -> int:
    mutants = Path(mutants_dir)
    meta = json.loads((mutants / "quadopt" / f"{module.replace('.', '/')}.py.meta").read_text())
    codes = meta["exit_code_by_key"]
    equivalent = load_equivalents(Path(equivalents_file), module)
    status = {k: KILLED.get(c) or NOT_KILLED.get(c, f"exit {c}") for k, c in codes.items()}
    counts = Counter(status.values())
    stale = [k for k in equivalent if k not in codes]
    killed_equivalent = [k for k in equivalent if status.get(k) in ("killed", "timeout", "crash")]
    listed = [k for k in equivalent if k in codes and k not in killed_equivalent]
    n_eq = len(listed)
    by_category = Counter(equivalent[k].split(":", 1)[0] for k in listed)
    n_killed = sum(1 for s in status.values() if s in ("killed", "timeout", "crash"))
    survivors = sorted(k for k, s in status.items() if s not in ("killed", "timeout", "crash")
                       and k not in equivalent)
    denom = len(codes) - n_eq
    listed_text = ", ".join(f"{v} {k}" for k, v in sorted(by_category.items())) or "none"
    print(f"quadopt/{module.replace('.', '/')}.py: {len(codes)} mutants, {n_killed} killed, {n_eq} listed ({listed_text}), "
          f"{len(survivors)} not killed ({', '.join(f'{v} {k}' for k, v in sorted(counts.items()))})")
    print(f"score {100 * n_killed / len(codes):.1f} % of all mutants; "
          f"{100 * n_killed / max(denom, 1):.1f} % without the listed ones ({n_killed}/{denom})")
    for k in stale:
        print(f"equivalent list: {k} is not a mutant of this run (renumbered? update the list)")
    for k in killed_equivalent:
        print(f"equivalent list: {k} is killed, so it is not equivalent (update the list)")
    report = mutants.parent / f"survivors-{module}.txt"
    with report.open("w") as fh:
        for k in survivors:
            if status[k] != "survived":  # no tests, not checked, suspicious: the name says enough (mutmut show is slow)
                fh.write(f"## {k} ({status[k]})\n")
                continue
            diff = subprocess.run([sys.executable, "-m", "mutmut", "show", k], cwd=mutants.parent,
                                  capture_output=True, text=True).stdout
            fh.write(f"## {k} ({status[k]})\n{diff}\n")
    if survivors:
        print(f"survivors (diffs in {report}):")
        for k in survivors:
            print(f"  {k} ({status[k]})")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
