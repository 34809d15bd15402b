"""Code-generation benchmarks for `quadopt bench` (each figure with its baseline, same run).

- ``host-sim``: 10,000 RK4 steps of the FPV250 model as one compiled C call (a compiled ``mapaccum``,
  the loop `simulate(..., compiled=True)` runs) against the same steps as a Python loop over the
  CasADi VM. Medians of several runs. Goal: >= 50x faster and < 1 us per step.
- ``stm32``: the `export_model` package (Euler 123 and quaternion, baked-in and runtime parameters) cross-compiled for the Cortex-M4F:
  per function, exact instructions at hover, along an aggressive manoeuvre and the worst of an
  adversarial sweep (quadopt.export_cost) on the emulated STM32F405 (the project's own QEMU plugin,
  quadopt/data/qemu_plugin, built on first use; goal: bound <= 1.3 x hover); stack per call from
  ``-fstack-usage``; flash and static RAM of an image holding only the export and the libm it pulls
  in (goal < 16 KiB flash, zero heap).
- ``track``: the TVLQR tracker of the circuit: gain schedule time against the solve time, table sizes
  against 128 KiB with the measured tracking cost of the knot spacing, `track_step` instructions.
"""
from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["BENCHMARKS", "host_sim", "stm32", "track"]

VEHICLE = "fpv250"
N_STEPS = 10_000
STEP_S = 1e-3


def _figure(name, value, unit="", note=""):
    return {"name": name, "value": value, "unit": unit, "note": note}


def _interleaved_times(fns: dict, rounds: dict) -> dict:
    """Wall times of each fn, measured in interleaved rounds (so that load from other processes on
    the machine hits every variant alike); fn k runs rounds[k] times in all."""
    times = {k: [] for k in fns}
    for r in range(max(rounds.values())):
        for k, fn in fns.items():
            if r < rounds[k]:
                t0 = time.perf_counter()
                fn()
                times[k].append(time.perf_counter() - t0)
    return times


def _median_time(fn, repeat: int) -> float:
    return statistics.median(_interleaved_times({"f": fn}, {"f": repeat})["f"])


def _flight(model):
    """A non-trivial constant-input flight from near hover (rolling, pitching, yawing)."""
    x0 = model.layout.pack(attitude=[0.1, -0.05, 0.2], rates=[0.2, -0.1, 0.05])  # an euler123 model
    u = model.u_hover * np.array([1.01, 0.995, 0.99, 1.005])
    return x0, u


def host_sim() -> list:
    """10,000 RK4 steps of the FPV250 model: compiled mapaccum vs Python loop over the CasADi VM
    (wall times in ms, ns per step, the speedup ratio)."""
    import casadi as ca

    from .codegen import compile_function
    from .dynamics import build_model
    from .integrators import discretise
    from .simulation import simulate
    from .vehicle import load_vehicle

    model = build_model(load_vehicle(VEHICLE), "euler123", "thrust")
    F = discretise(model.f, "rk4", 1)
    x0, u = _flight(model)
    U = np.tile(u[:, None], (1, N_STEPS))
    H = np.full((1, N_STEPS), STEP_S)
    X0_dm, U_dm, H_dm = ca.DM(x0), ca.DM(U), ca.DM(H)  # the input data, converted once
    roll = compile_function(F.mapaccum("rk4_roll", N_STEPS), derivatives="none")
    compiled = roll.is_a("External")

    def run_compiled():  # the C loop: casadi DM in and out
        return roll(X0_dm, U_dm, H_dm)

    def run_numpy():  # the same call from numpy arrays, both conversions included
        return np.array(roll(x0, U, H))

    def run_vm():
        x = ca.DM(x0)
        for _ in range(N_STEPS):
            x = F(x, u, STEP_S)
        return np.array(x).ravel()

    run_compiled()  # load and warm
    times = _interleaved_times({"c": run_compiled, "np": run_numpy, "vm": run_vm}, {"c": 21, "np": 21, "vm": 5})
    t_c, t_np, t_vm = (statistics.median(times[k]) for k in ("c", "np", "vm"))
    x_c, x_vm = np.array(run_compiled())[:, -1], run_vm()
    agree = float(np.linalg.norm(x_c - x_vm) / np.linalg.norm(x_vm))

    def run_simulate():
        simulate(model, x0, N_STEPS * STEP_S, STEP_S, inputs=u, switching=False, compiled=True)

    run_simulate()
    t_sim = _median_time(run_simulate, 5)
    ratio = t_vm / t_c
    ns = t_c / N_STEPS * 1e9
    how = "compiled C (gcc -O2, quadopt.codegen cache)" if compiled else "NO COMPILER: casadi VM fallback"
    return [
        _figure("compiled mapaccum, 10k RK4 steps", t_c * 1e3, "ms",
                f"median of 21 (best {min(times['c']) * 1e3:.2f}); {how}; DM in/out"),
        _figure("Python loop over CasADi VM, 10k RK4 steps", t_vm * 1e3, "ms",
                f"median of 5 (best {min(times['vm']) * 1e3:.0f}), the baseline; runs interleaved"),
        _figure("speedup compiled / VM loop", ratio, "x",
                f"goal >= 50x: {'met' if ratio >= 50 else 'NOT met'}; final states differ by {agree:.1e} (relative)"),
        _figure("compiled time per RK4 step", ns, "ns/step", f"goal < 1000 ns: {'met' if ns < 1000 else 'NOT met'}"),
        _figure("same call from numpy (4x10k in, 12x10k out)", t_np * 1e3, "ms",
                f"median of 21; {t_vm / t_np:.0f}x, {t_np / N_STEPS * 1e9:.0f} ns/step incl. numpy<->DM conversion"),
        _figure("simulate(compiled=True), 10k steps", t_sim * 1e3, "ms",
                "end to end incl. input schedule and Trajectory; loop built once per model and reused; median of 5"),
    ]


def stm32() -> list:
    """STM32F4 export, Euler 123 and quaternion: per function hover / typical / worst-case
    instructions (emulated M4F, quadopt's QEMU plugin), flash, stack and RAM (bytes)."""
    from . import export_cost
    from .codegen import firmware as fwm
    from .export import export_model
    from .vehicle import load_vehicle

    tc = fwm.toolchain()
    if not all(tc[t] for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.ARM_SIZE, fwm.QEMU)):
        return [_figure("STM32F4 export", None, "", "arm-none-eabi toolchain or qemu-system-arm absent")]
    vehicle = load_vehicle(VEHICLE)
    figures = []
    with tempfile.TemporaryDirectory(prefix="quadopt-bench-stm32-") as tmp:
        tmp = Path(tmp)
        for att, params in (("euler123", "baked"), ("euler123", "runtime"), ("quaternion", "baked"),
                            ("quaternion", "runtime")):
            tag = f"{att}-{params}"
            pkg = export_model(vehicle, tmp / tag, target="stm32f4", precision="float", attitude=att,
                               parameters=params, measure_cost=False)
            costs = export_cost.measure(pkg, vehicle, att, tmp / f"cost_{tag}")
            sizes = fwm.export_sizes(pkg, tmp / f"size_{tag}")
            stack = fwm.stack_usage(pkg, tmp / f"stack_{tag}")
            heap = [s for s in fwm.elf_forbidden_symbols(sizes["elf"]) if s in ("malloc", "free", "_sbrk")]
            for name, c in costs.items():
                b = export_cost.bound(c["worst"])
                sym = pkg.symbol(f"{pkg.package_name}_{name}")
                figures.append(_figure(
                    f"{tag} {name}: worst-case instructions", c["worst"], "insn",
                    f"hover {c['hover']}, typical mean {c['typical_mean']:.0f} / max {c['typical_max']}, "
                    f"sweep of {c['n_adversarial']}; bound {b} = {b / c['hover']:.2f} x hover (goal <= 1.3: "
                    f"{'met' if b <= 1.3 * c['hover'] else 'NOT met'}); stack {stack[sym.c_name]['bound']} B "
                    f"(-fstack-usage), work struct {sym.work_bytes(4, 4)} B"))
            figures.append(_figure(f"{tag}: flash of the export incl. libm", sizes["flash"], "bytes",
                                   f"all 5 functions, --gc-sections; goal < 16 KiB: "
                                   f"{'met' if sizes['flash'] < 16 * 1024 else 'NOT met'}"))
            figures.append(_figure(f"{tag}: static RAM of the export", sizes["ram"], "bytes",
                                   f".data+.bss; heap: {'none' if not heap else heap}"))
        for att in ("euler123", "quaternion"):
            figures += _hover_law(vehicle, att, tmp)
    return figures


def _hover_law(vehicle, att: str, tmp: Path) -> list:
    """The exported hover LQR (state error -> pwm): instructions with no rotor saturated, and saturated."""
    from .export import export_model
    from .export_lqr import lqr_cost

    pkg = export_model(vehicle, tmp / f"lqr-{att}", target="stm32f4", precision="float", attitude=att,
                       controller="lqr", measure_cost=False)
    c = lqr_cost(pkg, vehicle, att, tmp / f"lqr_cost_{att}")
    return [
        _figure(f"{att} lqr_hover: one update, no rotor saturated", c["unsaturated_max"], "insn",
                f"max of {c['n_unsaturated']} random states near hover (status OK), mean "
                f"{c['unsaturated_mean']:.0f}, at the trim {c['hover']}; goal <= 600: "
                f"{'met' if c['unsaturated_max'] <= 600 else 'NOT met'}"),
        _figure(f"{att} lqr_hover: one update, rotors saturated", c["saturated_max"], "insn",
                f"max of {c['n_saturated']} random states (status SATURATED); worst incl. "
                f"{c['n_adversarial']} adversarial inputs {c['worst']}"),
    ]


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def track() -> list:
    """The exported TVLQR tracker of the circuit (planned with thrust_reserve 0.15 and gate_margin_m
    0.05): the gain schedule's time against the solve's, the tables against 128 KiB of flash (full
    rate, and the knot spacing export-c picks) with the tracking cost of that spacing measured in the
    Python closed loop of the exported tables (true mass and +10 %), and `track_step` instructions
    per update on the emulated Cortex-M4 (circuit and hop)."""
    from . import export_track as et
    from .codegen import firmware as fwm
    from .export import export_model
    from .lqr import Mismatch
    from .lqr.tracking import deviation_and_passes
    from .lqr.tvlqr import gain_schedule, plan_from_solution
    from .ocp import solve
    from .ocp.spec import load_problem
    from .vehicle import load_vehicle

    figures = []
    sol, t_solve = _timed(lambda: solve(load_problem("circuit").with_changes(thrust_reserve=0.15,
                                                                              gate_margin_m=0.05)))
    plan = plan_from_solution(sol)
    gain_schedule(plan, 250.0)  # warm (casadi map, Bryson weights)
    t_gain = _median_time(lambda: gain_schedule(plan, 250.0), 3)
    S = len(gain_schedule(plan, 250.0).t)
    figures += [
        _figure("circuit solve (reserve 0.15, gate margin 5 cm)", t_solve, "s",
                f"end to end, one run (compile cache as found); planned T {sol.final_time_s:.4f} s"),
        _figure("circuit TVLQR gain schedule at 250 Hz", t_gain * 1e3, "ms",
                f"median of 3, {S} steps (linearise + backward Riccati); {t_gain / t_solve:.2%} of the solve"),
    ]
    auto = et.auto_spacing(S, plan.model.nx)
    one = next(D for D in range(1, S) if et.table_bytes(S, plan.model.nx, D) <= et.TABLE_BUDGET_BYTES)
    for every, gain_every in ((1, 1), auto, (one, one)):
        tab = et.track_tables(plan, 250.0, every, gain_every)
        res = []
        for ms in (1.0, 1.1):
            dev, passes = deviation_and_passes(et.fly_tables(plan, tab, Mismatch(mass_scale=ms)), tab.schedule, plan)
            res.append(f"mass x{ms:g}: {dev.max() * 100:.2f} cm, {int((passes <= 0.3).sum())} of {len(passes)} gates")
        figures.append(_figure(f"circuit tables, x* every {every} step(s), K every {gain_every}", tab.bytes, "bytes",
                               f"{'fits' if tab.bytes <= et.FLASH_BYTES else 'does NOT fit'} 128 KiB"
                               f"{' (the default)' if (every, gain_every) == auto else ''}; closed loop of these "
                               f"tables (largest deviation from the plan, gates passed): {'; '.join(res)}"))
    tc = fwm.toolchain()
    if not all(tc[t] for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.ARM_SIZE, fwm.QEMU)):
        return figures + [_figure("track_step on the STM32F4", None, "", "arm-none-eabi toolchain or qemu absent")]
    vehicle = load_vehicle(VEHICLE)
    hop = solve(load_problem("hop").with_changes(thrust_reserve=0.15))
    with tempfile.TemporaryDirectory(prefix="quadopt-bench-track-") as tmp:
        tmp = Path(tmp)
        for name, p, att in (("circuit", plan, "quaternion"), ("hop", plan_from_solution(hop), "euler123")):
            pkg = export_model(vehicle, tmp / name, attitude=att, track=p, measure_cost=False)
            tab = et.track_tables(p, 250.0)
            c = et.track_cost(pkg, tab, vehicle, tmp / f"cost_{name}")
            size = fwm.export_sizes(pkg, tmp / f"size_{name}", roots=[f"{pkg.package_name}_track_step"])
            figures += [
                _figure(f"{name} track_step: instructions per update", c["max"], "insn",
                        f"max of {c['n']} random states along the flight, median {c['median']:.0f}; on a knot "
                        f"{c['at_knot_max']}, between knots {c['between_max']} (x* every {tab.every}, K every "
                        f"{tab.gain_every})"),
                _figure(f"{name}: flash of the export with the tracker", size["flash"], "bytes",
                        f"tables {tab.bytes} B + code; {'fits' if size['flash'] <= et.FLASH_BYTES else 'does NOT fit'} "
                        f"128 KiB; static RAM {size['ram']} B"),
            ]
    return figures


BENCHMARKS = {"host-sim": host_sim, "stm32": stm32, "track": track}
