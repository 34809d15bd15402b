"""The hover LQR as an exported function of the STM32 package (`export_model(..., controller="lqr")`).

``<pkg>_lqr_hover(x, x_ref, u_ref) -> (pwm_us, thrust_N)`` is one full update::

    delta = local(x, x_ref)              12 errors (quadopt.lqr.errorstate)
    wrench = u_ref - K delta             K: the hover LQR of the vehicle file, baked in as float constants
    thrust = desaturate(wrench)          prioritised: roll/pitch, then thrust, then yaw
    pwm = thrust_to_pwm(thrust)          eq. 2.38 and the vehicle's rpm-pwm map

Every piece is the casadi Function quadopt.lqr uses in simulation (`error_functions`,
`desaturation_function`, `thrust_to_input`) and K comes from `hover_lqr`; nothing is typed here.
The desaturation's `unallocated` wrench is not exported: it would cost 46 of the about 600
instructions of an update, and status SATURATED says that the wrench was not met.
`lqr_cost` counts its instructions on the emulated STM32F405, with and without rotor saturation.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import propulsion
from .codegen.embedded import ArgDoc, ExportedFunction, Guard
from .dynamics import build_model
from .lqr import desaturation_function, error_functions, hover_lqr, thrust_to_input
from .vehicle import Vehicle

__all__ = ["CONTROLLERS", "DEFAULT_RATE_HZ", "hover_controller", "law_inputs", "lqr_cost", "readme_section"]

CONTROLLERS = ("lqr",)
DEFAULT_RATE_HZ = 250.0  # the discrete design rate of `quadopt lqr` (exact ZOH)
NAME = "lqr_hover"


K_ZERO = 1e-9  # gain entries below this times max |K| are round-off of the Riccati solve (zero by symmetry)


def _sparse_gain(K: np.ndarray) -> ca.DM:
    """K with its round-off entries as structural zeros, so the generated code multiplies only the
    couplings the vehicle has (for a symmetric quadrotor 12 of 48: T on z, w; l on y, v, roll, p; m on x,
    u, pitch, q; n on yaw, r; each dropped entry changes the wrench by less than K_ZERO times the largest
    term, far below float resolution)."""
    K = np.asarray(K, float)
    return ca.sparsify(ca.DM(np.where(np.abs(K) < K_ZERO * np.abs(K).max(), 0.0, K)))


def hover_controller(vehicle: Vehicle, attitude: str, state_docs, wrench_docs, rotor_docs,
                     rate_hz: float = DEFAULT_RATE_HZ) -> tuple[ExportedFunction, object]:
    """(ExportedFunction `lqr_hover`, LqrResult): the discrete hover LQR at rate_hz (Hz) through
    prioritised desaturation to pwm (us). state_docs(what), wrench_docs, rotor_docs(pattern, unit,
    meaning) give the element docs (quadopt.export's)."""
    res, wm, _, u_trim = hover_lqr(vehicle, rate_hz, attitude=attitude)
    unit_norm = wm.attitude_kind.unit_norm
    pwm_model = build_model(vehicle, attitude, "pwm")
    local, _ = error_functions(wm)
    desat = desaturation_function(vehicle)
    x, xr, ur = ca.SX.sym("x", wm.nx), ca.SX.sym("x_ref", wm.nx), ca.SX.sym("u_ref", 4)
    thrust, _ = desat(ur - ca.mtimes(_sparse_gain(res.K), local(x, xr)))
    pwm = thrust_to_input(pwm_model, thrust)
    fn = ca.Function(NAME, [x, xr, ur], ca.cse([pwm, thrust]), ["x", "x_ref", "u_ref"], ["pwm_us", "thrust_N"])
    lo, hi = vehicle.thrust_min_N, vehicle.thrust_max_N
    idle = float(propulsion.pwm_to_thrust(vehicle, vehicle.pwm_min_us))
    n = vehicle.n_rotors
    hover = ", ".join(f"{v:.6g}" for v in np.where(np.abs(u_trim) < 1e-12, 0.0, u_trim))
    doc = (f"Hover LQR, one full update: delta = error of x from x_ref (12 errors: position, body velocity, "
           f"attitude{' (rotation vector of the quaternion error)' if unit_norm else ' (angles wrapped)'}, "
           f"body rates) -> wrench = u_ref - K delta (K: discrete LQR at {rate_hz:g} Hz, exact ZOH, Bryson weights "
           f"from the vehicle file's [control] table, baked in) -> prioritised desaturation (roll and pitch first, "
           f"then thrust, then yaw; rotor limits [{lo:g}, {hi:g}] N) -> rotor thrust -> pwm. Hover: x_ref = the "
           f"hover state (any position and yaw), u_ref = the hover wrench ({hover}). Status SATURATED when a "
           f"rotor is at a thrust limit (the wrench was then not met exactly).")
    return ExportedFunction(
        fn, doc,
        [ArgDoc("x", wm.nx, state_docs(" (current state)")),
         ArgDoc("x_ref", wm.nx, state_docs(" (reference state)")),
         ArgDoc("u_ref", 4, [(nm, u, m + " (feed-forward)") for nm, u, m in wrench_docs])],
        [ArgDoc("pwm_us", n, rotor_docs("pwm{i}", "us", "pwm pulse width")),
         ArgDoc("thrust_N", n, rotor_docs("thrust{i}", "N", "desaturated thrust"))],
        Guard(safe={"pwm_us": [float(vehicle.pwm_min_us)] * n, "thrust_N": [idle] * n},
              saturation=("thrust_N", lo, hi),
              doc=f"every motor at pwm_min: pwm_us = {vehicle.pwm_min_us:g} us, thrust_N = {idle:.6g} N.")), res


def law_inputs(model, n: int, seed: int, spread: float) -> list:
    """n random (x, x_ref, u_ref) about hover: x = hover + spread * (1 m, 1 m/s, 0.3 rad, 1 rad/s)
    times N(0, 1) per state group, x_ref at hover shifted by up to 1 m and 0.5 rad of yaw, u_ref the
    hover wrench. Quaternion states get a random unit attitude (spread > 0)."""
    rng = np.random.default_rng(seed)
    wm = build_model(model.vehicle, model.attitude, "wrench")
    nx = model.nx
    x = np.tile(model.x_hover(), (n, 1))
    x[:, 0:3] += spread * rng.normal(size=(n, 3))
    x[:, 3:6] += spread * rng.normal(size=(n, 3))
    x[:, nx - 3:] += spread * rng.normal(size=(n, 3))
    unit_norm = model.attitude_kind.unit_norm
    if unit_norm:
        half = 0.5 * 0.3 * spread * rng.normal(size=(n, 3))
        q = np.hstack([np.ones((n, 1)), half])
        x[:, 6:10] = q / np.linalg.norm(q, axis=1, keepdims=True)
    else:
        x[:, 6:9] += 0.3 * spread * rng.normal(size=(n, 3))
    xr = np.tile(model.x_hover(), (n, 1))
    xr[:, 0:3] += min(1.0, spread) * rng.uniform(-1, 1, (n, 3))
    if not unit_norm:
        xr[:, 8] = rng.uniform(-0.5, 0.5, n)
    return [x, xr, np.tile(wm.u_hover, (n, 1))]


def lqr_cost(pkg, vehicle: Vehicle, attitude: str, build_dir, n: int = 200, seed: int = 0) -> dict | None:
    """Instructions of one `lqr_hover` update on the emulated STM32F405: {"hover", "unsaturated_max"
    (random states with status OK), "saturated_max" (status SATURATED), "worst" (both and the
    adversarial sweep of quadopt.export_cost), counts of each}, or None without the cross tools.
    The random states: n each of `law_inputs` near hover (spread 0.05, seed) and far out (spread 3,
    seed + 1); the sweep: export_cost's 1000 adversarial cases of that seed."""
    from . import export_cost
    from .codegen import firmware as fwm

    tc = fwm.toolchain()
    if not all(tc[t] for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU)):
        return None
    model = build_model(vehicle, attitude, "thrust")
    wm = build_model(vehicle, attitude, "wrench")
    sym = pkg.symbol(f"{pkg.package_name}_{NAME}")
    adv = export_cost.adversarial_inputs(model, wm, 1000, seed)["control_law"]
    sets = {"hover": [np.atleast_2d(model.x_hover())] * 2 + [np.atleast_2d(wm.u_hover)],
            "small": law_inputs(model, n, seed, 0.05), "large": law_inputs(model, n, seed + 1, 3.0),
            "adversarial": adv}
    suites = []
    for kind, inputs in sets.items():
        st = fwm.make_cases(sym, inputs, np.float32)
        st["label"] = f"{NAME}:{kind}"
        suites.append(st)
    elf = fwm.build_harness(pkg, suites, build_dir, platform="qemu", rtol=1e30, atol=1e30)
    res = fwm.run_harness(elf, platform="qemu", timeout=300, count=True)
    got = {k: res.suites[f"{NAME}:{k}"] for k in sets}
    ins = np.concatenate([got[k].insns for k in ("small", "large")])
    rcs = np.concatenate([got[k].rcs for k in ("small", "large")])
    ok, sat = ins[rcs == 0], ins[rcs == 1]
    return {"hover": int(got["hover"].insns[0]), "unsaturated_max": int(ok.max()) if ok.size else None,
            "unsaturated_mean": float(ok.mean()) if ok.size else None, "n_unsaturated": int(ok.size),
            "saturated_max": int(sat.max()) if sat.size else None, "n_saturated": int(sat.size),
            "worst": int(max(ins.max(), got["adversarial"].insns.max())),
            "n_adversarial": int(len(got["adversarial"].insns))}


def readme_section(pkg_name: str, lqr, cost: dict | None) -> str:
    """Markdown: the exported hover law, its gain and its cost."""
    P = pkg_name
    L = ["## Hover controller (LQR)", "",
         f"`{P}_lqr_hover(x, x_ref, u_ref, pwm_us, thrust_N, &work)` is one full update of the hover "
         f"LQR: state error -> wrench -> prioritised desaturation -> rotor thrust -> pwm. K (4 x 12, wrench per "
         f"error) is the discrete LQR at {lqr.rate_hz:g} Hz of `quadopt lqr` (Bryson weights from the vehicle "
         "file), baked in as float constants; the chain is the same casadi Functions quadopt.lqr simulates. "
         "Call it at that rate with the state estimate, the hover setpoint in x_ref and the hover wrench in "
         "u_ref; write pwm_us to the ESC timers. Status: OK, SATURATED (a rotor at a limit: the wrench is not "
         "met exactly), ERR_NONFINITE / ERR_OVERFLOW (every motor at pwm_min).", ""]
    if cost:
        L += [f"Instructions per update on the emulated STM32F405: hover {cost['hover']}; no rotor saturated "
              f"(max of {cost['n_unsaturated']} random states near hover) {cost['unsaturated_max']}; rotors "
              f"saturated (max of {cost['n_saturated']}) {cost['saturated_max']}; worst over those and "
              f"{cost['n_adversarial']} adversarial inputs {cost['worst']}.", ""]
    return "\n".join(L)
