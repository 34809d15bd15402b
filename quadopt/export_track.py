"""The TVLQR tracker of a solved flight in the STM32 package (`export_model(..., track=plan)`).

``<pkg>_track_step(t, x) -> (pwm_us, thrust_N)`` flies the plan at the control rate::

    k = the control step holding t            (t in s from the plan's start; clamped to the plan)
    x*, u*, K = tables at k                    (knots every `every` / `gain_every` steps, linear between)
    delta = local(x, x*)                       12 errors (quadopt.lqr.errorstate; q* renormalised)
    wrench = u* - K delta                      u* the planned wrench [T, l, m, n], K the TVLQR gain
    thrust = desaturate(wrench), pwm = thrust_to_pwm(thrust)

The gains are `quadopt.lqr.tvlqr.gain_schedule` of the plan; the law after the lookup is
`<pkg>_track_law`, the casadi chain quadopt.lqr simulates (error_functions, desaturation_function,
thrust_to_input); only the table lookup is hand-written C (`_glue_source`), and `interpolate` is its
numpy mirror, so the Python closed loop can fly exactly the tables the MCU holds (`fly_tables`).

A full-rate schedule costs (nx + 4 + 48) floats per control step: 256 B at 250 Hz for Euler 123, so
the 1.46 s hop (365 steps, 93 KB) fits 128 KiB of flash but the 9.7 s circuit (633 KB) does not;
so x*, u* keep a knot every `every` steps and K every `gain_every` (`auto_spacing`: full rate where
it fits TABLE_BUDGET_BYTES, else K every GAIN_EVERY steps and x* as fine as fits).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from . import propulsion
from .codegen.embedded import ArgDoc, ExportedFunction, ExportedSymbol, Guard
from .dynamics import build_model
from .errors import QuadoptError
from .lqr import desaturation_function, error_functions, flatten_gains, scheduled_law, thrust_to_input
from .lqr.closedloop import closed_loop
from .lqr.errorstate import ERROR_NAMES, N_ERROR
from .lqr.hover import wrench_model
from .lqr.plant import Mismatch
from .lqr.tvlqr import Plan, Schedule, gain_schedule

__all__ = ["FLASH_BYTES", "TABLE_BUDGET_BYTES", "TrackTables", "track_tables", "auto_spacing", "GAIN_EVERY",
           "interpolate", "step_index", "fly_tables", "plan_for", "knot_steps", "table_bytes",
           "along_flight_inputs", "track_functions", "step_symbol", "track_cost", "readme_section",
           "EARLY_S"]

FLASH_BYTES = 128 * 1024  # the flash the issue allows for a tracked flight
# what the tables may take of it: the rest of the export (model, mixer, the laws, the lookup, libm) is
# 17.7 KiB for Euler 123 and 11.5 KiB for the quaternion (arm-none-eabi-size, `quadopt bench track`)
TABLE_BUDGET_BYTES = FLASH_BYTES - 20 * 1024
EARLY_S = 0.01  # t up to this share of a control period before an instant counts as that instant
LAW = "track_law"
STEP = "track_step"
N_GAIN = 4 * N_ERROR


GAIN_EVERY = 16
"""Gain knot spacing (control steps) when the full-rate tables do not fit: K_k varies slowly along a
flight, x* does not. Measured on the circuit at 250 Hz (`fly_tables`, true mass / mass +10 %): x* at
full rate with K every 16 steps 0.01 / 1.98 cm, the same as full rate (0.01 / 1.95 cm), with K every
32 steps the heavier vehicle diverges; x* every 6 steps with K at full rate 1.8 / 2.5 cm."""


@dataclass(frozen=True)
class TrackTables:
    """The tracker's tables: `ref_knots` (n, nx + 4) rows [x*, u* (wrench, N and N*m)] at control
    steps 0, every, 2 every, ... and the last one; `gain_knots` (m, 48) rows K_k (column-major,
    wrench per error) likewise every `gain_every` steps."""

    ref_knots: np.ndarray
    gain_knots: np.ndarray
    every: int
    gain_every: int
    n_steps: int  # control steps of the schedule
    rate_hz: float
    schedule: Schedule
    model: object  # the plan's Model (vehicle, attitude kind)

    @property
    def nx(self) -> int:
        """Number of states of the plan's model (m, m/s body, attitude, rad/s body: its state order)."""
        return self.model.nx

    @property
    def ref_size(self) -> int:
        """Floats per reference knot: nx states (SI, NED / body FRD) + 4 wrench elements (N, N·m)."""
        return self.nx + 4

    @property
    def bytes(self) -> int:
        """Flash of the tables as float (bytes)."""
        return int(self.ref_knots.size + self.gain_knots.size) * 4

    def stored(self) -> tuple[np.ndarray, np.ndarray]:
        """(reference, gain) knots as the MCU holds them (SI: x* NED / body FRD, u* in N and N·m, K wrench
        per error unit): rounded to float, as double."""
        return tuple(a.astype(np.float32).astype(float) for a in (self.ref_knots, self.gain_knots))


def knot_steps(n_steps: int, every: int) -> np.ndarray:
    """Control steps (indices at rate_hz, dimensionless) that carry a knot: 0, every, 2 every, ... and
    the last step."""
    steps = np.arange(0, n_steps, every)
    return steps if steps[-1] == n_steps - 1 else np.append(steps, n_steps - 1)


def table_bytes(n_steps: int, nx: int, every: int, gain_every: int | None = None) -> int:
    """Flash (bytes) of the float tables of n_steps control steps: a reference knot (nx + 4 floats)
    every `every` steps, a gain knot (48 floats) every `gain_every` (default: every) steps."""
    g = every if gain_every is None else gain_every
    return (len(knot_steps(n_steps, every)) * (nx + 4) + len(knot_steps(n_steps, g)) * N_GAIN) * 4


def auto_spacing(n_steps: int, nx: int, budget: int = TABLE_BUDGET_BYTES) -> tuple[int, int]:
    """(every, gain_every): full rate if it fits `budget` bytes, else the gains every GAIN_EVERY
    steps (or every, if coarser) and the reference at the finest spacing that fits."""
    if table_bytes(n_steps, nx, 1, 1) <= budget:
        return 1, 1
    for every in range(1, n_steps + 1):
        g = max(every, GAIN_EVERY)
        if table_bytes(n_steps, nx, every, g) <= budget:
            return every, g
    raise QuadoptError(f"a tracking table of {n_steps} steps does not fit {budget} bytes")


def _spacing(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise QuadoptError(f"the {name} knot spacing must be an integer >= 1 control steps, got {v!r}")
    return int(v)


def track_tables(plan: Plan, rate_hz: float = 250.0, every: int | None = None, gain_every: int | None = None,
                 Q=None, R=None) -> TrackTables:
    """The TVLQR schedule of `plan` at rate_hz (Hz; quadopt.lqr.tvlqr.gain_schedule) as knot tables:
    x*, u* every `every` control steps and K every `gain_every` (default: every); every None: both
    from `auto_spacing` (full rate if it fits the flash budget)."""
    sched = gain_schedule(plan, rate_hz, Q, R)
    S = len(sched.t)
    if every is None:
        every, auto_g = auto_spacing(S, plan.model.nx)
        gain_every = auto_g if gain_every is None else gain_every
    every = _spacing("reference", every)
    gain_every = _spacing("gain", every if gain_every is None else gain_every)
    wrench = np.array(plan.model.wrench.map(S)(sched.u_ref.T)).T
    ref = np.hstack([sched.x_ref, wrench])
    return TrackTables(ref[knot_steps(S, every)], flatten_gains(sched.K)[knot_steps(S, gain_every)], every,
                       gain_every, S, float(rate_hz), sched, plan.model)


def step_index(t, rate_hz: float, n_steps: int) -> np.ndarray:
    """The control step holding time t (s): floor(t rate + EARLY_S), clamped to [0, n_steps - 1]
    (the same arithmetic as the C lookup, in double)."""
    k = np.floor(np.asarray(t, float) * rate_hz + EARLY_S)
    return np.clip(k, 0, n_steps - 1).astype(int)


def _lerp(knots: np.ndarray, every: int, n_steps: int, k: np.ndarray) -> np.ndarray:
    """Rows of knots (every `every` steps, and the last) at steps k, linear in between."""
    last = n_steps - 1
    j = k // every
    k0, k1 = j * every, np.minimum((j + 1) * every, last)
    j1 = np.minimum(j + 1, len(knots) - 1)
    f = np.where(k1 > k0, (k - k0) / np.maximum(k1 - k0, 1), 0.0)
    return knots[j] + f[:, None] * (knots[j1] - knots[j])


def interpolate(tables: TrackTables, k, knots: tuple | None = None) -> np.ndarray:
    """Rows [x* (SI, NED / body FRD), u* (N, N·m), K] at control steps k: linear between the knots
    around each step (the numpy mirror of the C lookup); knots: (reference, gain) knots, default the stored (float-rounded) ones."""
    ref, gain = tables.stored() if knots is None else knots
    k = np.atleast_1d(np.asarray(k, int))
    return np.hstack([_lerp(ref, tables.every, tables.n_steps, k), _lerp(gain, tables.gain_every, tables.n_steps, k)])


def fly_tables(plan: Plan, tables: TrackTables, mismatch: Mismatch = Mismatch(), substeps: int = 4,
               compiled: bool = True):
    """The Python closed loop of the exported tracker: the plan flown at the tables' rate (Hz) with the
    interpolated tables (quaternion x* renormalised, as the C law does) through `scheduled_law` on
    the wrench model, from the plan's initial state. Returns the Trajectory."""
    wm = wrench_model(plan.model)
    ref = interpolate(tables, np.arange(tables.n_steps))
    kind = wm.attitude_kind
    if kind.unit_norm:
        i = wm.index(kind.state_names[0])
        ref[:, i:i + kind.size] = kind.normalised(ref[:, i:i + kind.size])
    return closed_loop(wm, scheduled_law(wm), plan.x[0], tables.n_steps / tables.rate_hz, tables.rate_hz, ref,
                       mismatch, substeps, compiled)


def plan_for(track, vehicle, attitude: str) -> Plan:
    """The Plan of `track` (a Plan, a quadopt.ocp Solution or a result folder: t in s, states in NED /
    body FRD), checked to be planned on `vehicle` (same name) with `attitude` (QuadoptError otherwise)."""
    from .lqr.tvlqr import load_plan, plan_from_solution

    plan = track if isinstance(track, Plan) else (load_plan(track) if isinstance(track, (str, Path))
                                                  else plan_from_solution(track))
    m = plan.model
    if m.vehicle.name != vehicle.name or m.attitude != attitude:
        raise QuadoptError(f"the flight '{plan.name}' was planned for vehicle '{m.vehicle.name}' with attitude "
                           f"{m.attitude}: export it for that (got '{vehicle.name}', {attitude})")
    return plan


# ----------------------------------------------------------------------------------------------
# the exported functions


def _law_function(vehicle, attitude: str) -> ca.Function:
    """track_law(x, x_ref, u_ref, K) -> (pwm_us, thrust_N), u_ref a wrench, K 48 column-major."""
    wm = build_model(vehicle, attitude, "wrench")
    local, _ = error_functions(wm)
    kind = wm.attitude_kind
    x, xr = ca.SX.sym("x", wm.nx), ca.SX.sym("x_ref", wm.nx)
    ur, k = ca.SX.sym("u_ref", 4), ca.SX.sym("K", N_GAIN)
    if kind.unit_norm:  # an interpolated q* is shorter than 1: the error map needs a unit one
        i = wm.index(kind.state_names[0])
        xr_n = ca.vertcat(xr[:i], kind.normalised(xr[i:i + kind.size]), xr[i + kind.size:])
    else:
        xr_n = xr
    thrust, _ = desaturation_function(vehicle)(ur - ca.mtimes(ca.reshape(k, 4, N_ERROR), local(x, xr_n)))
    pwm = thrust_to_input(build_model(vehicle, attitude, "pwm"), thrust)
    return ca.Function(LAW, [x, xr, ur, k], ca.cse([pwm, thrust]), ["x", "x_ref", "u_ref", "K"],
                       ["pwm_us", "thrust_N"])


def _outputs(vehicle, rotor_docs) -> list:
    return [ArgDoc("pwm_us", vehicle.n_rotors, rotor_docs("pwm{i}", "us", "pwm pulse width")),
            ArgDoc("thrust_N", vehicle.n_rotors, rotor_docs("thrust{i}", "N", "desaturated thrust"))]


def _safe(vehicle) -> dict:
    idle = float(propulsion.pwm_to_thrust(vehicle, vehicle.pwm_min_us))
    return {"pwm_us": [float(vehicle.pwm_min_us)] * vehicle.n_rotors, "thrust_N": [idle] * vehicle.n_rotors}


def track_functions(pkg: str, tables: TrackTables, plan_name: str, state_docs, wrench_docs,
                    rotor_docs, real: str = "float") -> tuple[ExportedFunction, dict]:
    """(ExportedFunction `track_law` (x, x_ref in NED / body FRD, u_ref in N and N·m -> pwm_us,
    thrust_N), {relative path: text} of the glue: include/<pkg>_track_step.h and src/<pkg>_track_step.c
    with the tables and `<pkg>_track_step`)."""
    vehicle, kind = tables.model.vehicle, tables.model.attitude_kind
    fn = _law_function(vehicle, tables.model.attitude)
    lo, hi = vehicle.thrust_min_N, vehicle.thrust_max_N
    safe = _safe(vehicle)
    guard = Guard(safe=safe, saturation=("thrust_N", lo, hi),
                  doc=f"every motor at pwm_min: pwm_us = {vehicle.pwm_min_us:g} us, thrust_N = "
                      f"{safe['thrust_N'][0]:.6g} N.")
    law = ExportedFunction(
        fn,
        "TVLQR tracking law at one control step: delta = error of x from x_ref (12 errors"
        + (", x_ref's quaternion renormalised first" if kind.unit_norm else "")
        + ") -> wrench = u_ref - K delta -> prioritised desaturation (roll and pitch first, then thrust, then "
        f"yaw; rotor limits [{lo:g}, {hi:g}] N) -> rotor thrust -> pwm. {pkg}_track_step calls it with the "
        "tables of the exported flight; call it yourself for another reference.",
        [ArgDoc("x", tables.nx, state_docs(" (current state)")),
         ArgDoc("x_ref", tables.nx, state_docs(" (reference state)")),
         ArgDoc("u_ref", 4, [(n, u, m + " (planned wrench)") for n, u, m in wrench_docs]),
         ArgDoc("K", N_GAIN, [(f"K{c % 4}_{c // 4}", "N or N*m per error unit",
                               f"gain of wrench element {c % 4} (T, l, m, n) on error {ERROR_NAMES[c // 4]}")
                              for c in range(N_GAIN)])],
        _outputs(vehicle, rotor_docs), guard)
    return law, {f"include/{pkg}_{STEP}.h": _glue_header(pkg, tables, plan_name, vehicle),
                 f"src/{pkg}_{STEP}.c": _glue_source(pkg, tables, vehicle, real)}


def _hex(v: float, real: str = "float") -> str:
    """An exact C literal of v in `real` (float: v rounded to float first)."""
    return float(np.float32(v)).hex() + "f" if real == "float" else float(v).hex()


def _glue_header(pkg: str, tables: TrackTables, plan_name: str, vehicle) -> str:
    P, M = pkg.upper(), f"{pkg.upper()}_{STEP.upper()}"
    n = vehicle.n_rotors
    return "\n".join([
        f"/* {pkg}_{STEP}.h -- the TVLQR tracker of the flight '{plan_name}', generated by quadopt.",
        " *",
        f" * {pkg}_{STEP}(t, x, pwm_us, thrust_N, &work): one control update at time t (s from the start of",
        f" * the plan) from the state estimate x ({tables.nx} states, the model's order and units). It picks the",
        f" * control step k = floor(t * {tables.rate_hz:g} Hz + {EARLY_S:g}) (clamped to the plan's {tables.n_steps}"
        " steps: before",
        " * the start the first, after the end the last is held), interpolates the reference x*, u* (planned",
        f" * wrench) and the gain K_k linearly between the knots around k (a reference knot every {tables.every}",
        f" * step(s), a gain knot every {tables.gain_every}) and calls {pkg}_{LAW}. Call it at {tables.rate_hz:g} Hz;",
        " * write pwm_us to the ESC timers.",
        f" * Returns the status of {pkg}_{LAW}; {P}_ERR_NONFINITE (and the safe output: every motor at",
        f" * pwm_min) for a non-finite t; {P}_ERR_WORK for a NULL work.",
        " */", f"#ifndef {M}_H", f"#define {M}_H", f'#include "{pkg}.h"  /* {pkg}_real */',
        f'#include "{pkg}_status.h"', f'#include "{pkg}_{LAW}.h"', "",
        f"#define {M}_X_SIZE {tables.nx}", f"#define {M}_PWM_US_SIZE {n}", f"#define {M}_THRUST_N_SIZE {n}",
        f"#define {M}_RATE_HZ {tables.rate_hz:g}", f"#define {M}_N_STEPS {tables.n_steps}",
        f"#define {M}_EVERY {tables.every}", f"#define {M}_N_REF_KNOTS {len(tables.ref_knots)}",
        f"#define {M}_REF_ROW {tables.ref_size}", f"#define {M}_GAIN_EVERY {tables.gain_every}",
        f"#define {M}_N_GAIN_KNOTS {len(tables.gain_knots)}", f"#define {M}_GAIN_ROW {N_GAIN}",
        f"#define {M}_TABLE_BYTES {tables.bytes}", "",
        "typedef struct {", f"  {pkg}_{LAW}_work_t law;", f"  {pkg}_real ref[{tables.ref_size}];",
        f"  {pkg}_real K[{N_GAIN}];",
        f"}} {pkg}_{STEP}_work_t;", "",
        f"int {pkg}_{STEP}({pkg}_real t, const {pkg}_real x[{tables.nx}], {pkg}_real pwm_us[{n}], "
        f"{pkg}_real thrust_N[{n}], {pkg}_{STEP}_work_t *work);", "", f"#endif /* {M}_H */", ""])


def _glue_source(pkg: str, tables: TrackTables, vehicle, real: str) -> str:
    P, M = pkg.upper(), f"{pkg.upper()}_{STEP.upper()}"
    nx, n = tables.nx, vehicle.n_rotors
    safe = _safe(vehicle)
    h = lambda v: _hex(v, real)  # noqa: E731
    table = lambda knots: ["  " + ", ".join(h(v) for v in row) + "," for row in knots]  # noqa: E731
    R = f"{pkg}_real"
    return "\n".join([
        f"/* {pkg}_{STEP}.c -- generated by quadopt: the tracker's tables (knots of [x*, u*] and of K, float)",
        " * and their lookup; the law itself is the generated track_law. */",
        f'#include "{pkg}.h"', f'#include "{pkg}_guard.h"', "",
        f"static const {R} ref_table[{M}_N_REF_KNOTS * {M}_REF_ROW] = {{", *table(tables.ref_knots), "};", "",
        f"static const {R} gain_table[{M}_N_GAIN_KNOTS * {M}_GAIN_ROW] = {{", *table(tables.gain_knots), "};", "",
        "/* the row of step k of a table with a knot every `every` steps (and at the last step): the knot",
        "   itself on a knot, else written into out, linear between the knots around k */",
        f"static const {R} *lookup(const {R} *table, int row, long k, long every, long n_knots, long last, "
        f"{R} *out) {{",
        "  const long j = k / every, k0 = j * every, k1 = k0 + every < last ? k0 + every : last;",
        "  const long j1 = j + 1 < n_knots ? j + 1 : n_knots - 1;",
        f"  const {R} *a = table + j * row, *b = table + j1 * row;",
        f"  {R} f;", "  int i;",
        "  if (k == k0) return a;",
        f"  f = ({R})(k - k0) / ({R})(k1 - k0);",
        "  for (i = 0; i < row; i++) out[i] = a[i] + f * (b[i] - a[i]);",
        "  return out;", "}", "",
        f"int {pkg}_{STEP}({pkg}_real t, const {pkg}_real x[{nx}], {pkg}_real pwm_us[{n}], "
        f"{pkg}_real thrust_N[{n}], {pkg}_{STEP}_work_t *work) {{",
        "  const long last = " + f"{M}_N_STEPS - 1;",
        "  long k;", "  int i;", f"  const {R} *ref, *K;", f"  {R} s;",
        f"  if (!work) return {P}_ERR_WORK;",
        f"  if (!{pkg}_all_finite(&t, 1)) {{",
        f"    for (i = 0; i < {n}; i++) {{ pwm_us[i] = {h(safe['pwm_us'][0])}; thrust_N[i] = "
        f"{h(safe['thrust_N'][0])}; }}",
        f"    return {P}_ERR_NONFINITE;", "  }",
        f"  s = t * {h(tables.rate_hz)} + {h(EARLY_S)};",
        f"  k = s <= {h(0.0)} ? 0 : s >= ({pkg}_real)last ? last : (long)s; /* the step holding t, clamped */",
        f"  ref = lookup(ref_table, {M}_REF_ROW, k, {M}_EVERY, {M}_N_REF_KNOTS, last, work->ref);",
        f"  K = lookup(gain_table, {M}_GAIN_ROW, k, {M}_GAIN_EVERY, {M}_N_GAIN_KNOTS, last, work->K);",
        f"  return {pkg}_{LAW}(x, ref, ref + {nx}, K, pwm_us, thrust_N, &work->law);", "}", ""])


def step_symbol(pkg, tables: TrackTables, vehicle) -> ExportedSymbol:
    """An ExportedSymbol for `<pkg>_track_step` (for the test harness of quadopt.codegen.firmware:
    inputs t and x, outputs pwm_us and thrust_N; its `function` is the law, not the lookup)."""
    law = pkg.symbol(f"{pkg.package_name}_{LAW}")
    n = vehicle.n_rotors
    return dataclasses.replace(
        law, c_name=f"{pkg.package_name}_{STEP}", inputs=(ArgDoc("t", 1), ArgDoc("x", tables.nx)),
        outputs=(ArgDoc("pwm_us", n), ArgDoc("thrust_N", n)),
        header=pkg.out_dir / "include" / f"{pkg.package_name}_{STEP}.h",
        source=pkg.out_dir / "src" / f"{pkg.package_name}_{STEP}.c")


def along_flight_inputs(tables: TrackTables, n: int, seed: int, spread: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """n random (t, x) along the flight: t a random control instant (every third one a random time
    inside its period), x = x*_k plus spread times N(0, 1) of (0.1 m, 0.3 m/s, 0.1 rad, 1 rad/s) per
    group (a quaternion: the perturbed one, normalised)."""
    rng = np.random.default_rng(seed)
    k = rng.integers(0, tables.n_steps, n)
    t = k / tables.rate_hz
    t[::3] += rng.uniform(0.05, 0.95, len(t[::3])) / tables.rate_hz
    x = tables.schedule.x_ref[k].copy()
    kind, m = tables.model.attitude_kind, tables.model
    att = slice(m.index(kind.state_names[0]), m.index(kind.state_names[0]) + kind.size)
    x[:, 0:3] += spread * 0.1 * rng.normal(size=(n, 3))
    x[:, 3:6] += spread * 0.3 * rng.normal(size=(n, 3))
    x[:, att] += spread * 0.1 * rng.normal(size=(n, kind.size))
    x[:, att.stop:] += spread * rng.normal(size=(n, 3))
    if kind.unit_norm:
        x[:, att] = kind.normalised(x[:, att])
    return t, x


def track_cost(pkg, tables: TrackTables, vehicle, build_dir, n: int = 200, seed: int = 0) -> dict | None:
    """Instructions (dimensionless counts) of one `track_step` on the emulated STM32F405 at n random states along the
    flight: {"max", "mean", "median", "at_knot_max" (t on a knot), "between_max", "n"}; None without
    the cross tools."""
    from .codegen import firmware as fwm

    tc = fwm.toolchain()
    if not all(tc[t] for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU)):
        return None
    t, x = along_flight_inputs(tables, n, seed)
    sym = step_symbol(pkg, tables, vehicle)
    st = {"symbol": sym, "inputs": [np.asarray(t, np.float32)[:, None].astype(float),
                                    np.asarray(x, np.float32).astype(float)],
          "expected": np.zeros((n, 2 * vehicle.n_rotors)), "label": STEP}
    elf = fwm.build_harness(pkg, [st], build_dir, platform="qemu", rtol=1e30, atol=1e30)
    ins = fwm.run_harness(elf, platform="qemu", timeout=300, count=True).suites[STEP].insns
    k = step_index(np.asarray(t, np.float32), tables.rate_hz, tables.n_steps)
    last = k == tables.n_steps - 1
    on = ((k % tables.every == 0) | last) & ((k % tables.gain_every == 0) | last)  # no interpolation
    return {"max": int(ins.max()), "mean": float(ins.mean()), "median": float(np.median(ins)),
            "at_knot_max": int(ins[on].max()) if on.any() else None,
            "between_max": int(ins[~on].max()) if (~on).any() else None, "n": int(n)}


def readme_section(pkg: str, tables: TrackTables, plan_name: str, cost: dict | None) -> str:
    """Markdown: the exported tracker, its tables and their flash (bytes), its cost (instructions)."""
    P = pkg
    S, D, G = tables.n_steps, tables.every, tables.gain_every
    full = table_bytes(S, tables.nx, 1)
    L = ["## Tracking a planned flight (TVLQR)", "",
         f"`{P}_track_step(t, x, pwm_us, thrust_N, &work)` flies the plan `{plan_name}` ({S} control steps at "
         f"{tables.rate_hz:g} Hz, {S / tables.rate_hz:.3f} s): it looks up the reference state x*, the planned "
         "wrench u* and the TVLQR gain K_k of the control step holding t (`quadopt track`'s schedule: the plan "
         "linearised in error coordinates at every step, the discrete Riccati equation recursed backwards) and "
         f"calls `{P}_track_law`: state error -> wrench = u* - K delta -> prioritised desaturation -> rotor "
         "thrust -> pwm. Call it at that rate with t counted from the start of the plan.", "",
         f"Tables (`src/{P}_track_step.c`, const float in flash): {len(tables.ref_knots)} knots of x*, u* "
         f"({tables.ref_size} floats), one every {D} control step(s), and {len(tables.gain_knots)} of K (48 floats), "
         f"one every {G}{'; linear in between' if max(D, G) > 1 else ''}: {tables.bytes:,} B of the "
         f"{FLASH_BYTES // 1024} KiB budget (the full-rate schedule would be {full:,} B).", ""]
    if cost:
        L += [f"Instructions per `{P}_track_step` on the emulated STM32F405 ({cost['n']} random states along the "
              f"flight): median {cost['median']:.0f}, max {cost['max']}.", ""]
    return "\n".join(L)
