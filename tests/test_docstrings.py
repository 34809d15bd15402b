"""Every public callable has a docstring, and where physical quantities appear it names their units
or frames (python-control's test_docstrings approach: walk the public API, fail on a missing one)."""

import importlib
import inspect
import pkgutil
import re

import pytest

import quadopt

# Modules this test walks: every public function and class (their `__all__`, else what they define),
# and each public method and property of those classes.
WALKED = ["quadopt.rotations", "quadopt.attitude", "quadopt.state_layout", "quadopt.dynamics",
          "quadopt.propulsion", "quadopt.integrators", "quadopt.simulation", "quadopt.vehicle",
          "quadopt.vehicle_report", "quadopt.errors", "quadopt"]  # the package's re-exports last: each
# object is walked once, under the module that defines it
# Modules not walked yet: they are being written or rewritten on other branches (issues 8-13: OCP core,
# export, codegen, CLI, plotting, the file loaders and schema, calibration, LQR, sweeps); each moves to
# WALKED when its work lands and its docstrings name their units.
PENDING = ("quadopt.ocp", "quadopt.export", "quadopt.codegen", "quadopt.cli", "quadopt.plotting",
           "quadopt.scenario", "quadopt.datafiles", "quadopt.fileio", "quadopt.bench_", "quadopt.calibration",
           "quadopt.schema", "quadopt.naming", "quadopt.csvnames", "quadopt.lqr", "quadopt.sweep",
           "quadopt.interrupt", "quadopt.limits")

# A docstring names a unit or a frame when it contains one of these.
_UNIT = r"(?:rad|rad/s|m|m/s|m/s\^?2|N|N·m|N\*m|kg|kg·m²|s|us|µs|rpm|W|J|deg|1/s|\(rad/s\)\^2)"
UNITS_OR_FRAMES = re.compile(
    rf"\({_UNIT}[,;)\s]|\[{_UNIT}\]"                   # "(N)", "(s, K+1)", "[rad]"
    r"|\b(?:rad/s|rad|deg|degrees|rpm|N·m|µs|kg·m²|SI|seconds|dimensionless)\b"
    r"|\b[a-z]\w*_(?:N|m|kg|us|s|deg|rpm|W|J|m_s|m_s2|kg_m2|N_per_rpm2|N_per_rad2)\b"   # a unit-suffixed name
    r"|\bNED\b|\bFRD\b|\bbody\b|R_v\^b|R_b\^v|\binertial\b")

# Public callables that handle no physical quantity (registries, names, file plumbing, errors): they
# need a docstring but no unit. Everything else must name its units or frames.
NON_PHYSICAL = {
    "quadopt.attitude.AttitudeKind.continuous", "quadopt.attitude.AttitudeKind.size",
    "quadopt.attitude.EulerAngles.continuous", "quadopt.attitude.Quaternion.continuous",
    "quadopt.attitude.Singularity", "quadopt.attitude.attitude_kind", "quadopt.dynamics.Model.attitude_kind",
    "quadopt.dynamics.Model.has_parameters", "quadopt.dynamics.Model.index", "quadopt.dynamics.Model.layout",
    "quadopt.dynamics.Model.nu", "quadopt.dynamics.Model.nx", "quadopt.errors.ProblemError",
    "quadopt.errors.QuadoptError", "quadopt.errors.VehicleError", "quadopt.integrators.ButcherTableau",
    "quadopt.integrators.ButcherTableau.stages", "quadopt.integrators.get_tableau",
    "quadopt.integrators.order_conditions", "quadopt.load_scenario", "quadopt.state_layout.StateLayout.groups",
    "quadopt.state_layout.StateLayout.index", "quadopt.state_layout.StateLayout.nx",
    "quadopt.state_layout.layout_of_names", "quadopt.state_layout.state_layout",
    "quadopt.vehicle.Vehicle.n_rotors", "quadopt.vehicle.list_vehicles", "quadopt.vehicle.load_vehicle",
    "quadopt.vehicle.models_dirs", "quadopt.vehicle.parse_vehicle", "quadopt.vehicle.resolve_vehicle_path",
}


def _public_modules():
    names = ["quadopt"] + [m.name for m in pkgutil.walk_packages(quadopt.__path__, "quadopt.")]
    return [n for n in names if not any(part.startswith("_") for part in n.split("."))]


def _callables(module_name):
    """(qualified name, object) of the module's public callables, and of their public methods."""
    mod = importlib.import_module(module_name)
    names = getattr(mod, "__all__", None)
    if names is None:
        names = [n for n, o in vars(mod).items() if not n.startswith("_")
                 and getattr(o, "__module__", None) == module_name and (inspect.isfunction(o) or inspect.isclass(o))]
    for name in names:
        obj = getattr(mod, name)
        if inspect.ismodule(obj) or not callable(obj):
            continue                                   # registries, constants (documented where defined)
        yield f"{module_name}.{name}", obj
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if isinstance(member, (staticmethod, classmethod)):
                    member = member.__func__
                if isinstance(member, property) or inspect.isfunction(member):
                    yield f"{module_name}.{name}.{attr}", getattr(obj, attr) if not isinstance(
                        member, property) else member


def _doc(obj):
    # inspect.getdoc inherits a method's docstring from the interface it overrides
    return inspect.getdoc(obj) if not isinstance(obj, property) else inspect.getdoc(obj.fget)


def _walk():
    seen, out = set(), []
    for module_name in WALKED:
        for name, obj in _callables(module_name):
            if id(obj) not in seen:
                seen.add(id(obj))
                out.append((name, obj))
    return out


CALLABLES = _walk()


def test_every_public_module_is_walked_or_pending():
    undecided = [m for m in _public_modules() if m not in WALKED and not m.startswith(PENDING)]
    assert undecided == [], f"add these modules to WALKED (or PENDING, with the reason): {undecided}"


def test_the_walk_finds_the_public_api():
    walked = {id(obj) for _, obj in CALLABLES}
    assert all(id(getattr(quadopt, n)) in walked for n in quadopt.__all__ if n not in ("rotations", "TABLEAUS"))
    found = {name for name, _ in CALLABLES}
    assert {"quadopt.rotations.dcm_to_quat", "quadopt.dynamics.Model.x_hover", "quadopt.dynamics.Model.nx",
            "quadopt.attitude.Quaternion.rates", "quadopt.load_scenario"} <= found


@pytest.mark.parametrize("name,obj", CALLABLES, ids=[n for n, _ in CALLABLES])
def test_public_callable_has_a_docstring(name, obj):
    assert _doc(obj), f"{name} has no docstring"


@pytest.mark.parametrize("name,obj", CALLABLES, ids=[n for n, _ in CALLABLES])
def test_docstring_names_units_or_frames(name, obj):
    doc = _doc(obj) or ""
    if name in NON_PHYSICAL:
        return
    assert UNITS_OR_FRAMES.search(doc), (
        f"{name}: the docstring names no unit or frame; state them, or add it to NON_PHYSICAL if it "
        f"handles no physical quantity:\n{doc}")


def test_non_physical_list_has_no_stale_names():
    found = {name for name, _ in CALLABLES}
    assert sorted(NON_PHYSICAL - found) == []
