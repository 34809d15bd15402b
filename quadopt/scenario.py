"""Simulation scenarios as data: `problems/simulate/*.toml` -> a validated Scenario.

Keys: schema_version (1), name, description, vehicle (name or path), attitude, inputs, duration_s (s),
step_s (s, a whole number of steps in duration_s), method (a name in quadopt.integrators.TABLEAUS),
optional substeps (1) and switching (true: Euler-123 models switch to the 121 sequence near
theta = ±90°), a table [initial] of states by name (SI; the others are hover), and [[schedule]]
entries {from_s, u} of piecewise-constant inputs within the vehicle's limits, from_s (s) strictly
increasing in [0, duration_s). A mistake raises ProblemError `FILE: key 'KEY': expected ..., got ...`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import datafiles, limits, naming
from .attitude import SINGULARITY_MARGIN_DEG
from .dynamics import Model, build_model
from .errors import ProblemError, QuadoptError
from .integrators import TABLEAUS
from .schema import Checker, Field, is_number
from .vehicle import load_vehicle

SCHEMA_VERSION = 1
_FIELDS = (
    Field("schema_version", "integer", what=f"the integer {SCHEMA_VERSION}"),
    Field("name", "string"), Field("description", "string"),
    Field("vehicle", "string", what="a vehicle name (see `quadopt models`) or file path"),
    Field("attitude", "string"), Field("inputs", "string"),
    Field("duration_s", "number", unit="s", lo=0, lo_open=True),
    Field("step_s", "number", unit="s", lo=0, lo_open=True),
    Field("method", "string", choices=tuple(TABLEAUS), what=f"an integration method, one of {', '.join(TABLEAUS)}"),
    Field("substeps", "integer", default=1, lo=1),
    Field("switching", "bool", default=True),
    Field("initial", "table", default={}, what="a table of states by name (SI units)"),
    Field("schedule", "array", default=[], what="an array of tables [[schedule]] with from_s and u"),
)

# An initial attitude within SINGULARITY_MARGIN_DEG (deg) of its Euler singularity is rejected when the
# model cannot leave the sequence: there the angle rates divide by ~0 (at the singularity the first step
# is NaN). attitude kind -> how to avoid it, in this file's keys:
_AVOID = {
    "euler121": 'use attitude = "euler123" (with switching = true it flies through theta = ±90 deg) or '
                '"quaternion"; switching applies to euler123 only',
    "euler123": 'set switching = true or use attitude = "quaternion"',
}


# Memory per simulated step, checked before anything is allocated (quadopt.limits): measured with the
# hover-step scenario stretched to 500,000 steps, 0.92 GB peak (inputs, trajectory, CSV text, plot).
BYTES_PER_STEP = 2_000
# A fixed cap as well: those 500,000 steps took 4.4 minutes with the CSV and the plot.
MAX_STEPS = 1_000_000


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; `model()` builds its Model, `x0()` and `input_schedule()` its data.
    Times in s; `schedule` holds (from_s, u) pairs, u in the model's input units."""

    name: str
    description: str
    path: str
    vehicle: str
    attitude: str
    inputs: str
    duration_s: float
    step_s: float
    method: str
    substeps: int
    switching: bool
    initial: dict
    schedule: tuple[tuple[float, tuple[float, ...]], ...]

    def model(self) -> Model:
        """The scenario's `build_model`: its vehicle file (a relative path is relative to the scenario
        file), attitude and input kind; states x y z (m, NED), u v w (m/s, body FRD), attitude, p q r (rad/s)."""
        return build_model(load_vehicle(self._vehicle_ref()), self.attitude, self.inputs)

    def _vehicle_ref(self) -> str:
        ref = Path(self.vehicle)
        if ref.suffix == ".toml" and not ref.is_absolute():
            return str(Path(self.path).parent / ref)
        return self.vehicle

    def x0(self, model: Model) -> np.ndarray:
        """Initial state: at rest, level, heading north, with the [initial] states (SI units) set by name
        (unchecked here: the loader refuses a start at a singularity with a message naming the key)."""
        x = model.layout.pack()
        for name, value in self.initial.items():
            if name not in model.state_names:
                raise ProblemError(f"{self.path}: key 'initial.{name}': expected a state name, one of "
                                   f"{', '.join(model.state_names)}, got {name!r}")
            x[model.state_names.index(name)] = value
        return x

    def input_schedule(self, model: Model) -> np.ndarray:
        """(K, nu) inputs, one row per step of step_s seconds; before the first entry, hover inputs."""
        n_steps = int(round(self.duration_s / self.step_s))
        times = np.arange(n_steps) * self.step_s
        u = np.tile(model.u_hover, (n_steps, 1))
        for from_s, values in self.schedule:
            u[times >= from_s - 1e-12] = values
        return u


def scenario_dirs() -> list[Path]:
    """Folders searched for scenarios: $QUADOPT_SCENARIOS, ./problems/simulate, the repository's."""
    return datafiles.search_dirs("QUADOPT_SCENARIOS", os.path.join("problems", "simulate"))


def list_scenarios() -> dict[str, Path]:
    """Name -> file of every scenario in `scenario_dirs()` (the first folder wins)."""
    return datafiles.list_named(scenario_dirs())


def load_scenario(name_or_path: str | os.PathLike) -> Scenario:
    """Load a scenario by name (see `list_scenarios`) or path; ProblemError names file and key."""
    p = datafiles.resolve(name_or_path, scenario_dirs(), "scenario", ProblemError)
    data = datafiles.read_toml(p, ProblemError)

    c = Checker(str(p), ProblemError)
    fail = c.fail
    values = c.table(data, _FIELDS)
    c.check(naming.name_error(values["name"]) is None, "name", naming.name_error(values["name"]), repr(values["name"]))
    c.check(values["schema_version"] == SCHEMA_VERSION, "schema_version", f"the integer {SCHEMA_VERSION}",
            values["schema_version"])
    duration, step = values["duration_s"], values["step_s"]
    n_steps = round(duration / step)
    if n_steps < 1 or not math.isclose(n_steps * step, duration, rel_tol=1e-9, abs_tol=1e-12):
        raise fail("step_s", f"a whole number of steps in duration_s = {duration} s "
                             f"(e.g. {duration / max(n_steps, 1):.6g} s)", f"{step} s")
    if n_steps > MAX_STEPS:
        raise fail("step_s", f"at most {MAX_STEPS} steps in duration_s = {duration} s (these {n_steps:.3g} steps "
                             f"would need about {limits.fmt_bytes(n_steps * BYTES_PER_STEP)} of memory)", f"{step} s")
    limits.check_memory(f"{p}: {n_steps} steps of step_s = {step} s", n_steps * BYTES_PER_STEP)
    initial = values["initial"]
    for k, v in initial.items():
        if not is_number(v):
            raise fail(f"initial.{k}", "a finite number", repr(v))
    schedule = []
    for i, entry in enumerate(values["schedule"]):
        if not isinstance(entry, dict) or set(entry) != {"from_s", "u"}:
            raise fail(f"schedule[{i}]", "a table with exactly 'from_s' (s) and 'u' (list of inputs)",
                       sorted(entry) if isinstance(entry, dict) else repr(entry))
        from_s, u = entry["from_s"], entry["u"]
        previous = schedule[-1][0] if schedule else -math.inf
        if not (is_number(from_s) and max(0.0, previous) <= from_s < duration and from_s != previous):
            after = f", after schedule[{i - 1}].from_s = {previous} s" if schedule else ""
            raise fail(f"schedule[{i}].from_s", f"a time in [0, duration_s = {duration}) s{after} "
                                                f"(entries in increasing time)", repr(from_s))
        if not isinstance(u, list) or not all(is_number(c) for c in u):
            raise fail(f"schedule[{i}].u", "a list of finite numbers", repr(u))
        schedule.append((float(from_s), tuple(float(c) for c in u)))
    scenario = Scenario(
        name=values["name"], description=values["description"], path=str(p), vehicle=values["vehicle"],
        attitude=values["attitude"], inputs=values["inputs"], duration_s=duration, step_s=step,
        method=values["method"], substeps=values["substeps"], switching=values["switching"],
        initial=dict(initial), schedule=tuple(schedule))
    try:  # surface unknown vehicle / attitude / input kinds as errors naming this file
        model = scenario.model()
    except QuadoptError as e:
        raise ProblemError(f"{p}: {e}") from None
    _check_inputs(fail, scenario, model)
    _check_initial_attitude(fail, scenario, model, scenario.x0(model))
    return scenario


def _check_inputs(fail, scenario: Scenario, model: Model) -> None:
    """Every schedule entry has nu inputs within [u_lb, u_ub]; a wrench must also be one the rotors
    can produce (its allocation, eq. 2.37 unsaturated, within the per-rotor thrust limits)."""
    veh = model.vehicle
    for i, (_, u) in enumerate(scenario.schedule):
        if len(u) != model.nu:
            raise fail(f"schedule[{i}].u", f"{model.nu} values ({', '.join(model.input_names)})", f"{len(u)}")
        for j, (v, lb, ub) in enumerate(zip(u, model.u_lb, model.u_ub)):
            tol = 1e-9 * max(1.0, ub - lb)
            if not lb - tol <= v <= ub + tol:
                raise fail(f"schedule[{i}].u[{j}]", f"{model.input_names[j]} within the limits of vehicle "
                           f"{veh.name}, [{lb:.6g}, {ub:.6g}] {model.input_units[j]}", repr(v))
        if model.inputs == "wrench":
            thrust = np.asarray(model.rotor_thrust(np.asarray(u, float)), float).ravel()
            tol = 1e-9 * veh.thrust_max_N
            bad = np.nonzero((thrust < veh.thrust_min_N - tol) | (thrust > veh.thrust_max_N + tol))[0]
            if bad.size:
                k = int(bad[0])
                raise fail(f"schedule[{i}].u", f"a wrench the rotors of vehicle {veh.name} can produce "
                           f"(each rotor within [{veh.thrust_min_N:.6g}, {veh.thrust_max_N:.6g}] N)",
                           f"{list(u)}, which needs {thrust[k]:.6g} N from rotor {k + 1}")


def _check_initial_attitude(fail, scenario: Scenario, model: Model, x0: np.ndarray) -> None:
    """Reject an initial attitude within SINGULARITY_MARGIN_DEG of the Euler singularity of a model
    that cannot leave it: Euler-121 (never switches), or Euler-123 with switching = false."""
    kind = model.attitude_kind
    att = x0[model.layout.attitude]
    if (kind.singularity is None or (kind.alternate and scenario.switching)
            or not kind.near_singularity(att, SINGULARITY_MARGIN_DEG)):
        return
    angle, where, divisor = kind.singularity.angle, kind.singularity.where, kind.singularity.divisor
    value = math.degrees(att[kind.state_names.index(angle)])
    raise fail(f"initial.{angle}" if angle in scenario.initial else "attitude",
               f"an initial attitude at least {SINGULARITY_MARGIN_DEG:g} deg from the {kind.name} "
               f"singularity ({angle} = {where}: the angle rates divide by {divisor})",
               f"{angle} = {value:.3g} deg with switching = {str(scenario.switching).lower()}; {_AVOID[kind.name]}")
