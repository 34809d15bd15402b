"""Simulation scenarios as data: `problems/simulate/*.toml` -> a validated Scenario.

Keys: schema_version (1), name, description, vehicle (name or path), attitude, inputs, duration_s,
step_s, method, optional substeps (1) and switching (true), a table [initial] of states by name
(the others are hover), and [[schedule]] entries {from_s, u} of piecewise-constant inputs.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import datafiles
from .dynamics import Model, build_model
from .errors import ProblemError, QuadoptError
from .vehicle import load_vehicle

_REQUIRED = {"schema_version": int, "name": str, "description": str, "vehicle": str, "attitude": str,
             "inputs": str, "duration_s": float, "step_s": float, "method": str}
_OPTIONAL = {"substeps": int, "switching": bool, "initial": dict, "schedule": list}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; `model()` builds its Model, `x0()` and `input_schedule()` its data."""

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
        return build_model(load_vehicle(self._vehicle_ref()), self.attitude, self.inputs)

    def _vehicle_ref(self) -> str:
        ref = Path(self.vehicle)
        if ref.suffix == ".toml" and not ref.is_absolute():
            return str(Path(self.path).parent / ref)
        return self.vehicle

    def x0(self, model: Model) -> np.ndarray:
        x = model.x_hover()
        for name, value in self.initial.items():
            if name not in model.state_names:
                raise ProblemError(f"{self.path}: key 'initial.{name}': expected a state name, one of "
                                   f"{', '.join(model.state_names)}")
            x[model.state_names.index(name)] = value
        return x

    def input_schedule(self, model: Model) -> np.ndarray:
        """(K, nu) inputs, one row per step; before the first entry, hover inputs."""
        n_steps = int(round(self.duration_s / self.step_s))
        times = np.arange(n_steps) * self.step_s
        u = np.tile(model.u_hover, (n_steps, 1))
        for k, (from_s, values) in enumerate(self.schedule):
            if len(values) != model.nu:
                raise ProblemError(f"{self.path}: key 'schedule[{k + 1}].u': expected {model.nu} values "
                                   f"({', '.join(model.input_names)})")
            u[times >= from_s - 1e-12] = values
        return u


def scenario_dirs() -> list[Path]:
    """Folders searched for scenarios: $QUADOPT_SCENARIOS, ./problems/simulate, the repository's."""
    return datafiles.search_dirs("QUADOPT_SCENARIOS", os.path.join("problems", "simulate"))


def list_scenarios() -> dict[str, Path]:
    return datafiles.list_named(scenario_dirs())


def load_scenario(name_or_path: str | os.PathLike) -> Scenario:
    """Load a scenario by name (see `list_scenarios`) or path; ProblemError names file and key."""
    p = datafiles.resolve(name_or_path, scenario_dirs(), "scenario", ProblemError)
    data = datafiles.read_toml(p, ProblemError)

    def fail(key, expected):
        return ProblemError(f"{p}: key '{key}': expected {expected}")

    for key in data:
        if key not in _REQUIRED and key not in _OPTIONAL:
            raise fail(key, f"one of {sorted({**_REQUIRED, **_OPTIONAL})} (unknown key)")
    values = {}
    for key, typ in {**_REQUIRED, **_OPTIONAL}.items():
        if key not in data:
            if key in _REQUIRED:
                raise fail(key, f"a {typ.__name__} (missing key)")
            continue
        v = data[key]
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) if typ is float else (
            isinstance(v, typ) and not (typ is int and isinstance(v, bool)))
        if not ok:
            raise fail(key, f"a {typ.__name__}, got {type(v).__name__}")
        values[key] = float(v) if typ is float else v
    if values["schema_version"] != 1:
        raise fail("schema_version", "1")
    for key in ("duration_s", "step_s"):
        if values[key] <= 0:
            raise fail(key, "a positive number of seconds")
    initial = values.get("initial", {})
    for k, v in initial.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise fail(f"initial.{k}", "a number")
    schedule = []
    for i, entry in enumerate(values.get("schedule", []), 1):
        if not isinstance(entry, dict) or set(entry) != {"from_s", "u"}:
            raise fail(f"schedule[{i}]", "a table with exactly 'from_s' (s) and 'u' (list of inputs)")
        if not isinstance(entry["u"], list) or not all(
                isinstance(c, (int, float)) and not isinstance(c, bool) for c in entry["u"]):
            raise fail(f"schedule[{i}].u", "a list of numbers")
        schedule.append((float(entry["from_s"]), tuple(float(c) for c in entry["u"])))
    scenario = Scenario(
        name=values["name"], description=values["description"], path=str(p), vehicle=values["vehicle"],
        attitude=values["attitude"], inputs=values["inputs"], duration_s=values["duration_s"],
        step_s=values["step_s"], method=values["method"], substeps=values.get("substeps", 1),
        switching=values.get("switching", True), initial=dict(initial), schedule=tuple(schedule))
    try:  # surface unknown vehicle / attitude / input kinds as errors naming this file
        scenario.model()
    except QuadoptError as e:
        raise ProblemError(f"{p}: {e}") from None
    return scenario
