"""Code-generation benchmarks for `quadopt bench` (each figure with its baseline, same run).

- ``host-sim``: 10,000 RK4 steps of the FPV250 model as one compiled C call (a compiled ``mapaccum``,
  the loop `simulate(..., compiled=True)` runs) against the same steps as a Python loop over the
  CasADi VM. Medians of several runs. Goal: >= 50x faster and < 1 us per step.
- ``stm32``: the `export_model` package cross-compiled for the Cortex-M4F: exact instructions per RK4
  step (12 states, 1 substep; goal <= 2000) and per mixer call on the emulated STM32F405 (the
  dev-only ``qemu-insn-count`` plugin; n/a where it is absent); flash and static RAM of an image
  holding only the export and the libm it pulls in (goal < 16 KiB flash, zero heap); stack per call
  from ``-fstack-usage`` (goal < 1 KiB), with the stack painted on target as a cross-check.
"""
from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["BENCHMARKS", "host_sim", "stm32"]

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
    """10,000 RK4 steps of the FPV250 model: compiled mapaccum vs Python loop over the CasADi VM."""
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
    """STM32F4 export: instructions per RK4 step and per mixer call (emulated M4F), flash/RAM, stack."""
    from .codegen import firmware as fwm
    from .export import export_model
    from .dynamics import build_model
    from .vehicle import load_vehicle

    tc = fwm.toolchain()
    cross = all(tc[t] for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.ARM_SIZE))
    names = ["instructions per RK4 step (12 states, 1 substep)", "instructions per mixer call",
             "flash of the export incl. libm", "static RAM of the export", "max stack per call (-fstack-usage)"]
    if not cross:
        return [_figure(n, None, "", "arm-none-eabi toolchain absent") for n in names]
    vehicle = load_vehicle(VEHICLE)
    model = build_model(vehicle, "euler123", "thrust")
    with tempfile.TemporaryDirectory(prefix="quadopt-bench-stm32-") as tmp:
        tmp = Path(tmp)
        pkg = export_model(vehicle, tmp / "pkg", target="stm32f4", precision="float", substeps=1)
        x0, u = _flight(model)
        wrench = np.array([vehicle.weight_N * 1.1, 0.01, -0.01, 0.002])
        step_args = [x0[None, :], u[None, :], np.array([[STEP_S]])]
        figures = []
        tool_note = ""
        if fwm.insn_count_tool() is None:
            tool_note = "qemu-insn-count absent (dev-only: ../shared/tools, or $QUADOPT_QEMU_INSN_COUNT)"
        elif not tc[fwm.QEMU]:
            tool_note = "qemu-system-arm absent"
        n_step = fwm.count_instructions(pkg, f"{pkg.package_name}_rk4_step", step_args, tmp / "insn_step") if not tool_note else None
        n_mix = fwm.count_instructions(pkg, f"{pkg.package_name}_mixer", [wrench[None, :]], tmp / "insn_mix") if not tool_note else None
        note = tool_note or "exact guest instructions on QEMU netduinoplus2 (not cycles; ~1.5-2x cycles on an M4)"
        figures.append(_figure(names[0], n_step, "insn",
                               note + ("" if n_step is None else f"; goal <= 2000: {'met' if n_step <= 2000 else 'NOT met'}")))
        figures.append(_figure(names[1], n_mix, "insn", tool_note or "unsaturated wrench near hover"))

        sizes = fwm.export_sizes(pkg, tmp / "size")
        heap = [s for s in fwm.elf_forbidden_symbols(sizes["elf"]) if s in ("malloc", "free", "_sbrk", "calloc", "realloc")]
        figures.append(_figure(names[2], sizes["flash"], "bytes",
                               f"{sizes['flash'] / 1024:.1f} KiB, all 5 functions, --gc-sections; goal < 16 KiB: "
                               f"{'met' if sizes['flash'] < 16 * 1024 else 'NOT met'}"))
        work = max(s.work_bytes(4, 4) for s in pkg.symbols)
        figures.append(_figure(names[3], sizes["ram"], "bytes",
                               f".data+.bss; heap: {'none (no malloc/_sbrk linked)' if not heap else heap}; "
                               f"caller-supplied work struct <= {work} B"))

        stack = fwm.stack_usage(pkg, tmp / "stack")
        worst = max(stack, key=lambda k: stack[k]["bound"])
        painted = _painted_stack(fwm, pkg, model, vehicle, step_args, wrench, tmp / "paint") if tc[fwm.QEMU] else None
        bound = stack[worst]["bound"]
        figures.append(_figure(names[4], bound, "bytes",
                               f"{worst} (wrapper + generated code; libm not included); goal < 1 KiB: "
                               f"{'met' if bound < 1024 else 'NOT met'}"
                               + (f"; painted on target incl. libm: max {painted} B" if painted is not None else "")))
    return figures


def _painted_stack(fwm, pkg, model, vehicle, step_args, wrench, build_dir):
    """Deepest stack any exported function really used on the emulated M4F (stack painting)."""
    inputs = {
        "rhs": step_args[:2], "rk4_step": step_args, "mixer": [wrench[None, :]],
        "pwm_to_thrust": [np.full((1, vehicle.n_rotors), 0.5 * (vehicle.pwm_min_us + vehicle.pwm_max_us))],
        "control_law": [step_args[0], step_args[0], wrench[None, :]],
    }
    inputs = {f"{pkg.package_name}_{k}": v for k, v in inputs.items()}
    suites = [fwm.make_cases(s, inputs[s.c_name], np.float32) for s in pkg.symbols if s.c_name in inputs]
    try:
        res = fwm.run_harness(fwm.build_harness(pkg, suites, build_dir, platform="qemu"), timeout=60)
    except RuntimeError:
        return None
    if res.exit_code != 0 or not res.suites:
        return None
    return max(s.stack_bytes for s in res.suites.values())


BENCHMARKS = {"host-sim": host_sim, "stm32": stm32}
