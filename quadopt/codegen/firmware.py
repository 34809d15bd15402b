"""Build and run a test harness for an embedded export: on an emulated STM32F405 (QEMU
netduinoplus2, Cortex-M4F) or on the host; symbol guards, sizes, stack and instruction counts.

The harness sources (startup, linker script, semihosting, main) are package data in
quadopt/data/firmware/ (so `quadopt bench` works from an installed package); `firmware_dir()` finds
them, or $QUADOPT_FIRMWARE_DIR. The per-test part is generated here: a `cases.c` holding the
input table, the expected outputs (CasADi VM in double, rounded to the package precision) and a small
eval function per exported function. The firmware prints every output as exact hex bytes and exits
0/1 after its own tolerance check (per output argument: max |error| <= atol + rtol * max |expected|);
`run_harness` parses both.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadopt.codegen.cache import CompilerError, build_library
from quadopt.codegen.embedded import CORTEX_M4F_FLAGS, EmbeddedPackage, ExportedSymbol

__all__ = [
    "QEMU_CMD", "toolchain", "firmware_dir", "make_cases", "trajectory_cases", "build_harness", "run_harness", "HarnessResult",
    "forbidden_symbols", "elf_forbidden_symbols", "export_sizes", "stack_usage", "count_instructions",
    "count_instructions_many", "plugin_source", "plugin_library",
    "reference_outputs",
]

ARM_GCC, ARM_NM, ARM_SIZE, QEMU = "arm-none-eabi-gcc", "arm-none-eabi-nm", "arm-none-eabi-size", "qemu-system-arm"
QEMU_CMD = [QEMU, "-M", "netduinoplus2", "-display", "none", "-monitor", "none", "-serial", "none",
            "-chardev", "stdio,id=sh", "-semihosting-config", "enable=on,target=native,chardev=sh"]
FORBIDDEN = re.compile(r"^(malloc|calloc|realloc|free|printf|sprintf|snprintf|puts|scanf|sscanf|"
                       r"_printf_.*|__aeabi_d\w*|__aeabi_[fi]2d|__aeabi_d2\w*|__extendsfdf2|__truncdfsf2|"
                       r"_sbrk|abort|assert|__assert_func)$")
_PACKAGE_FIRMWARE = Path(__file__).resolve().parents[1] / "data" / "firmware"
_PACKAGE_PLUGIN = Path(__file__).resolve().parents[1] / "data" / "qemu_plugin"


def toolchain() -> dict:
    """Paths of the cross tools (None where missing)."""
    return {t: shutil.which(t) for t in (ARM_GCC, ARM_NM, ARM_SIZE, QEMU, "gcc")}


def firmware_dir() -> Path:
    """Folder of the harness sources: $QUADOPT_FIRMWARE_DIR, else the package data."""
    d = Path(os.environ.get("QUADOPT_FIRMWARE_DIR") or _PACKAGE_FIRMWARE)
    if not (d / "main.c").is_file():
        raise FileNotFoundError(f"harness sources not found in {d} (set QUADOPT_FIRMWARE_DIR)")
    return d


def _run(cmd, timeout=120, cwd=None, check=True):
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, cwd=cwd)
    if check and p.returncode != 0:
        raise RuntimeError(f"command failed ({p.returncode}): {' '.join(map(str, cmd))}\n{p.stdout}\n{p.stderr}")
    return p


# ----------------------------------------------------------------------------------------------
# test vectors


def reference_outputs(sym: ExportedSymbol, inputs) -> np.ndarray:
    """CasADi VM in double: inputs is a list (one per function input) of (n_cases, size) arrays;
    returns (n_cases, total output size), outputs concatenated, each flattened column-major."""
    f = sym.function
    n = inputs[0].shape[0]
    args = []
    for i, a in enumerate(inputs):
        r, c = f.size1_in(i), f.size2_in(i)
        a = np.asarray(a, dtype=float).reshape(n, r * c)
        # map() takes the n cases side by side: (r, c*n); case k occupies columns k*c..(k+1)*c
        args.append(np.hstack([a[k].reshape(r, c, order="F") for k in range(n)]))
    outs = f.map(n).call(args)
    cols = []
    for i, o in enumerate(outs):
        r, c = f.size1_out(i), f.size2_out(i)
        o = np.asarray(o, dtype=float).reshape(r, c * n)
        cols.append(np.stack([o[:, k * c:(k + 1) * c].ravel(order="F") for k in range(n)]))
    return np.hstack(cols)


def trajectory_cases(sym: ExportedSymbol, inputs, expected, dtype, *, chain=(0, 0)) -> dict:
    """A suite that runs on target as one trajectory: case 0 takes its inputs from the table; each
    later case takes input chain[0] from the previous case's output chain[1] (its table entry is
    ignored), the others from the table. expected: (n_cases, total output size), e.g. a double
    reference trajectory computed elsewhere."""
    inputs = [np.asarray(a, dtype=dtype).astype(float).reshape(len(a), -1) for a in inputs]
    return {"symbol": sym, "inputs": inputs, "expected": np.asarray(expected, float), "chain": tuple(chain)}


def make_cases(sym: ExportedSymbol, inputs, dtype) -> dict:
    """One suite: inputs rounded to the package precision (so the VM sees exactly what C sees)."""
    inputs = [np.asarray(a, dtype=dtype).astype(float).reshape(len(a), -1) for a in inputs]
    for a, d in zip(inputs, sym.inputs):
        if a.shape[1] != d.size:
            raise ValueError(f"{sym.c_name} input {d.name}: {a.shape[1]} columns, expected {d.size}")
    return {"symbol": sym, "inputs": inputs, "expected": reference_outputs(sym, inputs)}


def _c_literal(v: float, real: str) -> str:
    if np.isnan(v):
        return "NAN"  # C99 <math.h>: float constant expressions
    if np.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return float(v).hex() + ("f" if real == "float" else "")


def _cases_source(package: EmbeddedPackage, suites, rtol, atol) -> str:
    with np.errstate(over="ignore"):  # expected values beyond float range are written as inf
        return _cases_text(package, suites, rtol, atol)


def _cases_text(package: EmbeddedPackage, suites, rtol, atol) -> str:
    real = package.real_type
    L = ["/* Generated by quadopt.codegen.firmware: test tables and eval glue. */",
         f"#define QH_REAL {real}", "#include <math.h>", '#include "qh_harness.h"', f'#include "{package.package_name}.h"', ""]
    max_out = 1
    entries = []
    for k, st in enumerate(suites):
        sym: ExportedSymbol = st["symbol"]
        X = np.hstack(st["inputs"])
        Y = st["expected"]
        n, n_in, n_out = X.shape[0], X.shape[1], Y.shape[1]
        max_out = max(max_out, n_out)
        L.append(f"static const qh_real in_{k}[{n * n_in}] = {{")
        L += ["  " + ", ".join(_c_literal(v, real) for v in row) + "," for row in X]
        L.append("};")
        L.append(f"static const qh_real exp_{k}[{n * n_out}] = {{")
        L += ["  " + ", ".join(_c_literal(v, real) for v in np.asarray(row, dtype=np.float32 if real == "float"
                                                                      else float)) + "," for row in Y]
        L.append("};")
        args, off = [], 0
        for d in sym.inputs:
            # a parameter struct of n reals is laid out as n reals (one type, no padding)
            args.append(f"(const {d.struct} *)(const void *)(in + {off})" if d.struct
                        else f"in[{off}]" if d.size == 1 else f"in + {off}")
            off += d.size
        off = 0
        for d in sym.outputs:
            args.append(f"out + {off}")
            off += d.size
        chain = st.get("chain")
        if chain is None:
            L += [f"static int eval_{k}(const qh_real *in, qh_real *out) {{",
                  f"  static {sym.c_name}_work_t work;", "  int rc;", "  qh_probe_start();",
                  f"  rc = {sym.c_name}({', '.join(args)}, &work);", "  qh_probe_stop();", "  return rc;", "}", ""]
        else:  # a trajectory: after the first case, input `ci` is the previous case's output `co`
            ci, co = chain
            i_off = sum(d.size for d in sym.inputs[:ci])
            o_off = sum(d.size for d in sym.outputs[:co])
            size = sym.inputs[ci].size
            args[ci] = "state"
            L += [f"static int eval_{k}(const qh_real *in, qh_real *out) {{",
                  f"  static {sym.c_name}_work_t work;", f"  static qh_real state[{size}];",
                  "  static int started;", "  int rc, i;",
                  f"  if (!started) {{ for (i = 0; i < {size}; i++) state[i] = in[{i_off} + i]; started = 1; }}",
                  "  qh_probe_start();",
                  f"  rc = {sym.c_name}({', '.join(args)}, &work);", "  qh_probe_stop();",
                  f"  for (i = 0; i < {size}; i++) state[i] = out[{o_off} + i];", "  return rc;", "}", ""]
        sizes = [d.size for d in sym.outputs]
        if sum(sizes) != n_out:
            raise ValueError(f"{sym.c_name}: output sizes {sizes} do not add up to {n_out} expected columns")
        L.append(f"static const int groups_{k}[{len(sizes)}] = {{{', '.join(map(str, sizes))}}};")
        L.append("")
        label = st.get("label", sym.c_name)  # suites are reported by label (default: the C name)
        entries.append(f'  {{"{label}", {n}, {n_in}, {n_out}, in_{k}, exp_{k}, eval_{k}, '
                       f'{len(sizes)}, groups_{k}}},')
    L += ["const qh_suite qh_suites[] = {"] + entries + ["};",
          f"const int qh_n_suites = {len(suites)};",
          f"const qh_real qh_rtol = {_c_literal(rtol, real)};",
          f"const qh_real qh_atol = {_c_literal(atol, real)};",
          f"qh_real qh_out[{max_out}];", ""]
    return "\n".join(L)


# ----------------------------------------------------------------------------------------------
# build and run


def build_harness(package: EmbeddedPackage, suites, build_dir, *, platform: str = "qemu",
                  rtol: float = 1e-5, atol: float = 1e-6, optimise: str = "-O2", library=None) -> Path:
    """Compile package + harness into build_dir/fw.elf (platform 'qemu') or build_dir/harness (host).
    suites: list of make_cases(...) dicts. Uses the package's own warning flags (-Werror).
    library: link this already built archive of the export (e.g. the lib<pkg>.a its Makefile made)
    instead of compiling the package sources."""
    b = Path(build_dir)
    b.mkdir(parents=True, exist_ok=True)
    fw = firmware_dir()
    (b / "cases.c").write_text(_cases_source(package, suites, rtol, atol))
    real = package.real_type
    common = [f"-DQH_REAL={real}", f"-I{fw}"]
    if platform == "qemu":
        flags = package.cflags("stm32f4")[:]
        flags = [f for f in flags if not f.startswith("-O")] + [optimise]
        exe = b / "fw.elf"
        srcs = [fw / "startup.c", fw / "semihost.c", fw / "main.c", b / "cases.c",
                *([Path(library)] if library else package.sources)]
        cmd = [ARM_GCC, *flags, *common, "-fstack-usage", "-nostartfiles", f"-T{fw / 'stm32f405.ld'}",
               "-Wl,--gc-sections", f"-Wl,-Map={b / 'fw.map'}", "-o", exe, *srcs, "-lm", "-lgcc"]
    elif platform == "host":
        flags = [f for f in package.cflags("host") if not f.startswith("-O")] + [optimise]
        exe = b / "harness"
        srcs = [fw / "host_io.c", fw / "main.c", b / "cases.c", *([Path(library)] if library else package.sources)]
        cmd = ["gcc", *flags, *common, "-o", exe, *srcs, "-lm"]
    else:
        raise ValueError(f"unknown platform {platform!r}; valid: qemu, host")
    _run(cmd, cwd=b)
    return exe


@dataclass
class SuiteResult:
    name: str
    outputs: np.ndarray       # (n_cases, n_out), as computed on target, converted to float64
    rcs: np.ndarray
    stack_bytes: int
    real_bytes: int           # sizeof(real) on target, as the firmware reports it
    insns: np.ndarray | None = None  # instructions of each call (run_harness(count=True)), else None


@dataclass
class HarnessResult:
    """What a harness run reported: exit code, failed comparisons and errors (-1 when it printed no
    summary line), the SuiteResult of each suite (outputs and status per case) and its stdout and stderr."""
    exit_code: int
    failures: int
    errors: int
    suites: dict = field(default_factory=dict)
    stdout: str = ""
    stderr: str = ""


def run_harness(exe, *, platform: str = "qemu", timeout: float = 60, extra_qemu=(),
                count: bool = False) -> HarnessResult:
    """Run a harness built by build_harness and parse its output. count=True (qemu only) also
    counts the guest instructions of every call with quadopt's plugin (SuiteResult.insns)."""
    exe = Path(exe)
    counts_file = exe.with_name(exe.stem + ".insns")
    if count:
        if platform != "qemu":
            raise ValueError("instruction counts need platform='qemu'")
        addr = _probe_addresses(exe)
        if "," in str(counts_file):
            raise ValueError(f"QEMU plugin arguments cannot hold a comma: {counts_file}")
        extra_qemu = [*extra_qemu, "-plugin", f"{plugin_library()},start={addr['qh_probe_start']:#x},"
                      f"stop={addr['qh_probe_stop']:#x},out={counts_file}", "-d", "plugin"]
        counts_file.unlink(missing_ok=True)
    cmd = [*QEMU_CMD, *extra_qemu, "-kernel", exe] if platform == "qemu" else [exe]
    p = _run(cmd, timeout=timeout, check=False)
    res = HarnessResult(exit_code=p.returncode, failures=-1, errors=-1, stdout=p.stdout, stderr=p.stderr)
    cur = None
    for line in p.stdout.splitlines():
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "S":
            cur = {"name": tok[1], "n_out": int(tok[3]), "dtype": {4: "<f4", 8: "<f8"}[int(tok[4])],
                   "real_bytes": int(tok[4]), "rows": [], "rcs": []}
        elif tok[0] == "C" and cur is not None:
            cur["rcs"].append(int(tok[2]))
            cur["rows"].append([np.frombuffer(bytes.fromhex(t), cur["dtype"])[0] for t in tok[3:]])
        elif tok[0] == "K" and cur is not None:
            res.suites[cur["name"]] = SuiteResult(cur["name"], np.array(cur["rows"], dtype=float).reshape(-1, cur["n_out"]),
                                                  np.array(cur["rcs"]), int(tok[2]), cur["real_bytes"])
            cur = None
        elif tok[0] == "R":
            res.failures, res.errors = int(tok[1]), int(tok[2])
    if count:
        if not counts_file.is_file():
            raise RuntimeError(f"the QEMU plugin wrote no counts ({counts_file}):\n{p.stderr[-800:]}")
        insns = np.array([int(v) for v in counts_file.read_text().split()], dtype=np.int64)
        off = 0
        for s in res.suites.values():  # one window per call, suites and cases in order
            n = s.outputs.shape[0]
            s.insns = insns[off:off + n]
            off += n
        if off != len(insns):
            raise RuntimeError(f"{len(insns)} instruction windows for {off} calls")
    return res


# ----------------------------------------------------------------------------------------------
# guards and sizes


def _export_objects(package: EmbeddedPackage, build_dir, flags=None) -> list:
    b = Path(build_dir)
    b.mkdir(parents=True, exist_ok=True)
    flags = flags or package.cflags("stm32f4")
    objs = []
    for src in package.sources:
        o = b / (Path(src).stem + ".o")
        _run([ARM_GCC, *flags, "-fstack-usage", "-c", "-o", o, src], cwd=b)
        objs.append(o)
    return objs


def forbidden_symbols(package: EmbeddedPackage, build_dir) -> dict:
    """Cross-compile only the export into one relocatable object (ld -r) and list, from `nm`, the
    undefined symbols and those that must not appear (malloc/free/printf/soft-double __aeabi_d*);
    also the bytes of .data/.bss it holds (global mutable state; should be 0)."""
    b = Path(build_dir)
    objs = _export_objects(package, b)
    whole = b / f"{package.package_name}_export.o"
    _run([ARM_GCC, *CORTEX_M4F_FLAGS, "-nostdlib", "-r", "-o", whole, *objs], cwd=b)
    undefined = sorted(set(_run([ARM_NM, "-u", whole]).stdout.split()) - {"U"})
    defined = [ln.split()[-1] for ln in _run([ARM_NM, "--defined-only", whole]).stdout.splitlines() if ln.strip()]
    bad = sorted({s for s in undefined + defined if FORBIDDEN.match(s)})
    return {"object": whole, "undefined": undefined, "forbidden": bad, "writable_bytes": _writable_bytes(whole)}


def elf_forbidden_symbols(elf) -> list:
    """Forbidden symbols anywhere in a linked ELF (e.g. soft-double helpers pulled in via libm)."""
    names = [ln.split()[-1] for ln in _run([ARM_NM, elf]).stdout.splitlines() if ln.strip()]
    return sorted({s for s in names if FORBIDDEN.match(s)})


def export_sizes(package: EmbeddedPackage, build_dir, roots=()) -> dict:
    """Flash and static RAM of the export alone, linked (with --gc-sections) against newlib's libm,
    keeping every wrapper and the C names in `roots` (e.g. hand-written glue) as roots.
    Caller-supplied work structs are not included (see work_bytes)."""
    b = Path(build_dir)
    objs = _export_objects(package, b)
    elf = b / f"{package.package_name}_alone.elf"
    keep = [f"-Wl,-u,{name}" for name in [s.c_name for s in package.symbols] + list(roots)]
    _run([ARM_GCC, *CORTEX_M4F_FLAGS, "-nostartfiles", f"-T{firmware_dir() / 'stm32f405.ld'}",
          "-Wl,--gc-sections", f"-Wl,--entry={package.symbols[0].c_name}", *keep, "-o", elf, *objs,
          "-lm", "-lgcc"], cwd=b)
    text = data = bss = 0
    for line in _run([ARM_SIZE, "-A", elf]).stdout.splitlines()[2:]:
        parts = line.split()
        if len(parts) != 3 or not parts[1].isdigit() or parts[0] == ".isr_vector":  # our 1-word SP slot
            continue
        name, size, addr = parts[0], int(parts[1]), int(parts[2])
        if name.startswith(".bss"):
            bss += size
        elif name.startswith(".data"):
            data += size
        elif 0x08000000 <= addr < 0x08100000:
            text += size
    return {"text": text, "data": data, "bss": bss, "flash": text + data, "ram": data + bss, "elf": elf}


def _writable_bytes(obj) -> int:
    """Bytes of .data*/.bss* sections in an object: global mutable state."""
    total = 0
    for line in _run([ARM_SIZE, "-A", obj]).stdout.splitlines()[2:]:
        parts = line.split()
        if len(parts) == 3 and parts[1].isdigit() and parts[0].startswith((".data", ".bss", "COMMON")):
            total += int(parts[1])
    return total


def stack_usage(package: EmbeddedPackage, build_dir) -> dict:
    """Static stack per exported function from -fstack-usage: wrapper + CasADi entry + the generated
    static functions of the package (an upper bound of the call chain; libm callees not included)."""
    b = Path(build_dir)
    _export_objects(package, b)
    frames = {}
    for su in b.glob("*.su"):
        for line in su.read_text().splitlines():
            parts = line.split("\t")
            if len(parts) >= 2:
                frames[parts[0].split(":")[-1]] = int(parts[1])
    result = {}
    for s in package.symbols:
        chain = frames.get(s.c_name, 0) + frames.get(s.core_name, 0)
        internal = sum(v for k, v in frames.items() if re.fullmatch(r"casadi_f\d+", k))
        result[s.c_name] = {"wrapper": frames.get(s.c_name), "entry": frames.get(s.core_name),
                            "generated_static": internal, "bound": chain + internal}
    return result


# ----------------------------------------------------------------------------------------------
# instruction counts: quadopt's own QEMU plugin (package data), built on first use


def plugin_source() -> Path:
    """The C source of quadopt's QEMU instruction-count plugin (package data)."""
    return _PACKAGE_PLUGIN / "insn_windows.c"


def plugin_library() -> Path:
    """The plugin as a host shared library, compiled with the host compiler on first use and kept
    in the compile cache (quadopt.codegen.cache). Raises CompilerError without a host compiler."""
    return build_library(plugin_source().read_text(), ["-O2"], label="QEMU instruction-count plugin")


def _probe_addresses(elf) -> dict:
    addr = {}
    for line in _run([ARM_NM, elf]).stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] in ("qh_probe_start", "qh_probe_stop"):
            addr[parts[2]] = int(parts[0], 16)
    return addr


def count_instructions(package: EmbeddedPackage, c_name: str, inputs, build_dir, *,
                       timeout: float = 60) -> int | None:
    """Exact guest instructions of ONE call of c_name on the emulated M4F (between the noinline
    probe markers around the call in the harness), or None if QEMU, the cross compiler or a host
    compiler is missing. `inputs`: one (1, size) array per function input. Instructions, not cycles."""
    counts = count_instructions_many(package, c_name, [np.atleast_2d(np.asarray(a))[:1] for a in inputs],
                                     build_dir, timeout=timeout)
    return None if counts is None else int(counts[0])


def count_instructions_many(package: EmbeddedPackage, c_name: str, inputs, build_dir, *,
                            timeout: float = 120) -> np.ndarray | None:
    """Instructions of one call of c_name per case (one emulator run for all cases); inputs: one
    (n_cases, size) array per function input. None where a tool is missing."""
    tc = toolchain()
    if not tc[ARM_GCC] or not tc[QEMU] or not tc[ARM_NM]:
        return None
    try:
        plugin_library()
    except CompilerError:
        return None
    sym = package.symbol(c_name)
    dtype = np.float32 if package.precision == "float" else np.float64
    suite = make_cases(sym, inputs, dtype)
    elf = build_harness(package, [suite], build_dir, platform="qemu", rtol=1e30, atol=1e30)
    res = run_harness(elf, platform="qemu", timeout=timeout, count=True)
    return res.suites[sym.c_name].insns
