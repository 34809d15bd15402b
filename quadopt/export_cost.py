"""Instruction cost of an exported model on the emulated STM32F405: hover, typical and worst case.

For each exported function (`quadopt.export.model_functions`) three input sets:

- ``hover``: the trim (hover state, hover thrust, hover wrench, 1 ms step);
- ``typical``: the states and inputs of an aggressive manoeuvre (`manoeuvre`), one call each;
- ``adversarial``: finite inputs chosen to take every data-dependent path of the generated code
  and of its wrapper: angles wound up to 1e30 rad and on either side of the octant boundaries
  k pi/4 of the trig reduction, near its 8192 rad clamp and near theta = +-90 deg; rates, speeds
  and positions up to 1e30 (overflow to the ERR_OVERFLOW path), subnormals, steps from 1e-30 s to
  beyond h_max, thrusts and wrenches far outside the rotor limits, mixed at random.

`measure(pkg, ...)` runs each set in one emulator run per function (quadopt's QEMU plugin counts
every call) and returns the counts. The worst case is the largest count of the sweep; the code
has no data-dependent loop (the wrappers' checks and the trig reduction are fixed-length), so the
paths are few and the sweep takes each of them many times.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .codegen.embedded import TRIG_ACCURATE_RAD
from .dynamics import Model, build_model
from .integrators import discretise

__all__ = ["manoeuvre", "hover_inputs", "adversarial_inputs", "measure", "MANOEUVRE_STEPS", "MANOEUVRE_H_S",
           "ACCURACY", "bound", "readme_section", "trajectory_errors"]

MANOEUVRE_STEPS = 1000
MANOEUVRE_H_S = 1e-3
# Documented agreement of the float step on the M4F with the double model over `manoeuvre`
# (1000 steps at 1 kHz, the step fed its own output): largest error per state group. Measured on
# the FPV250 export: 2.3e-6 m, 2.3e-5 m/s, 9.8e-6 rad (Euler; 1.1e-6 quaternion), 9.8e-6 rad/s.
ACCURACY = {"position_m": 8e-6, "velocity_m_s": 8e-5, "attitude": 5e-5, "rates_rad_s": 5e-5}


def manoeuvre(model: Model, n_steps: int = MANOEUVRE_STEPS, h: float = MANOEUVRE_H_S):
    """An aggressive 1 s flight from hover, in double: collective thrust swinging by +-50 % of hover
    at 2 Hz, and each rotor by a further +-15 % of its range at 3-7 Hz out of phase, so the
    vehicle climbs and drops while rolling, pitching and yawing (tens of degrees, several rad/s).
    Rotor i (0-based) of n_rot at time t: clip(T_hover (1 + 0.5 sin(2 pi 2 t)) + 0.15 (T_max - T_min)
    sin(2 pi f_i t + pi i / (n_rot - 1)), T_min, T_max), f = 3, 4.3, 5.1, 6.7 Hz.
    Returns (x0, U (n, n_rot), X (n + 1, nx)), X[k + 1] = F(X[k], U[k], h) by the model's RK4 step
    (the double reference)."""
    v = model.vehicle
    lo, hi = v.thrust_min_N, v.thrust_max_N
    t = np.arange(n_steps) * h
    freq = np.array([3.0, 4.3, 5.1, 6.7])[: v.n_rotors]
    phase = np.linspace(0, np.pi, v.n_rotors)
    collective = model.u_hover * (1 + 0.5 * np.sin(2 * np.pi * 2.0 * t))[:, None]
    U = np.clip(collective + 0.15 * (hi - lo) * np.sin(2 * np.pi * np.outer(t, freq) + phase), lo, hi)
    F = discretise(model.f, "rk4", 1).mapaccum("roll", n_steps)
    x0 = model.x_hover()
    X = np.array(F(x0, U.T, np.full((1, n_steps), h))).T
    return x0, U, np.vstack([x0, X])


def hover_inputs(model: Model, wrench_model: Model) -> dict:
    """One case per function at the trim (c_name suffix -> list of (1, size) arrays): the hover state,
    hover thrust (N), its pwm (us), the hover wrench (N, N·m) and a 1 ms step (s)."""
    v = model.vehicle
    x, u, w = model.x_hover(), model.u_hover, wrench_model.u_hover
    from . import propulsion
    pwm = np.asarray(propulsion.thrust_to_pwm(v, u), float)
    row = lambda a: np.atleast_2d(np.asarray(a, float))  # noqa: E731
    return {"rhs": [row(x), row(u)], "rk4_step": [row(x), row(u), row([MANOEUVRE_H_S])],
            "mixer": [row(w)], "pwm_to_thrust": [row(pwm)], "control_law": [row(x), row(x), row(w)]}


def typical_inputs(model: Model, wrench_model: Model, n: int = 200) -> dict:
    """n calls per function along `manoeuvre` (states, thrusts and the wrenches they make)."""
    from . import propulsion
    _, U, X = manoeuvre(model)
    idx = np.linspace(0, len(U) - 1, n).astype(int)
    x, u = X[idx], U[idx]
    w = (propulsion.mixer_matrix(model.vehicle) @ u.T).T
    pwm = np.asarray(propulsion.thrust_to_pwm(model.vehicle, u), float)
    return {"rhs": [x, u], "rk4_step": [x, u, np.full((n, 1), MANOEUVRE_H_S)], "mixer": [w],
            "pwm_to_thrust": [pwm], "control_law": [x, X[np.minimum(idx + 1, len(X) - 1)], w]}


def _wild(rng, shape, top=30):
    """Finite values of every magnitude: sign * 10^U(-45, top) (top 30: up to 1e30), either sign
    equally often, 5 % zeros, subnormals, clipped to +-3e38 (finite in float)."""
    mag = 10.0 ** rng.uniform(-45, top, shape)
    out = np.where(rng.random(shape) < 0.5, -mag, mag)
    out[rng.random(shape) < 0.05] = 0.0
    return np.clip(out, -3e38, 3e38)


def _angles(rng, n):
    """Angles on the data-dependent paths of the trig reduction and near the Euler singularity, a
    fifth each (either sign equally often): 1e-7..1e-1 rad (log-uniform) on either side of k pi/4,
    -10500 <= k < 10500 (octants up to past the clamp); within 5 rad of the clamp
    TRIG_ACCURATE_RAD; within 0.02 rad of pi/2; wound up, 10^U(0, 30) rad; and U(-pi, pi)."""
    k = rng.integers(-10500, 10500, n)  # octants up to past the clamp
    near_octant = k * np.pi / 4 + rng.choice([-1, 1], n) * 10.0 ** rng.uniform(-7, -1, n)
    near_clamp = rng.choice([-1, 1], n) * (TRIG_ACCURATE_RAD + rng.uniform(-5, 5, n))
    near_singular = rng.choice([-1, 1], n) * (np.pi / 2 + rng.uniform(-2e-2, 2e-2, n))
    wound = rng.choice([-1, 1], n) * 10.0 ** rng.uniform(0, 30, n)
    small = rng.uniform(-np.pi, np.pi, n)
    pick = rng.integers(0, 5, n)
    return np.choose(pick, [near_octant, near_clamp, near_singular, wound, small])


def adversarial_inputs(model: Model, wrench_model: Model, n: int = 1000, seed: int = 0) -> dict:
    """n finite cases per function on the expensive and the unusual paths (see the module doc): angles
    (rad) wound up to 1e30, steps from 1e-30 s past h_max, thrusts (N) far outside the rotor limits.
    The defaults are measure's sweep. Per group of positions, velocities and rates: half the cases
    U(-20, 20) (m, m/s, rad/s), half wild up to 1e30 (`_wild`); Euler angles from `_angles`;
    quaternions N(0, I4) * 10^U(-20, 20) (any length). 70 % of the thrusts U(-1, 2) T_max, of the
    wrench components U(-3, 3) (|upper bound| + 1e-3), of the pwm U(0, 3000) us and of the steps
    U(1e-6, 0.06) s; the rest wild (steps 10^U(-30, 3) s). x_ref: the states of other cases."""
    rng = np.random.default_rng(seed)
    v = model.vehicle
    nx, nr = model.nx, v.n_rotors
    x = np.tile(model.x_hover(), (n, 1))
    att = [i for i, s in enumerate(model.state_names) if s in ("phi", "theta", "psi")]
    quat = [i for i, s in enumerate(model.state_names) if s.startswith("q") and len(s) == 2 and s != "q"]
    for cols, scale in (((0, 1, 2), 30), ((3, 4, 5), 30), ((nx - 3, nx - 2, nx - 1), 30)):
        wild = rng.random(n) < 0.5  # half the cases wild in this group, the rest physical
        x[np.ix_(wild, cols)] = _wild(rng, (int(wild.sum()), 3), scale)
        x[np.ix_(~wild, cols)] = rng.uniform(-20, 20, (int((~wild).sum()), 3))
    for i in att:
        x[:, i] = _angles(rng, n)
    if quat:
        q = rng.normal(size=(n, 4)) * 10.0 ** rng.uniform(-20, 20, (n, 1))
        x[:, quat] = q
    u = np.where(rng.random((n, nr)) < 0.7, rng.uniform(-1, 2, (n, nr)) * v.thrust_max_N, _wild(rng, (n, nr)))
    h = np.where(rng.random(n) < 0.7, rng.uniform(1e-6, 0.06, n), 10.0 ** rng.uniform(-30, 3, n))[:, None]
    wb = np.abs(wrench_model.u_ub) + 1e-3
    w = np.where(rng.random((n, 4)) < 0.7, rng.uniform(-3, 3, (n, 4)) * wb, _wild(rng, (n, 4)))
    pwm = np.where(rng.random((n, nr)) < 0.7, rng.uniform(0, 3000, (n, nr)), _wild(rng, (n, nr)))
    x_ref = x[rng.permutation(n)]
    return {"rhs": [x, u], "rk4_step": [x, u, h], "mixer": [w], "pwm_to_thrust": [pwm],
            "control_law": [x, x_ref, w]}


def measure(pkg, vehicle, attitude: str, build_dir, *, n_adversarial: int = 1000, seed: int = 0,
            functions=("rhs", "rk4_step", "mixer", "pwm_to_thrust", "control_law")) -> dict | None:
    """{function: {"hover", "typical_mean", "typical_max", "worst", "n_adversarial"}} in guest
    instructions per call on the emulated M4F, or None where QEMU or the cross tools are missing."""
    from .codegen import firmware as fwm

    model = build_model(vehicle, attitude, "thrust")
    wmodel = build_model(vehicle, attitude, "wrench")
    sets = {"hover": hover_inputs(model, wmodel), "typical": typical_inputs(model, wmodel),
            "adversarial": adversarial_inputs(model, wmodel, n_adversarial, seed)}
    dtype = np.float32 if pkg.precision == "float" else np.float64
    suites = []
    p0 = build_model(vehicle, attitude, "thrust", symbolic_params=True).p0
    rng = np.random.default_rng(seed + 1)
    for name in functions:
        sym = pkg.symbol(f"{pkg.package_name}_{name}")
        for kind, inputs in sets.items():
            inputs = {k: list(v) for k, v in inputs.items()}
            if any(d.struct for d in sym.inputs):  # runtime parameters: the file's, or scaled 1e-3..1e3
                n = inputs[name][0].shape[0]
                scale = 10.0 ** rng.uniform(-3, 3, (n, len(p0))) if kind == "adversarial" else np.ones((n, len(p0)))
                inputs[name].append(p0 * scale)
            if [d.size for d in sym.inputs] != [a.shape[1] for a in inputs[name]]:
                continue  # a plugged law with another signature: not measured
            st = fwm.make_cases(sym, inputs[name], dtype)
            st["label"] = f"{name}:{kind}"
            suites.append(st)
    tc = fwm.toolchain()
    if not all(tc[t] for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU)):
        return None
    elf = fwm.build_harness(pkg, suites, build_dir, platform="qemu", rtol=1e30, atol=1e30)
    res = fwm.run_harness(elf, platform="qemu", timeout=300, count=True)
    out = {}
    for name in functions:
        got = {k: res.suites[f"{name}:{k}"].insns for k in sets if f"{name}:{k}" in res.suites}
        if len(got) != len(sets):
            continue
        out[name] = {"hover": int(got["hover"][0]), "typical_mean": float(np.mean(got["typical"])),
                     "typical_max": int(np.max(got["typical"])), "worst": int(np.max(got["adversarial"])),
                     "n_adversarial": int(len(got["adversarial"]))}
    return out


BOUND_MARGIN = 1.02  # documented bound = this times the sweep's largest count, rounded up


def bound(worst: int) -> int:
    """The documented worst-case bound for a sweep maximum `worst` (instructions)."""
    return int(np.ceil(worst * BOUND_MARGIN))


def trajectory_errors(got, expected, nx: int) -> dict:
    """Largest |got - expected| per state group of (steps, nx) state rows: position_m (m, NED),
    velocity_m_s (m/s, body), attitude (rad, or quaternion components), rates_rad_s (rad/s, body)."""
    e = np.abs(np.asarray(got, float) - np.asarray(expected, float))
    return {"position_m": float(e[:, 0:3].max()), "velocity_m_s": float(e[:, 3:6].max()),
            "attitude": float(e[:, 6:nx - 3].max()), "rates_rad_s": float(e[:, nx - 3:].max())}


def readme_section(costs: dict | None, pkg_name: str) -> str:
    """Markdown: accuracy bound and the cost table of `measure` (or how to measure it)."""
    L = ["## Accuracy on the STM32F405", "",
         f"{MANOEUVRE_STEPS} steps at {1 / MANOEUVRE_H_S:g} Hz of an aggressive manoeuvre (collective thrust +-50 %, "
         "each rotor +-15 % of its range at 3-7 Hz; the vehicle flips, rates to 14 rad/s), the float step fed its "
         "own output on the emulated M4F, agree with the double model within: "
         f"position {ACCURACY['position_m'] * 1e6:g} um, velocity {ACCURACY['velocity_m_s']:g} m/s, attitude "
         f"{ACCURACY['attitude']:g} (rad, or quaternion units), body rates {ACCURACY['rates_rad_s']:g} rad/s "
         "(the test suite checks this on every run).", "",
         "## Cost (instructions per call on the STM32F405)", ""]
    if not costs:
        return "\n".join(L + ["Not measured at export (needs arm-none-eabi-gcc, qemu-system-arm and a host C "
                              "compiler); `quadopt bench stm32` measures it.", ""])
    L += ["Exact guest instructions per call on QEMU netduinoplus2 (a Cortex-M4F; QEMU is not cycle-accurate: "
          "cycles on a real M4 are roughly 1.5-2x). Hover: the trim. Typical: 200 calls along a 1 s aggressive "
          "manoeuvre. Worst: the largest count over a sweep of finite adversarial inputs (angles wound to 1e30 "
          "rad and at the trig reduction's octant boundaries and clamp, theta near +-90 deg, rates, speeds and "
          "positions to 1e30, subnormals, steps and thrusts out of range). The code has no data-dependent loop, "
          f"so its paths are few; the documented bound is {BOUND_MARGIN:g} x the sweep's worst, rounded up "
          "(goal: at most 1.3 x hover).", "",
          "| function | hover | typical (mean / max) | worst in sweep | bound | bound / hover |", "|---|---|---|---|---|---|"]
    for name, c in costs.items():
        b = bound(c["worst"])
        L.append(f"| `{pkg_name}_{name}` | {c['hover']} | {c['typical_mean']:.0f} / {c['typical_max']} | "
                 f"{c['worst']} ({c['n_adversarial']} cases) | {b} | {b / c['hover']:.2f} |")
    return "\n".join(L + [""])
