"""Embedded C export of a vehicle's model: the functions a flight controller needs, documented.

`export_model(vehicle, out_dir, target=..., precision=..., substeps=..., control_law=...)` writes a C99
package (see :mod:`quadopt.codegen.embedded` for the layout, the precision rules and the build) with
five functions, each `<pkg>_<name>(inputs..., outputs..., &work)`:

==================  ===========================================================================
``rhs``             model right-hand side ``xdot = f(x, u)``, u = per-rotor thrust (N)
``rk4_step``        one RK4 step ``x_next = F(x, u, h)``; the step of length h (s) is split into the
                    ``substeps`` fixed at export time; u is held over the step
``mixer``           wrench [T, l, m, n] -> per-rotor thrust (pseudo-inverse of the mixer, eq. 2.37),
                    clipped to the rotor limits -> squared rotor speed and pwm pulse width
``pwm_to_thrust``   pwm pulse width (us), clamped to the ESC range -> static rotor thrust (N)
``control_law``     the pluggable entry point ``u = K(x, x_ref, u_ref)``; u is a wrench by default
                    (``control_input="wrench"``), so the firmware chain is
                    control_law -> mixer -> pwm, and mixer.thrust_N -> rk4_step closes the loop in
                    simulation. The default law is the feed-forward pass-through ``u = u_ref``
                    (with u_ref the hover wrench it holds hover at the trim, and nothing else).
==================  ===========================================================================

Every element of every input and output is documented in the headers with its name, unit and
meaning: NED inertial frame, body frame front-right-down, state order of the model (README, Conventions).
Every number in the generated code comes from the vehicle file; none is written here.

A control law is plugged in as a `casadi.Function` ``(x[nx], x_ref[nx], u_ref[nu]) -> u[nu]`` (its
element docs are then those of the default law), or as an
:class:`~quadopt.codegen.embedded.ExportedFunction` with its own docs and any signature (for example a
gain matrix as an extra input); either way it is exported as ``<pkg>_control_law``.
"""
from __future__ import annotations

import re
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from . import export_cost, export_firmware, export_lqr, export_track, propulsion
from .codegen.embedded import ArgDoc, EmbeddedPackage, ExportedFunction, Guard, export_package
from .attitude import attitude_kind
from .dynamics import Model, build_model
from .errors import QuadoptError
from .integrators import discretise
from .vehicle import Vehicle, load_vehicle

__all__ = [
    "DEFAULT_PRECISION", "CONTROL_INPUTS", "STATE_DOCS", "export_model", "model_functions",
    "default_control_law", "package_name_for", "ATTITUDES", "PARAMETERS", "H_MAX_S", "SINGULAR_COS",
]

DEFAULT_PRECISION = {"stm32f4": "float", "host": "double"}
CONTROL_INPUTS = ("wrench", "thrust")
ATTITUDES = ("euler123", "quaternion")  # exported attitude kinds (build_model has euler121 too)
PARAMETERS = ("baked", "runtime")  # vehicle numbers as constants, or from a const struct per call
H_MAX_S = 0.05            # longest step the exported step accepts (s): 20 Hz; beyond, ERR_STEP
SINGULAR_COS = 1e-2       # Euler 123: SINGULAR when |cos(theta)| < this (theta within 0.57 deg of +-90 deg)

# name -> (unit, meaning) of every state any attitude kind uses (README, Conventions).
STATE_DOCS = {
    "x": ("m", "north position, NED inertial frame"),
    "y": ("m", "east position, NED inertial frame"),
    "z": ("m", "down position, NED inertial frame (altitude = -z)"),
    "u": ("m/s", "velocity along body x (front), body frame FRD"),
    "v": ("m/s", "velocity along body y (right), body frame FRD"),
    "w": ("m/s", "velocity along body z (down), body frame FRD"),
    "phi": ("rad", "roll, Euler 123: R_v^b = Rx(phi) Ry(theta) Rz(psi)"),
    "theta": ("rad", "pitch, Euler 123 (singular at +-pi/2)"),
    "psi": ("rad", "yaw, Euler 123"),
    "phi1": ("rad", "first angle, Euler 121: R_v^b = Rx(phi1) Ry(theta1) Rx(psi1)"),
    "theta1": ("rad", "second angle, Euler 121 (singular at 0 and pi)"),
    "psi1": ("rad", "third angle, Euler 121"),
    "qw": ("-", "attitude quaternion, scalar part (Hamilton, body -> NED)"),
    "qx": ("-", "attitude quaternion, x part (Hamilton, body -> NED)"),
    "qy": ("-", "attitude quaternion, y part (Hamilton, body -> NED)"),
    "qz": ("-", "attitude quaternion, z part (Hamilton, body -> NED)"),
    "p": ("rad/s", "body rate about x (front), body frame FRD"),
    "q": ("rad/s", "body rate about y (right), body frame FRD"),
    "r": ("rad/s", "body rate about z (down), body frame FRD"),
}
_WRENCH_MEANING = (
    "total rotor thrust, acting along -z_body",
    "roll moment about body x (front), body frame FRD",
    "pitch moment about body y (right), body frame FRD",
    "yaw moment about body z (down), body frame FRD",
)
_RATE_UNIT = {"m": "m/s", "m/s": "m/s^2", "rad": "rad/s", "rad/s": "rad/s^2", "-": "1/s"}


# ----------------------------------------------------------------------------------------------
# element docs


def _state_docs(model: Model, what: str = "") -> list:
    out = []
    for n in model.state_names:
        if n not in STATE_DOCS:
            raise ValueError(f"no documentation for state {n!r}; add it to quadopt.export.STATE_DOCS")
        unit, meaning = STATE_DOCS[n]
        out.append((n, unit, meaning + what))
    return out


def _state_rate_docs(model: Model) -> list:
    return [(f"d{n}", _RATE_UNIT[unit], f"time derivative of {n} ({meaning})")
            for n, unit, meaning in _state_docs(model)]


def _rotor_text(vehicle: Vehicle, i: int) -> str:
    r = vehicle.rotors[i]
    pos = ", ".join(f"{c:g}" for c in r.position_m)
    return f"rotor {i + 1} at ({pos}) m body FRD, spins {r.spin} seen from above"


def _input_docs(model: Model, what: str = "") -> list:
    v = model.vehicle
    if model.inputs == "wrench":
        return [(n, u, m + what) for n, u, m in zip(model.input_names, model.input_units, _WRENCH_MEANING)]
    if model.inputs == "thrust":
        return [(n, u, f"thrust of {_rotor_text(v, i)}, along -z_body{what}")
                for i, (n, u) in enumerate(zip(model.input_names, model.input_units))]
    raise ValueError(f"no element docs for input kind {model.inputs!r}")


def _wrench_docs() -> list:
    return [(n, u, m) for n, u, m in zip(("T", "l", "m", "n"), ("N", "N*m", "N*m", "N*m"), _WRENCH_MEANING)]


def _rotor_docs(vehicle: Vehicle, pattern: str, unit: str, meaning: str) -> list:
    return [(pattern.format(i=i + 1), unit, f"{meaning} of {_rotor_text(vehicle, i)}")
            for i in range(vehicle.n_rotors)]


def package_name_for(vehicle: Vehicle) -> str:
    """A C identifier made from the vehicle name (e.g. 'fpv250')."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", vehicle.name).lower()
    return name if re.match(r"[a-z_]", name) else f"q_{name}"


# ----------------------------------------------------------------------------------------------
# the functions


def _with_names(f: ca.Function, name: str, in_names, out_names) -> ca.Function:
    """f under a new name and argument names, with common subexpressions merged (ca.cse): the model
    builds e.g. cos(phi) once per rotation factor, and each repeat would cost a libm call in C."""
    xs = f.sx_in() if f.is_a("SXFunction") else f.mx_in()
    return ca.Function(name, xs, ca.cse(f.call(xs)), list(in_names), list(out_names))


def default_control_law(model: Model, control_model: Model) -> ca.Function:
    """The default `control_law(x, x_ref, u_ref) -> u`: the feed-forward pass-through u = u_ref, in the
    control model's input kind (wrench: N, N·m, body FRD; thrust: N per rotor)."""
    x, x_ref = ca.SX.sym("x", model.nx), ca.SX.sym("x_ref", model.nx)
    u_ref = ca.SX.sym("u_ref", control_model.nu)
    return ca.Function("control_law", [x, x_ref, u_ref], [u_ref], ["x", "x_ref", "u_ref"], ["u"])


def _control_law(model: Model, control_model: Model, law) -> ExportedFunction:
    u_name = "wrench" if control_model.inputs == "wrench" else "per-rotor thrust"
    hover = ", ".join(f"{v:.6g}" for v in _clean(control_model.u_hover))
    if isinstance(law, ExportedFunction):
        return ExportedFunction(_with_names(law.function, "control_law", [d.name for d in law.inputs],
                                            [d.name for d in law.outputs]), law.doc, law.inputs, law.outputs,
                                law.guard)
    if law is None:
        fn = default_control_law(model, control_model)
        doc = (f"Control law entry point, default law: u = u_ref (feed-forward pass-through; x and x_ref are "
               f"unused). u is the {u_name} for the mixer. With u_ref = the hover {u_name} ({hover}) it holds "
               "hover at the trim state only. Replace it with export_model(..., control_law=K).")
    elif isinstance(law, ca.Function):
        want = (model.nx, model.nx, control_model.nu)
        got = tuple(law.numel_in(i) for i in range(law.n_in()))
        if got != want or law.n_out() != 1 or law.numel_out(0) != control_model.nu:
            raise ValueError(f"control_law {law.name()!r} must be (x[{want[0]}], x_ref[{want[1]}], u_ref[{want[2]}]) "
                             f"-> u[{want[2]}] ({u_name}); it is {got} -> "
                             f"{tuple(law.numel_out(i) for i in range(law.n_out()))}; pass an ExportedFunction "
                             "with its own docs for any other signature")
        fn = _with_names(law, "control_law", ["x", "x_ref", "u_ref"], ["u"])
        doc = (f"Control law u = K(x, x_ref, u_ref) (CasADi function '{law.name()}'); u is the {u_name} for "
               f"the mixer. Hover {u_name}: {hover}.")
    else:
        raise TypeError(f"control_law must be None, a casadi.Function or an ExportedFunction, "
                        f"got {type(law).__name__}")
    hover_u = [float(v) for v in _clean(control_model.u_hover)]
    return ExportedFunction(
        fn, doc,
        [ArgDoc("x", model.nx, _state_docs(model, " (current state)")),
         ArgDoc("x_ref", model.nx, _state_docs(model, " (reference state)")),
         ArgDoc("u_ref", control_model.nu, _input_docs(control_model, " (feed-forward reference)"))],
        [ArgDoc("u", control_model.nu, _input_docs(control_model, " (command)"))],
        Guard(safe={"u": hover_u}, hold={"u": "u_ref"},
              doc=f"u = u_ref if u_ref is finite, else the hover {u_name} ({hover})."))


def _runtime_allocation(vehicle: Vehicle, attitude: str) -> ca.Function:
    """allocate(wrench, params) -> (thrust_N, omega_sq, pwm_us) with the caller's torque and thrust
    coefficients: the model's own mixer path (rotor_thrust of the wrench model), the rotor limits,
    T = k rpm^2, and the ESC's pwm -> rpm map of the vehicle file."""
    wm = build_model(vehicle, attitude, "wrench", symbolic_params=True)
    w, p = ca.SX.sym("wrench", 4), ca.SX.sym("params", len(wm.parameter_names))
    k_rpm = p[wm.parameter_names.index("thrust_coeff_N_per_rpm2")]
    thrust = propulsion.saturate(vehicle, wm.rotor_thrust(w, p))
    rpm = ca.sqrt(thrust / k_rpm)
    omega_sq = (rpm / propulsion.RPM_PER_RAD_S) ** 2
    return ca.Function("allocate", [w, p], [thrust, omega_sq, propulsion.rpm_to_pwm(vehicle, rpm)],
                       ["wrench", "params"], ["thrust_N", "omega_sq", "pwm_us"])


def _renormalised_step(model: Model, step_fn: ca.Function) -> ca.Function:
    """The quaternion step with the quaternion of x_next scaled back to unit norm (RK4 drifts it)."""
    kind = attitude_kind(model.attitude)
    args = [ca.SX.sym(step_fn.name_in(i), step_fn.size1_in(i)) for i in range(step_fn.n_in())]
    y = step_fn(*args)
    i = model.index("qw")
    att = kind.normalised(y[i:i + kind.size])
    return ca.Function(step_fn.name(), args, [ca.vertcat(y[:i], att, y[i + kind.size:])],
                       step_fn.name_in(), ["x_next"])


def _params_arg(model: Model, pkg: str) -> ArgDoc:
    """The runtime parameters as a C struct (PARAMETER_NAMES of build_model), default the file's."""
    meaning = {"mass_kg": ("kg", "vehicle mass"), "Ixx_kg_m2": ("kg*m^2", "inertia about body x"),
               "Iyy_kg_m2": ("kg*m^2", "inertia about body y"), "Izz_kg_m2": ("kg*m^2", "inertia about body z"),
               "torque_to_thrust_m": ("m", "rotor drag torque / thrust (yaw moment coefficient)"),
               "thrust_coeff_N_per_rpm2": ("N/rpm^2", "static thrust coefficient, T = k rpm^2")}
    els = [(n, *meaning[n]) for n in model.parameter_names]
    return ArgDoc("params", len(els), els, struct=f"{pkg}_params_t", default=tuple(float(v) for v in model.p0))


def model_functions(vehicle: Vehicle, *, substeps: int = 1, method: str = "rk4", attitude: str = "euler123",
                    control_law=None, control_input: str = "wrench", h_max: float = H_MAX_S,
                    parameters: str = "baked", package_name: str | None = None) -> list:
    """The ExportedFunctions of `export_model` (rhs, <method>_step, mixer, pwm_to_thrust, control_law),
    each with its Guard (statuses and safe output, see quadopt.codegen.embedded.STATUS). States in the
    model order and SI units (NED position, body FRD velocity and rates), steps in s (at most `h_max`)."""
    if control_input not in CONTROL_INPUTS:
        raise QuadoptError(f"unknown control input {control_input!r}; valid: {', '.join(CONTROL_INPUTS)}")
    if attitude not in ATTITUDES:
        raise QuadoptError(f"attitude {attitude!r} is not exported; valid: {', '.join(ATTITUDES)}")
    if parameters not in PARAMETERS:
        raise QuadoptError(f"unknown parameters {parameters!r}; valid: {', '.join(PARAMETERS)}")
    runtime = parameters == "runtime"
    pmodel = build_model(vehicle, attitude, "thrust", symbolic_params=True) if runtime else None
    par = [_params_arg(pmodel, package_name or package_name_for(vehicle))] if runtime else []
    par_names = ["params"] if runtime else []
    model = build_model(vehicle, attitude, "thrust")
    control_model = model if control_input == "thrust" else build_model(vehicle, attitude, "wrench")
    nx, n_rot = model.nx, vehicle.n_rotors
    frames = "NED inertial frame, body frame front-right-down (FRD), thrust along -z_body"
    kind = attitude_kind(attitude)
    singular = kind.sequence == "123"  # the guard tests |cos theta|, the divisor of Euler 123's rates
    theta = model.index(kind.singularity.angle) if singular else None
    sing_doc = (f" Status SINGULAR when |cos(theta)| < {SINGULAR_COS:g} (theta within "
                f"{90 - np.degrees(np.arccos(SINGULAR_COS)):.2f} deg of +-90 deg), where the Euler rates blow up."
                if singular else "")
    trim = [float(v) for v in model.x_hover()]
    rhs = ExportedFunction(
        _with_names(pmodel.f if runtime else model.f, "rhs", ["x", "u", *par_names], ["xdot"]),
        f"Right-hand side xdot = f(x, u) of the {vehicle.name} 6-DOF model ({attitude} attitude, per-rotor "
        f"thrust inputs). {frames}. Vehicle: {vehicle.description} (file {Path(vehicle.path).name}).{sing_doc}",
        [ArgDoc("x", nx, _state_docs(model)), ArgDoc("u", n_rot, _input_docs(model)), *par],
        [ArgDoc("xdot", nx, _state_rate_docs(model))],
        Guard(singular=(("x", theta),) if singular else (), singular_margin=SINGULAR_COS, doc="xdot = 0."))

    step_fn = discretise(pmodel.f if runtime else model.f, method, substeps)
    renorm = ""
    if attitude_kind(attitude).unit_norm:
        step_fn = _renormalised_step(model, step_fn)
        renorm = " The quaternion of x_next is renormalised to unit length inside the step."
    step = ExportedFunction(
        _with_names(step_fn, f"{method}_step", ["x", "u", "h", *par_names], ["x_next"]),
        f"One {method.upper()} step of the {vehicle.name} model: x_next = x(t + h) for xdot = f(x, u) with u held "
        f"constant; the step h is split into {substeps} equal {method.upper()} substep(s) (fixed at export). "
        f"{frames}.{renorm}{sing_doc}",
        [ArgDoc("x", nx, _state_docs(model, " at t")), ArgDoc("u", n_rot, _input_docs(model, ", held over the step")),
         ArgDoc("h", 1, [("h", "s", f"step length, 0 < h <= {h_max:g}")]), *par],
        [ArgDoc("x_next", nx, _state_docs(model, " at t + h"))],
        Guard(safe={"x_next": trim}, hold={"x_next": "x"}, step=("h", float(h_max)),
              singular=(("x", theta), ("x_next", theta)) if singular else (), singular_margin=SINGULAR_COS,
              doc="x_next = x (the state held) if x is finite, else the trim state (at rest at the origin, "
                  "level, heading 0)."))

    lo, hi = vehicle.thrust_min_N, vehicle.thrust_max_N
    alloc = _runtime_allocation(vehicle, attitude) if runtime else propulsion.allocation_function(vehicle)
    idle_thrust = float(propulsion.pwm_to_thrust(vehicle, vehicle.pwm_min_us))
    idle = {"thrust_N": [idle_thrust] * n_rot,
            "omega_sq": [idle_thrust / propulsion.thrust_coeff_N_per_rad2(vehicle)] * n_rot,
            "pwm_us": [float(vehicle.pwm_min_us)] * n_rot}
    mixer = ExportedFunction(
        _with_names(alloc, "mixer", ["wrench", *par_names], ["thrust_N", "omega_sq", "pwm_us"]),
        f"Mixer: wrench [T, l, m, n] -> per-rotor thrust (pseudo-inverse of the geometric mixer, eq. 2.37), "
        f"each clipped to [{lo:g}, {hi:g}] N (saturation: the wrench is then not met exactly), -> squared rotor "
        f"speed (T = c omega^2, eq. 2.36) -> pwm pulse width (eq. 2.38 and the vehicle's linear rpm-pwm map, "
        f"[{vehicle.pwm_min_us:g}, {vehicle.pwm_max_us:g}] us). {frames}. Status SATURATED when a rotor is at a "
        "thrust limit.",
        [ArgDoc("wrench", 4, _wrench_docs()), *par],
        [ArgDoc("thrust_N", n_rot, _rotor_docs(vehicle, "thrust{i}", "N", "saturated thrust")),
         ArgDoc("omega_sq", n_rot, _rotor_docs(vehicle, "omega{i}_sq", "(rad/s)^2", "squared speed")),
         ArgDoc("pwm_us", n_rot, _rotor_docs(vehicle, "pwm{i}", "us", "pwm pulse width"))],
        Guard(safe=idle, saturation=("thrust_N", lo, hi),
              doc=f"every motor at pwm_min: pwm_us = {vehicle.pwm_min_us:g} us, thrust_N = {idle_thrust:.6g} N "
                  f"(the static thrust at pwm_min), omega_sq to match."))

    pwm = ca.SX.sym("pwm_us", n_rot)
    clamped = ca.fmin(ca.fmax(pwm, vehicle.pwm_min_us), vehicle.pwm_max_us)
    if runtime:  # T = k rpm^2 with the caller's k; the ESC's pwm -> rpm map stays the file's
        k = ca.SX.sym("params", len(par[0].elements))
        pwm_fn = ca.Function("pwm_to_thrust", [pwm, k], [k[-1] * propulsion.pwm_to_rpm(vehicle, clamped) ** 2],
                             ["pwm_us", "params"], ["thrust_N"])
    else:
        pwm_fn = ca.Function("pwm_to_thrust", [pwm], [propulsion.pwm_to_thrust(vehicle, clamped)],
                             ["pwm_us"], ["thrust_N"])
    pwm_to_thrust = ExportedFunction(
        pwm_fn,
        f"Static rotor thrust from the pwm pulse width: the pulse is clamped to [{vehicle.pwm_min_us:g}, "
        f"{vehicle.pwm_max_us:g}] us (the ESC range), mapped to rpm linearly (an assumption of the vehicle file) "
        "and to thrust by eq. 2.38 at zero airspeed.",
        [ArgDoc("pwm_us", n_rot, _rotor_docs(vehicle, "pwm{i}", "us", "pwm pulse width")), *par],
        [ArgDoc("thrust_N", n_rot, _rotor_docs(vehicle, "thrust{i}", "N", "static thrust along -z_body"))],
        Guard(safe={"thrust_N": idle["thrust_N"]},
              doc=f"thrust_N = {idle_thrust:.6g} N on every rotor (the static thrust at pwm_min)."))

    return [rhs, step, mixer, pwm_to_thrust, _control_law(model, control_model, control_law)]


# ----------------------------------------------------------------------------------------------
# the package


def _clean(v) -> np.ndarray:
    """Round-off zeros (e.g. 1e-16 N*m of hover moment from the pseudo-inverse) shown as 0."""
    v = np.asarray(v, float)
    return np.where(np.abs(v) < 1e-12 * max(1.0, float(np.max(np.abs(v), initial=0.0))), 0.0, v)


def _literal(v: float, real: str) -> str:
    return repr(float(v)) + ("f" if real == "float" else "")


def _example(pkg: str, model: Model, control_model: Model, method: str, real: str, target: str,
             h: float, n_steps: int, par: str = "") -> str:
    """example/main.c: hover from the trim state through control_law -> mixer -> step."""
    P = pkg.upper()
    step = f"{pkg}_{method}_step"
    x0 = model.x_hover()
    L = [f"/* Minimal example: {n_steps} closed-loop steps of {h:g} s from hover, through",
         f"   {pkg}_control_law -> {pkg}_mixer -> {step} (the firmware chain, simulated). */",
         f'#include "{pkg}.h"']
    if target == "host":
        L.append("#include <stdio.h>")
    L += ["", "/* Work memory: caller-supplied, one struct per function (static, no malloc). */"]
    for fn in ("control_law", "mixer", f"{method}_step"):
        L.append(f"static {pkg}_{fn}_work_t {fn}_work;")
    L += ["", "int main(void) {",
          f"  {real} x[{P}_{method.upper()}_STEP_X_SIZE] = {{{', '.join(_literal(v, real) for v in x0)}}};",
          f"  {real} x_ref[{P}_CONTROL_LAW_X_REF_SIZE] = {{{', '.join(_literal(v, real) for v in x0)}}};",
          f"  /* hover {control_model.inputs} from the vehicle file */",
          f"  const {real} u_ref[{P}_CONTROL_LAW_U_REF_SIZE] = "
          f"{{{', '.join(_literal(v, real) for v in _clean(control_model.u_hover))}}};",
          f"  {real} u[{P}_CONTROL_LAW_U_SIZE], x_next[{P}_{method.upper()}_STEP_X_NEXT_SIZE];",
          f"  {real} thrust[{P}_MIXER_THRUST_N_SIZE], omega_sq[{P}_MIXER_OMEGA_SQ_SIZE], "
          f"pwm[{P}_MIXER_PWM_US_SIZE];",
          f"  const {real} h = {_literal(h, real)}; /* s */",
          "  int k, i, status = 0; /* 1 once any call returns an error status (< 0) */",
          f"  for (k = 0; k < {n_steps}; k++) {{",
          f"    if ({pkg}_control_law(x, x_ref, u_ref, u, &control_law_work) < 0) status = 1;"]
    if control_model.inputs == "wrench":
        L.append(f"    if ({pkg}_mixer(u{par}, thrust, omega_sq, pwm, &mixer_work) < 0) status = 1; /* pwm -> ESCs */")
    else:
        L += ["    for (i = 0; i < " + f"{P}_MIXER_THRUST_N_SIZE" + "; i++) thrust[i] = u[i];",
              "    (void)omega_sq; (void)pwm; (void)mixer_work;"]
    L += [f"    if ({step}(x, thrust, h{par}, x_next, &{method}_step_work) < 0) status = 1;",
          f"    for (i = 0; i < {P}_{method.upper()}_STEP_X_SIZE; i++) x[i] = x_next[i];",
          "  }"]
    if target == "host":  # pwm is the mixer's output: with thrust control there is none to print
        last = ("pwm1 = %g us", "pwm") if control_model.inputs == "wrench" else ("thrust1 = %g N", "thrust")
        L.append(f'  printf("after %d steps: x = %g m, y = %g m, z = %g m (NED); {last[0]}\\n", '
                 f"{n_steps}, (double)x[0], (double)x[1], (double)x[2], (double){last[1]}[0]);")
    else:
        L.append("  (void)pwm; /* on the target: write pwm[] to the ESC timers */")
    L += ["  return status;", "}", ""]
    return "\n".join(L)


def _readme_extra(vehicle: Vehicle, model: Model, control_model: Model, method: str, substeps: int,
                  pkg: str) -> str:
    states = " ".join(model.state_names)
    hover = ", ".join(f"{v:.6g}" for v in _clean(control_model.u_hover))
    thrust_hover = ", ".join(f"{v:.6g}" for v in model.u_hover)
    return "\n".join([
        "## The model", "",
        f"Vehicle `{vehicle.name}`: {vehicle.description} (file `{Path(vehicle.path).name}`). Attitude "
        f"`{model.attitude}`; state `{states}`. NED inertial frame, body frame front-right-down, thrust along "
        "-z_body (altitude is -z). SI units.", "",
        f"- `{pkg}_rhs`, `{pkg}_{method}_step`: per-rotor thrust inputs (N); the step splits h into "
        f"{substeps} {method.upper()} substep(s).",
        f"- `{pkg}_mixer`: wrench -> saturated rotor thrust, squared speed and pwm. Rotor limits "
        f"[{vehicle.thrust_min_N:g}, {vehicle.thrust_max_N:g}] N, pwm [{vehicle.pwm_min_us:g}, "
        f"{vehicle.pwm_max_us:g}] us.",
        f"- `{pkg}_control_law(x, x_ref, u_ref) -> u`: u is the {control_model.inputs} "
        f"({', '.join(control_model.input_names)}). Hover: u_ref = ({hover}); per-rotor hover thrust "
        f"({thrust_hover}) N.",
        "", "A flight-controller loop: `control_law` -> `mixer` -> write `pwm_us` to the ESCs; `example/main.c` "
        f"runs the same chain against `{pkg}_{method}_step` as a simulation.", ""])


_FIRMWARE_README = """
## Firmware: a fixed-rate loop on the STM32F405

`make qemu` builds `firmware/fw.elf` (the library, a startup file with SysTick at 1 kHz, a linker script for
the STM32F405) and runs it in QEMU (`-M netduinoplus2 -icount shift=3`: 8 ns per instruction, so the timing does not depend on
the host's load): 1000 ticks of control_law -> mixer -> rk4_step, then
a report over semihosting (ticks, overruns, error and warning statuses, the final state and pwm). Replace
`{pkg}_control_law` by your law; on a vehicle the state comes from your estimator and pwm goes to the ESC timers.

Into your own firmware: add `src/*.c` to the build with `-Iinclude -Isrc` and the flags above (or link
`lib{pkg}.a`), include `{pkg}.h`, keep one `static` work struct per function and caller, and call from the
rate loop; check the status (`< 0`: the outputs are the safe output).

- Bare metal: as `firmware/main.c` does, from a timer interrupt or a SysTick-paced loop (drop `semihost.c`:
  on a board without a debugger attached, semihosting halts).
- PX4: add the sources to a module's `CMakeLists.txt` (`px4_add_module(... SRCS src/*.c INCLUDES include src)`)
  and call them from the module's `Run()` on each `vehicle_angular_velocity` update; publish pwm through
  the actuator outputs.
- Betaflight: add the sources to the make build (`src/main/...` and the `SRC` list of the target's make
  file), call the mixer from the PID loop task in place of the motor mixing, with the pwm in microseconds
  mapped to the motor protocol's range.
"""


def export_model(vehicle, out_dir, *, target: str = "stm32f4", precision: str | None = None,
                 substeps: int = 1, control_law=None, control_input: str = "wrench", method: str = "rk4",
                 attitude: str = "euler123", package_name: str | None = None, h_max: float = H_MAX_S,
                 parameters: str = "baked", measure_cost: bool | None = None, controller: str | None = None,
                 controller_rate_hz: float = export_lqr.DEFAULT_RATE_HZ, track=None,
                 track_every: int | None = None, track_gain_every: int | None = None) -> EmbeddedPackage:
    """Write the C99 export of `vehicle` (a Vehicle, or a name/path for load_vehicle) into out_dir.

    target: "stm32f4" (Cortex-M4F) or "host"; precision: "float" or "double" (default float for
    stm32f4, double for host); substeps: RK substeps per call of the step, fixed at export;
    control_law: None (u = u_ref), a casadi.Function (x, x_ref, u_ref) -> u, or an ExportedFunction;
    control_input: what u is, "wrench" [T, l, m, n] or per-rotor "thrust"; attitude: "euler123" or
    "quaternion" (renormalised inside the step); h_max: longest accepted step (s); parameters:
    "baked" (the vehicle's numbers as constants) or "runtime" (mass, inertia, torque and thrust
    coefficients from a `const <pkg>_params_t *params` argument of rhs, step, mixer, pwm_to_thrust).
    measure_cost: count the instructions of every function on the emulated STM32F405 (hover,
    typical, adversarial sweep) and write them into the README; default: for a float stm32f4
    export where qemu-system-arm and the cross compiler are installed.
    controller: None, or "lqr" to add `<pkg>_lqr_hover` (quadopt.export_lqr: the hover LQR designed at
    controller_rate_hz, through prioritised desaturation to pwm).
    track: a planned flight (a quadopt.lqr.tvlqr Plan, a quadopt.ocp Solution or a `quadopt solve`
    result folder) on this vehicle and attitude, to add `<pkg>_track_step` (quadopt.export_track: the
    TVLQR schedule at controller_rate_hz as const tables: x*, u* every `track_every` control steps and K
    every `track_gain_every`, default export_track.auto_spacing); the example firmware then flies it.
    Returns the EmbeddedPackage (its symbols hold the exact functions that were generated).
    """
    if not isinstance(vehicle, Vehicle):
        vehicle = load_vehicle(vehicle)
    if target not in DEFAULT_PRECISION:
        raise QuadoptError(f"unknown target {target!r}; valid: {', '.join(DEFAULT_PRECISION)}")
    precision = precision or DEFAULT_PRECISION[target]
    if precision not in ("float", "double"):
        raise QuadoptError(f"unknown precision {precision!r}; valid: float, double")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise QuadoptError(f"substeps must be an integer >= 1, got {substeps!r}")
    if not (isinstance(h_max, (int, float)) and np.isfinite(h_max) and h_max > 0):
        raise QuadoptError(f"h_max must be a positive number of seconds, got {h_max!r}")
    pkg = package_name or package_name_for(vehicle)
    functions = model_functions(vehicle, substeps=int(substeps), method=method, attitude=attitude,
                                control_law=control_law, control_input=control_input, h_max=float(h_max),
                                parameters=parameters, package_name=pkg)
    lqr = None
    if controller is not None:
        if controller not in export_lqr.CONTROLLERS:
            raise QuadoptError(f"unknown controller {controller!r}; valid: {', '.join(export_lqr.CONTROLLERS)}")
        smodel = build_model(vehicle, attitude, "thrust")
        law, lqr = export_lqr.hover_controller(
            vehicle, attitude, lambda what: _state_docs(smodel, what), _wrench_docs(),
            lambda pattern, unit, meaning: _rotor_docs(vehicle, pattern, unit, meaning), controller_rate_hz)
        functions.append(law)
    tables, glue = None, {}
    if track is not None:
        plan = export_track.plan_for(track, vehicle, attitude)
        tables = export_track.track_tables(plan, controller_rate_hz, track_every, track_gain_every)
        smodel = build_model(vehicle, attitude, "thrust")
        law, glue = export_track.track_functions(
            pkg, tables, plan.name, lambda what: _state_docs(smodel, what), _wrench_docs(),
            lambda pattern, unit, meaning: _rotor_docs(vehicle, pattern, unit, meaning),
            "float" if precision == "float" else "double")
        functions.append(law)
    model = build_model(vehicle, attitude, "thrust")
    control_model = model if control_input == "thrust" else build_model(vehicle, attitude, "wrench")
    real = "float" if precision == "float" else "double"
    par = f", &{pkg}_params_default" if parameters == "runtime" else ""
    example = _example(pkg, model, control_model, method, real, target, h=0.002, n_steps=500, par=par)
    firmware = target == "stm32f4" and precision == "float" and method == "rk4" and control_input == "wrench"
    package = export_package(functions, out_dir, precision=precision, target=target, package_name=pkg,
                             readme_extra=_readme_extra(vehicle, model, control_model, method, int(substeps), pkg)
                             + (_FIRMWARE_README.format(pkg=pkg) if firmware else ""),
                             example_source=example,
                             extra_files={**glue, **(export_firmware.firmware_files(pkg, model, control_model, par,
                                                                                     tables) if firmware else {})},
                             makefile_extra=export_firmware.MAKE_RULES if firmware else "")
    on_target = target == "stm32f4" and precision == "float" and measure_cost is not False

    def measured(cost_of, wanted: bool = True):
        """cost_of(scratch folder) on the emulated target, or None when not measured."""
        if not (on_target and wanted):
            return None
        with tempfile.TemporaryDirectory(prefix="quadopt-cost-") as tmp:
            return cost_of(tmp)

    sections = []
    if target == "stm32f4" and precision == "float":
        costs = measured(lambda tmp: export_cost.measure(package, vehicle, attitude, tmp),
                         method == "rk4" and control_input == "wrench")
        sections.append(export_cost.readme_section(costs, pkg))
    if lqr is not None:
        cost = measured(lambda tmp: export_lqr.lqr_cost(package, vehicle, attitude, tmp))
        sections.append(export_lqr.readme_section(pkg, lqr, cost))
    if tables is not None:
        cost = measured(lambda tmp: export_track.track_cost(package, tables, vehicle, tmp))
        sections.append(export_track.readme_section(pkg, tables, plan.name, cost))
    if sections:
        readme = package.out_dir / "README.md"
        readme.write_text(readme.read_text() + "".join("\n" + section for section in sections))
    return package
