"""Every public callable has a docstring, and where physical quantities appear it names their units
or frames (python-control's test_docstrings approach: walk the public API, fail on a missing one)."""

import importlib
import inspect
import pkgutil
import re

import pytest

import quadopt


def _public_modules():
    names = ["quadopt"] + [m.name for m in pkgutil.walk_packages(quadopt.__path__, "quadopt.")]
    return [n for n in names if not any(part.startswith("_") for part in n.split("."))]


# Every public module is walked (a new module is walked as soon as it exists): every public function
# and class (its `__all__`, else what it defines), and each public method and property of those classes.
# An object re-exported by a package is reported under the module that defines it.
WALKED = _public_modules()

# A docstring names a unit or a frame when it contains one of these.
_UNIT = r"(?:rad|rad/s|m|m/s|m/s\^?2|N|N·m|N\*m|kg|kg·m²|s|us|µs|rpm|W|J|deg|Hz|1/s|\(rad/s\)\^2|bytes)"
UNITS_OR_FRAMES = re.compile(
    rf"\({_UNIT}[,;)\s]|\[{_UNIT}\]"                   # "(N)", "(s, K+1)", "[rad]"
    r"|\b(?:rad/s|rad|deg|degrees|rpm|N·m|µs|ms|kg·m²|SI|seconds|dimensionless|bytes|Hz)\b"
    r"|\b[a-z]\w*_(?:N|m|kg|us|s|deg|rpm|W|J|Hz|m_s|m_s2|kg_m2|N_per_rpm2|N_per_rad2|bytes)\b"   # a unit-suffixed name
    r"|\bNED\b|\bFRD\b|\bbody\b|R_v\^b|R_b\^v|\binertial\b")

# Modules that handle no physical quantity at all: their callables need a docstring but no unit.
NON_PHYSICAL_MODULES = {
    "quadopt.cli": "argparse wiring; each option's help names its unit, the maths lives in the library",
    "quadopt.calibration.fit": "generic least squares and delta-method intervals; each Coefficient carries its unit",
    "quadopt.sweep.overlay": "applies a sample's values to file data; the file keys carry their units",
    "quadopt.sweep.progress": "progress lines: task counts and tasks per minute",
    "quadopt.sweep.runner": "Dask clients and clusters",
    "quadopt.sweep.spec": "sweep files and their samples; parameters are file keys with their unit suffixes",
    "quadopt.sweep.store": "per-task JSON rows and the table",
    "quadopt.sweep.toml_writer": "TOML text",
    "quadopt.codegen.cache": "the compile cache: files, keys, sizes in bytes",
    "quadopt.codegen.compiler": "runs the C compiler",
    "quadopt.codegen.elfcheck": "checks a shared library file",
    "quadopt.codegen.leftovers": "removes files a killed build left",
    "quadopt.codegen.host": "C source and libraries of any casadi Function",
    "quadopt.codegen.firmware": "the cross toolchain and the QEMU harness: bytes, instructions, exit codes",
    "quadopt.codegen.embedded": "C packaging of any casadi Function; each ArgDoc carries its element's unit",
    "quadopt.datafiles": "finds and reads TOML files",
    "quadopt.errors": "exception classes",
    "quadopt.fileio": "atomic writes and result folders",
    "quadopt.interrupt": "Ctrl-C handling",
    "quadopt.ocp.fatrop_run": "runs a fatrop solve in a worker process: pipes, signals, progress lines",
    "quadopt.naming": "names and C identifiers",
    "quadopt.schema": "the generic TOML key checker; each Field carries its unit",
}

# Public callables that handle no physical quantity (registries, names, file plumbing, errors) in modules
# that otherwise do: they need a docstring but no unit. Everything else must name its units or frames.
NON_PHYSICAL = {
    "quadopt.attitude.AttitudeKind.continuous", "quadopt.attitude.AttitudeKind.size",
    "quadopt.attitude.EulerAngles.continuous", "quadopt.attitude.Quaternion.continuous",
    "quadopt.attitude.Singularity", "quadopt.attitude.attitude_kind", "quadopt.dynamics.Model.attitude_kind",
    "quadopt.dynamics.Model.has_parameters", "quadopt.dynamics.Model.index", "quadopt.dynamics.Model.layout",
    "quadopt.dynamics.Model.nu", "quadopt.dynamics.Model.nx", "quadopt.integrators.ButcherTableau",
    "quadopt.integrators.ButcherTableau.stages", "quadopt.integrators.get_tableau",
    "quadopt.integrators.order_conditions", "quadopt.scenario.load_scenario", "quadopt.state_layout.StateLayout.groups",
    "quadopt.state_layout.StateLayout.index", "quadopt.state_layout.StateLayout.nx",
    "quadopt.state_layout.layout_of_names", "quadopt.state_layout.state_layout",
    "quadopt.calibration.sample_bench_path", "quadopt.calibration.bench.BenchData.n_rows",
    "quadopt.calibration.bench.CalibrationError", "quadopt.calibration.model_file.toml_text",
    "quadopt.calibration.synthetic.header", "quadopt.calibration.synthetic.load_spec",
    "quadopt.calibration.synthetic.main", "quadopt.plotting.simulation.save_figure",
    "quadopt.limits.check_size", "quadopt.scenario.list_scenarios", "quadopt.scenario.scenario_dirs",
    "quadopt.ocp.solve.Problem.solver", "quadopt.ocp.solve.build_problem", "quadopt.ocp.spec.ProblemSpec.model",
    "quadopt.ocp.spec.ProblemSpec.with_changes", "quadopt.ocp.spec.list_problem_files",
    "quadopt.ocp.spec.list_problems", "quadopt.ocp.spec.problems_dirs", "quadopt.ocp.spec.resolve_problem_path",
    "quadopt.ocp.solve.Problem.segment_nodes", "quadopt.ocp.solution.Solution.status",
    "quadopt.lqr.linearise.check_controllable", "quadopt.lqr.riccati.care",
    "quadopt.sweep.run", "quadopt.sweep.tracking.PlanFailed", "quadopt.sweep.tracking.plan_key",
    "quadopt.ocp.fatrop.FatropBackend", "quadopt.ocp.fatrop.Stagewise.nlp_functions",
    "quadopt.ocp.fatrop.Stagewise.sx_nlp", "quadopt.ocp.ipopt.IpoptBackend",
    "quadopt.ocp.transcription.Transcription", "quadopt.ocp.transcription.Transcription.add_variables",
    "quadopt.ocp.transcription.Transcription.add_constraint", "quadopt.ocp.transcription.Transcription.bounds_g",
    "quadopt.ocp.transcription.Transcription.constraint_slices", "quadopt.ocp.transcription.Transcription.nlp_functions",
    "quadopt.ocp.transcription.Transcription.objective_expr",
    "quadopt.ocp.transcription.Transcription.objective_terms_function", "quadopt.ocp.transcription.Transcription.w",
    "quadopt.ocp.pointmass.allocate_nodes", "quadopt.ocp.waypoints.WaypointPlan.segment_nodes",
    "quadopt.export.package_name_for", "quadopt.export_cost.bound", "quadopt.export_cost.measure",
    "quadopt.export_cost.readme_section", "quadopt.export_firmware.firmware_files", "quadopt.export_lqr.lqr_cost",
    "quadopt.export_lqr.readme_section",
    "quadopt.bench_ocp.run",
    "quadopt.vehicle.Vehicle.n_rotors", "quadopt.vehicle.list_vehicles", "quadopt.vehicle.load_vehicle",
    "quadopt.vehicle.models_dirs", "quadopt.vehicle.parse_vehicle", "quadopt.vehicle.resolve_vehicle_path",
}


def _owner(obj):
    """The module that defines `obj` (a function, class or property), or None."""
    return getattr(obj.fget if isinstance(obj, property) else obj, "__module__", None)


def _callables(module_name):
    """(qualified name, object) of the module's public callables, and of their public methods; each
    named under the module that defines it when that is a quadopt module."""
    mod = importlib.import_module(module_name)
    names = getattr(mod, "__all__", None)
    if names is None:
        names = [n for n, o in vars(mod).items() if not n.startswith("_")
                 and getattr(o, "__module__", None) == module_name and (inspect.isfunction(o) or inspect.isclass(o))]
    for name in names:
        obj = getattr(mod, name)
        if inspect.ismodule(obj) or not callable(obj):
            continue                                   # registries, constants (documented where defined)
        owner = _owner(obj)
        where = owner if owner in WALKED and getattr(obj, "__qualname__", name) == name else module_name
        yield f"{where}.{name}", obj
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if isinstance(member, (staticmethod, classmethod)):
                    member = member.__func__
                if isinstance(member, property) or inspect.isfunction(member):
                    yield f"{where}.{name}.{attr}", getattr(obj, attr) if not isinstance(
                        member, property) else member


def _doc(obj):
    # inspect.getdoc inherits a method's docstring from the interface it overrides
    doc = inspect.getdoc(obj)                          # a property's is its getter's, or its doc=
    if inspect.isclass(obj) and doc and doc.startswith(f"{obj.__name__}("):
        return None                                    # the signature dataclasses write is not a docstring
    return doc


def _walk():
    seen, out = set(), []
    for module_name in WALKED:
        for name, obj in _callables(module_name):
            if id(obj) not in seen:
                seen.add(id(obj))
                out.append((name, obj))
    return out


CALLABLES = _walk()


def _module_of(name):
    return next(m for m in sorted(WALKED, key=len, reverse=True) if name.startswith(m + "."))


def _non_physical(name):
    return name in NON_PHYSICAL or any(name.startswith(m + ".") for m in NON_PHYSICAL_MODULES)


def _where(name):
    """'function f in quadopt/x.py' for the failure messages: the place to write the docstring."""
    module = _module_of(name)
    path = importlib.import_module(module).__file__.split("/quadopt/", 1)[-1]
    return f"`{name[len(module) + 1:]}` in quadopt/{path}"


def test_the_walk_finds_the_public_api():
    walked = {id(obj) for _, obj in CALLABLES}
    assert all(id(getattr(quadopt, n)) in walked for n in quadopt.__all__ if n not in ("rotations", "TABLEAUS"))
    found = {name for name, _ in CALLABLES}
    assert {"quadopt.rotations.dcm_to_quat", "quadopt.dynamics.Model.x_hover", "quadopt.dynamics.Model.nx",
            "quadopt.attitude.Quaternion.rates", "quadopt.scenario.load_scenario", "quadopt.ocp.solve.solve",
            "quadopt.ocp.solution.Solution.save", "quadopt.lqr.hover.hover_lqr", "quadopt.export.export_model",
            "quadopt.calibration.rotor.calibrate", "quadopt.sweep.spec.load_sweep", "quadopt.cli.main",
            "quadopt.plotting.ocp.plot_solution", "quadopt.codegen.host.compile_function"} <= found
    assert {"quadopt.ocp", "quadopt.cli.solve", "quadopt.sweep.runner", "quadopt.bench_ocp"} <= set(WALKED)


@pytest.mark.parametrize("name,obj", CALLABLES, ids=[n for n, _ in CALLABLES])
def test_public_callable_has_a_docstring(name, obj):
    assert _doc(obj), (
        f"{name} has no docstring: write one for {_where(name)} saying what it returns and the units and "
        f"frames of its arguments and results (e.g. 'position (m, NED)', 'rates p, q, r (rad/s, body FRD)'); "
        f"if it is internal, rename it with a leading _ or leave it out of the module's __all__")


@pytest.mark.parametrize("name,obj", CALLABLES, ids=[n for n, _ in CALLABLES])
def test_docstring_names_units_or_frames(name, obj):
    doc = _doc(obj) or ""
    if _non_physical(name):
        return
    assert UNITS_OR_FRAMES.search(doc), (
        f"{name}: the docstring names no unit or frame: state them in the docstring of {_where(name)} "
        f"(e.g. '(m)', '(rad/s)', 'thrust1_N', 'NED', 'body FRD'), or, if it handles no physical quantity, "
        f"add '{name}' to NON_PHYSICAL in tests/test_docstrings.py:\n{doc}")


def test_non_physical_lists_have_no_stale_names():
    found = {name for name, _ in CALLABLES}
    assert sorted(NON_PHYSICAL - found) == []
    assert sorted(m for m in NON_PHYSICAL_MODULES if not any(n.startswith(m + ".") for n in found)) == []


def test_readme_api_section_lists_every_public_module():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"`(quadopt(?:\.\w+)?)`", section))
    top = [m for m in WALKED if m.count(".") <= 1]
    assert sorted(set(top) - listed) == [], "name these modules in the README's Python API table"
    assert sorted(listed - set(top)) == [], "the README's Python API table names modules that do not exist"
