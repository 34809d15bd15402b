"""Sweep files (`problems/sweeps/*.toml`) -> `Sweep`: the problem, the parameters, every task.

    schema_version = 1
    name = "hop-mass-tw"
    description = "..."
    problem = "hop"              # a problem name or a .toml path (relative to the sweep file)
    intervals = 30               # optional: the problem's grid otherwise
    solver = "ipopt"             # or "fatrop"
    compiled = "auto"            # true | false | "auto": C code, the vehicle's values as runtime
                                 # inputs when only those are swept (mass, inertia scale, thrust, torque ratio)
    outputs = ["final_time_s", "energy_J"]   # the first is the main output (plotted)
    warm_start = false           # start each task from its nearest finished neighbour

    [grid]                       # every combination, in this order; or
    vehicle.mass_kg = [0.30, 0.34, 0.40]
    vehicle.thrust_to_weight = [2.0, 3.0]

    [random]                     # `samples` draws with numpy's default_rng(seed)
    seed = 1
    samples = 50
    vehicle.mass_kg = { uniform = [0.289, 0.391] }     # or { normal = [mean, std] }

A tracking study (quadopt.sweep.tracking) has a `[tracking]` table (thrust_reserve, rate_hz,
within_m): the problem is planned once and each sample flies it with TVLQR; its parameters are
`mismatch.*` and its outputs the tracking ones (max_deviation_m first by default).

Every sample is checked through the vehicle and problem loaders before any task starts, so a bad
value (a negative mass among random samples) is one error naming the samples and their values.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import datafiles
from ..errors import QuadoptError
from ..ocp.interval import RUNTIME_PARAMETERS
from ..ocp.spec import problems_dirs, resolve_problem_path
from ..vehicle import parse_vehicle, resolve_vehicle_path
from . import overlay, tracking

SCHEMA_VERSION = 1
OUTPUTS = ("objective", "final_time_s", "energy_J", "solve_time_s", "iterations", "max_resimulation_error_m")
_TOP = {"schema_version", "name", "description", "problem", "intervals", "solver", "compiled", "outputs",
        "warm_start", "grid", "random", "tracking"}
_DISTRIBUTIONS = ("uniform", "normal")
MAX_BAD_SHOWN = 5
# swept vehicle values the compiled step takes at run time (quadopt.ocp.interval): mass, diagonal
# inertia, torque/thrust ratio and thrust coefficient are its inputs, the thrust limit only bounds u
RUNTIME_VEHICLE_PARAMETERS = ("mass_kg", "inertia_scale", "torque_to_thrust_m", "thrust_max_N", "thrust_to_weight")


class SweepError(QuadoptError):
    """A sweep file is missing, malformed or gives invalid samples."""


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: `tasks` are plain dicts (picklable, JSON-able), one per sample."""

    name: str
    description: str
    path: str
    problem_path: str
    vehicle_path: str
    problem_data: dict
    vehicle_data: dict
    intervals: int | None
    solver: str
    compiled: bool | str  # True, False or RUNTIME_PARAMETERS (C code taking the vehicle values at run time)
    outputs: tuple
    warm_start: bool
    kind: str  # "grid" | "random"
    parameters: tuple  # dotted names, in file order
    samples: tuple  # one {parameter: value} per task
    tracking: dict | None = None  # a tracking study's settings (quadopt.sweep.tracking), else None

    @property
    def main_output(self) -> str:
        """The first of `outputs` (e.g. final_time_s): the one the sweep plots."""
        return self.outputs[0]

    def tasks(self) -> list[dict]:
        """One task per sample: everything a worker needs (no file access to the sweep folder)."""
        base = {"problem_path": self.problem_path, "vehicle_path": self.vehicle_path,
                "problem_data": self.problem_data, "vehicle_data": self.vehicle_data,
                "intervals": self.intervals, "solver": self.solver, "compiled": self.compiled,
                "outputs": list(self.outputs)}
        if self.tracking is not None:  # the plan's arrays are added by the runner, once for all tasks
            base.update(tracking=dict(self.tracking), plan=None)
        return [{**base, "params": dict(s), "key": task_key(self, s)} for s in self.samples]


def _auto_compiled(parameters: tuple, vehicle_data: dict, vehicle_path, inputs: str, solver: str) -> bool | str:
    """C code with the vehicle's values as runtime inputs (one compile per worker) when every swept
    vehicle value is one of them; the VM when another is (the rotor layout: one compile per
    distinct vehicle costs more than the VM's slower solves on a small problem, measured 11 s
    against 0.55 s saved, and fatrop's oracle library holds the vehicle's numbers); plain C code
    when no vehicle value is swept."""
    swept = {p.split(".", 1)[1] for p in parameters if p.startswith("vehicle.")}
    if not swept:
        return True
    if solver == "fatrop":
        return False
    runtime = set(RUNTIME_VEHICLE_PARAMETERS)
    if inputs not in ("thrust", "wrench"):  # rotor-speed inputs: the thrust limit sets the rpm range in code
        runtime -= {"thrust_max_N", "thrust_to_weight"}
    if "inertia_scale" in swept:  # the runtime inputs are the diagonal; off-diagonal terms are code
        J = np.asarray(parse_vehicle(vehicle_data, str(vehicle_path)).inertia_kg_m2, float)
        if np.any(J != np.diag(np.diag(J))):
            runtime.discard("inertia_scale")
    return RUNTIME_PARAMETERS if swept <= runtime else False


def task_key(sweep: Sweep, params: dict) -> str:
    """sha256 (first 20 hex digits) of what determines a task's result: the problem and vehicle data,
    the grid, the solver and the sample's values. A rerun finds a finished task by this key."""
    what = {"problem": sweep.problem_data, "vehicle": sweep.vehicle_data, "intervals": sweep.intervals,
            "solver": sweep.solver, "params": params}
    if sweep.tracking is not None:
        what["tracking"] = sweep.tracking
    blob = json.dumps(what, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _flatten(table: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        # a known name ends the path, and so does a distribution: an unknown name is then named as written
        if (isinstance(v, dict) and name not in overlay.PARAMETERS + tracking.PARAMETERS
                and not set(v) & set(_DISTRIBUTIONS)):
            out.update(_flatten(v, f"{name}."))
        else:
            out[name] = v
    return out


def resolve_sweep_path(name_or_path: str | Path) -> Path:
    """A sweep file, or a name looked up in the `sweeps/` folder of every problem folder."""
    return datafiles.resolve(name_or_path, [d / "sweeps" for d in problems_dirs()], "sweep", SweepError)


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file or named sweep (SweepError naming the file and key on any mistake)."""
    path = resolve_sweep_path(path)
    data = datafiles.read_toml(path, SweepError)
    return parse_sweep(data, path)


def parse_sweep(data: dict, path: Path) -> Sweep:
    """Validate a parsed sweep table read from `path` (format in the module docstring): the problem and
    vehicle files it varies, the parameters (file keys, with their unit suffixes) and the samples;
    SweepError naming the file and key on any mistake."""
    def fail(key, expected):
        return SweepError(f"{path}: key '{key}': expected {expected}")

    unknown = set(data) - _TOP
    if unknown:
        raise fail(sorted(unknown)[0], f"one of {', '.join(sorted(_TOP))}")
    if data.get("schema_version", SCHEMA_VERSION) != SCHEMA_VERSION:
        raise fail("schema_version", str(SCHEMA_VERSION))
    if not isinstance(data.get("problem"), str):
        raise fail("problem", "a problem name or a path to a .toml file")
    problem = data["problem"]
    if problem.endswith(".toml") and not Path(problem).is_absolute():
        problem = str(path.parent / problem)
    try:
        problem_path = resolve_problem_path(problem)
    except QuadoptError as e:
        raise SweepError(f"{path}: key 'problem': {e}") from None
    problem_data = datafiles.read_toml(problem_path, SweepError)
    vehicle = problem_data.get("vehicle", "")
    try:
        if vehicle.endswith(".toml") and not Path(vehicle).is_absolute():
            vehicle = str(Path(problem_path).parent / vehicle)
        vehicle_path = resolve_vehicle_path(vehicle)
    except (QuadoptError, AttributeError) as e:
        raise SweepError(f"{path}: the problem's vehicle: {e}") from None
    vehicle_data = datafiles.read_toml(vehicle_path, SweepError)

    intervals = data.get("intervals")
    if intervals is not None and (not isinstance(intervals, int) or isinstance(intervals, bool) or intervals < 2):
        raise fail("intervals", "an integer >= 2")
    solver = data.get("solver", "ipopt")
    if solver not in ("ipopt", "fatrop"):
        raise fail("solver", "'ipopt' or 'fatrop'")
    compiled = data.get("compiled", "auto")
    if compiled not in (True, False, "auto"):
        raise fail("compiled", "true, false or \"auto\"")
    track = tracking.parse_tracking(data["tracking"], fail) if "tracking" in data else None
    known = tracking.OUTPUTS if track else OUTPUTS
    outputs = data.get("outputs", [known[0]])
    if not isinstance(outputs, list) or not outputs or any(o not in known for o in outputs):
        raise fail("outputs", f"a non-empty list of {', '.join(known)}")
    warm = data.get("warm_start", False)
    if not isinstance(warm, bool):
        raise fail("warm_start", "true or false")
    if track and warm:
        raise fail("warm_start", "false in a tracking study (the plan is solved once)")
    names = tracking.PARAMETERS if track else overlay.PARAMETERS

    if ("grid" in data) == ("random" in data):
        raise fail("grid", "exactly one of a [grid] or a [random] table")
    kind = "grid" if "grid" in data else "random"
    parameters, samples = (_grid if kind == "grid" else _random)(data[kind], fail, names)
    if compiled == "auto" and track:
        # every sample flies a differently scaled plant: one C compile per task would cost more
        # than the VM's slower closed loop
        compiled = False
    elif compiled == "auto":
        compiled = _auto_compiled(parameters, vehicle_data, vehicle_path, problem_data.get("inputs", "thrust"), solver)
    sweep = Sweep(name=str(data.get("name", path.stem)), description=str(data.get("description", "")), path=str(path),
                  problem_path=str(problem_path), vehicle_path=str(vehicle_path), problem_data=problem_data,
                  vehicle_data=vehicle_data, intervals=intervals, solver=solver, compiled=compiled,
                  outputs=tuple(outputs), warm_start=warm, kind=kind, parameters=parameters, samples=samples,
                  tracking=track)
    _check_samples(sweep)
    return sweep


def _check_names(names, fail, kind, known):
    for name in names:
        if name not in known:
            hint = " (a tracking study varies the mismatch only)" if known is tracking.PARAMETERS else ""
            raise fail(f"{kind}.{name}", f"a parameter among {', '.join(known)}{hint}")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _grid(table: dict, fail, known) -> tuple:
    flat = _flatten(table)
    if not flat:
        raise fail("grid", "at least one parameter with a list of values")
    _check_names(flat, fail, "grid", known)
    for name, values in flat.items():
        if not isinstance(values, list) or not values or not all(_number(v) for v in values):
            raise fail(f"grid.{name}", "a non-empty list of numbers")
    names = tuple(flat)
    samples = tuple(dict(zip(names, map(float, combo))) for combo in itertools.product(*flat.values()))
    return names, samples


def _random(table: dict, fail, known) -> tuple:
    table = dict(table)
    seed, n = table.pop("seed", None), table.pop("samples", None)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise fail("random.seed", "an integer (the samples are reproducible)")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise fail("random.samples", "an integer >= 1")
    flat = _flatten(table)
    if not flat:
        raise fail("random", "at least one parameter with a distribution")
    _check_names(flat, fail, "random", known)
    rng = np.random.default_rng(seed)
    columns = {}
    for name, dist in flat.items():
        ok = isinstance(dist, dict) and len(dist) == 1 and next(iter(dist)) in _DISTRIBUTIONS
        args = next(iter(dist.values())) if ok else None
        if not ok or not isinstance(args, list) or len(args) != 2 or not all(_number(a) for a in args):
            raise fail(f"random.{name}", "{ uniform = [low, high] } or { normal = [mean, std] }")
        kind, (a, b) = next(iter(dist)), args
        if (kind == "uniform" and not a < b) or (kind == "normal" and not b > 0):
            raise fail(f"random.{name}", "low < high (uniform) or std > 0 (normal)")
        columns[name] = rng.uniform(a, b, n) if kind == "uniform" else rng.normal(a, b, n)
    names = tuple(flat)
    return names, tuple({k: float(columns[k][i]) for k in names} for i in range(n))


def _check_samples(sweep: Sweep) -> None:
    """Every sample through the loaders; one error listing the offending samples and values. A
    problem no sample changes (a vehicle sweep, a tracking study) is checked once, here too."""
    if not any(p.startswith("problem.") for p in sweep.parameters):
        overlay.check_problem(sweep.problem_data, sweep.problem_path)
    bad = []
    for i, s in enumerate(sweep.samples):
        try:
            if sweep.tracking is not None:
                tracking.mismatch(s)
            else:
                overlay.check(sweep.vehicle_data, sweep.vehicle_path, sweep.problem_data, sweep.problem_path, s)
        except QuadoptError as e:
            bad.append((i, s, str(e)))
    if bad:
        shown = "; ".join(f"sample {i} " + ", ".join(f"{k}={v:.6g}" for k, v in s.items()) for i, s, _ in bad[:MAX_BAD_SHOWN])
        more = f" (and {len(bad) - MAX_BAD_SHOWN} more)" if len(bad) > MAX_BAD_SHOWN else ""
        raise SweepError(f"{sweep.path}: [{sweep.kind}]: {len(bad)} of {len(sweep.samples)} samples are invalid: "
                         f"{shown}{more}; first reason: {bad[0][2]}")
