"""Generic embedded C export: casadi.Function -> self-contained C99 package (no malloc, no printf).

`export_package(functions, out_dir, precision=..., target=..., package_name=...)` writes::

    out_dir/
      README.md, Makefile
      include/<pkg>.h            umbrella header (precision, all function headers)
      include/<pkg>_<fn>.h       one per function: clean signature, sizes, element docs, work struct
      src/<pkg>_casadi.c/.h      CasADi-generated code (post-processed, see below)
      src/<pkg>_math.h           maps sin/cos/... to sinf/cosf/... for float
      src/<pkg>_<fn>.c           thin wrappers
      example/main.c

Post-processing of the CasADi output is limited to five textual, verifiable steps:
``#include <math.h>`` -> ``#include "<pkg>_math.h"`` plus the entry points' own header; (float only)
an ``f`` suffix on every floating literal outside strings/comments; ``(void)param;`` for parameters
a function body never names; ``static`` on CasADi's internal helpers; no NULL checks of arguments and
results (the wrappers pass every one; `_drop_null_checks`).
Each wrapper checks its inputs and outputs (`Guard`) and returns a status (`STATUS`); for float,
sin/cos/tan/fmin/fmax/floor are the package's own bounded-cost versions (`BOUNDED_FUNCTIONS`).
Compile flags are in `compile_flags`; the package must build under ``-Wall -Wextra -Wpedantic
-Wdouble-promotion -Wmissing-prototypes -Wconversion -Wshadow -Werror`` (no ``-Wno-*``).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

__all__ = [
    "ArgDoc", "ExportedFunction", "ExportedSymbol", "EmbeddedPackage", "export_package",
    "compile_flags", "WARNING_FLAGS", "CORTEX_M4F_FLAGS", "MATH_FUNCTIONS", "Guard", "STATUS",
    "BOUNDED_FUNCTIONS", "TRIG_ACCURATE_RAD",
]

PRECISIONS = {"float": "float", "double": "double"}
TARGETS = ("stm32f4", "host")

WARNING_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wdouble-promotion", "-Wmissing-prototypes",
                 "-Wconversion", "-Wshadow", "-Werror")
CORTEX_M4F_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")

# C99 <math.h> double functions CasADi may emit, mapped to their float versions for precision="float".
MATH_FUNCTIONS = (
    "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh",
    "atanh", "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "pow", "sqrt", "cbrt", "hypot",
    "fabs", "floor", "ceil", "round", "trunc", "fmod", "remainder", "fmin", "fmax", "copysign",
    "erf", "erfc", "tgamma", "lgamma",
)

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline "
    "int long register restrict return short signed sizeof static struct switch typedef union unsigned "
    "void volatile while _Bool _Complex _Imaginary work".split()
)


@dataclass(frozen=True)
class ArgDoc:
    """One input or output: C parameter name, number of elements, and (name, unit, meaning) per element."""

    name: str
    size: int
    elements: list = field(default_factory=list)
    struct: str = ""      # input only: passed as `const <struct> *name`, one member per element
    default: tuple = ()   # with struct: values of the exported `const <struct> <struct>_default`


# The status every wrapper returns: name -> (value, meaning). Negative: the outputs hold the
# function's safe output (Guard). Positive: the outputs are valid, with a warning.
STATUS = {
    "OK": (0, "outputs valid"),
    "SATURATED": (1, "mixer: at least one rotor is at a thrust limit; outputs valid, the wrench is not met exactly"),
    "SINGULAR": (2, "Euler 123: abs(cos(theta)) below the margin at the input or output state; outputs computed, "
                    "but the attitude kinematics are near their singularity (angles wind up)"),
    "ERR_WORK": (-1, "work is NULL; nothing written"),
    "ERR_NONFINITE": (-2, "an input element is NaN or +-inf; the safe output was written"),
    "ERR_STEP": (-3, "the step h is outside (0, h_max]; the safe output was written"),
    "ERR_OVERFLOW": (-4, "finite inputs gave a non-finite output (values beyond the real type's range); "
                         "the safe output was written"),
}

# float precision: these run in the package's own bounded-cost code instead of newlib's libm
# (whose sinf/cosf take longer the larger the argument): sin, cos, tan by Cody-Waite reduction to
# [-pi/4, pi/4] and fixed-degree polynomials; fmin/fmax as a compare (inputs are checked finite).
BOUNDED_FUNCTIONS = ("sin", "cos", "tan", "fmin", "fmax", "floor")
TRIG_ACCURATE_RAD = 8192.0  # |angle| up to this: the reduction is exact enough for float results


@dataclass(frozen=True)
class Guard:
    """The checks a wrapper makes around the generated call, and its safe output.

    safe: output name -> values written on an error status (default: zeros);
    hold: output name -> input name whose copy is written instead, when that input is finite;
    step: (input name, h_max): ERR_STEP unless 0 < h <= h_max;
    saturation: (output name, lo, hi): SATURATED when an element equals lo or hi;
    singular: ((argument name, element index), ...) of angles whose |cos| below singular_margin
    gives SINGULAR; doc: one sentence on the safe output, for the header and the README."""

    safe: dict = field(default_factory=dict)
    hold: dict = field(default_factory=dict)
    step: tuple | None = None
    saturation: tuple | None = None
    singular: tuple = ()
    singular_margin: float = 1e-3
    doc: str = ""


@dataclass(frozen=True)
class ExportedFunction:
    """A casadi Function to export with its C documentation: `doc` (the header comment), `inputs` and
    `outputs` (ArgDoc, each element with its name, unit and meaning) and the `guard` around the call."""
    function: ca.Function
    doc: str
    inputs: list
    outputs: list
    guard: Guard = field(default_factory=Guard)


@dataclass(frozen=True)
class ExportedSymbol:
    """What was generated for one function."""

    c_name: str           # wrapper, e.g. fpv250_rk4_step
    core_name: str        # CasADi entry point it calls, e.g. fpv250_rk4_step_casadi
    function: ca.Function  # the dense, renamed function that was generated (evaluate it for reference)
    inputs: tuple
    outputs: tuple
    sz_arg: int
    sz_res: int
    sz_iw: int
    sz_w: int
    header: Path
    source: Path
    guard: Guard = field(default_factory=Guard)

    @property
    def macro(self) -> str:
        """The upper-case C name, the prefix of its `_SZ_*` work-size macros."""
        return self.c_name.upper()

    def work_bytes(self, pointer_bytes: int = 4, real_bytes: int = 4) -> int:
        """sizeof(<c_name>_work_t) on a target with these sizes (int is 4 bytes; no padding for 4/4)."""
        n = lambda k: max(1, k)  # noqa: E731 - arrays are never zero-length (C99)
        raw = (n(self.sz_arg) + n(self.sz_res)) * pointer_bytes + n(self.sz_iw) * 4 + n(self.sz_w) * real_bytes
        align = max(pointer_bytes, real_bytes)
        return -(-raw // align) * align


@dataclass(frozen=True)
class EmbeddedPackage:
    """A written package: its folder, name, precision ("float" or "double"), target, the ExportedSymbol
    of each function, every .c source and the include folders."""
    out_dir: Path
    package_name: str
    precision: str
    target: str
    symbols: tuple
    sources: tuple        # all .c files of the export (generated code + wrappers)
    include_dirs: tuple

    @property
    def real_type(self) -> str:
        """The C type of every real: "float" or "double"."""
        return PRECISIONS[self.precision]

    def symbol(self, c_name: str) -> ExportedSymbol:
        """The ExportedSymbol whose C name or function name is `c_name` (KeyError listing them otherwise)."""
        for s in self.symbols:
            if s.c_name == c_name or s.function.name() == c_name:
                return s
        raise KeyError(f"no exported function {c_name!r}; have {[s.c_name for s in self.symbols]}")

    def cflags(self, target: str | None = None) -> list:
        """`compile_flags` of the package for `target` (default its own), plus its include folders."""
        return compile_flags(self.precision, target or self.target) + [f"-I{d}" for d in self.include_dirs]


def compile_flags(precision: str, target: str, *, optimise: str = "-O2") -> list:
    """Flags the package is meant to be compiled with (the Makefile and the tests use these)."""
    _check_choice("precision", precision, PRECISIONS)
    _check_choice("target", target, TARGETS)
    flags = list(WARNING_FLAGS) + [optimise, "-fno-math-errno"]
    if precision == "float":
        flags.append("-fsingle-precision-constant")
    if target == "stm32f4":
        flags += list(CORTEX_M4F_FLAGS) + ["-ffunction-sections", "-fdata-sections"]
    return flags


def _check_choice(what, value, valid):
    if value not in valid:
        raise ValueError(f"unknown {what} {value!r}; valid: {', '.join(valid)}")


def _check_ident(what, name):
    if not isinstance(name, str) or not _IDENT.match(name) or name in _C_KEYWORDS:
        raise ValueError(f"{what} {name!r} is not a usable C identifier")


# ----------------------------------------------------------------------------------------------
# preparation of the casadi functions


def _dense_renamed(f: ca.Function, name: str, in_names, out_names) -> ca.Function:
    """Same function under `name`, with dense inputs and outputs (so the C arrays are plain vectors)."""
    sym = ca.SX.sym if f.is_a("SXFunction") else ca.MX.sym
    xs = [sym(n, f.size1_in(i), f.size2_in(i)) for i, n in enumerate(in_names)]
    ys = f.call(xs)
    return ca.Function(name, xs, [ca.densify(y) for y in ys], list(in_names), list(out_names))


def _validate(ef: ExportedFunction):
    f = ef.function
    if not isinstance(f, ca.Function):
        raise TypeError(f"ExportedFunction.function must be a casadi.Function, got {type(f).__name__}")
    _check_ident("function name", f.name())
    for kind, docs, n, numel in (("input", ef.inputs, f.n_in(), f.numel_in),
                                 ("output", ef.outputs, f.n_out(), f.numel_out)):
        if len(docs) != n:
            raise ValueError(f"{f.name()}: {len(docs)} {kind} docs for {n} {kind}s")
        seen = set()
        for i, d in enumerate(docs):
            _check_ident(f"{f.name()} {kind} name", d.name)
            if d.name in seen:
                raise ValueError(f"{f.name()}: duplicate {kind} name {d.name!r}")
            seen.add(d.name)
            if d.size != numel(i):
                raise ValueError(f"{f.name()} {kind} {d.name!r}: size {d.size} but the function has {numel(i)}")
            if len(d.elements) != d.size:
                raise ValueError(f"{f.name()} {kind} {d.name!r}: {len(d.elements)} element docs for size {d.size}")
            for e in d.elements:
                if len(e) != 3:
                    raise ValueError(f"{f.name()} {kind} {d.name!r}: element doc {e!r} is not (name, unit, meaning)")
    names = [d.name for d in ef.inputs] + [d.name for d in ef.outputs]
    if len(set(names)) != len(names):
        raise ValueError(f"{f.name()}: input and output names must differ: {names}")
    g, ins, outs = ef.guard, {d.name: d for d in ef.inputs}, {d.name: d for d in ef.outputs}
    for o, vals in g.safe.items():
        if o not in outs or len(vals) != outs[o].size:
            raise ValueError(f"{f.name()}: safe output {o!r} must name an output and give {outs.get(o)} values")
    for o, i in g.hold.items():
        if o not in outs or i not in ins or outs[o].size != ins[i].size:
            raise ValueError(f"{f.name()}: hold {o!r} <- {i!r} needs an output and an input of one size")
    if g.step is not None and (g.step[0] not in ins or ins[g.step[0]].size != 1 or not g.step[1] > 0):
        raise ValueError(f"{f.name()}: step guard {g.step!r} must name a scalar input and a positive h_max")
    if g.saturation is not None and g.saturation[0] not in outs:
        raise ValueError(f"{f.name()}: saturation guard names no output: {g.saturation!r}")
    for name, idx in g.singular:
        if name not in names or not 0 <= idx < {**ins, **outs}[name].size:
            raise ValueError(f"{f.name()}: singular guard {(name, idx)!r} names no element")


# ----------------------------------------------------------------------------------------------
# post-processing of the generated code

_STRING_OR_COMMENT = re.compile(r'"(?:\\.|[^"\\\n])*"|/\*.*?\*/|//[^\n]*|^[ \t]*#[^\n]*', re.S | re.M)
_FLOAT_LITERAL = re.compile(
    r"(?<![\w.])((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])"
)
_FUNC_DEF = re.compile(
    r"^(?!typedef)[A-Za-z_][\w \t\*]*?\b([A-Za-z_]\w*)[ \t]*\(([^()]*)\)[ \t]*\{", re.M
)


_NULL_ARG = re.compile(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0")
_NULL_RES = re.compile(r"if \(res\[(\d+)\]!=0\) res\[\1\]")
_CALL = re.compile(r"\bcasadi_f\d+\(")


def _drop_null_checks(code: str) -> str:
    """`arg[i]? arg[i][j] : 0` -> `arg[i][j]` and `if (res[i]!=0) res[i]` -> `res[i]`: CasADi lets a
    caller pass NULL for an unused argument or result, but the only callers are the wrappers, which pass
    every one (about 3 instructions saved per element on the M4). Done only when no generated function
    calls another (each casadi_fN is called once, by its entry point), else the code is left as it is."""
    calls = len(_CALL.findall(code))
    defs = len(re.findall(r"static int casadi_f\d+\(|^int casadi_f\d+\(", code, flags=re.M))
    entry_returns = len(re.findall(r"return casadi_f\d+\(arg, res, iw, w, mem\);", code))
    if calls != defs + entry_returns or defs != entry_returns:
        return code
    return _NULL_RES.sub(r"res[\1]", _NULL_ARG.sub(r"arg[\1][\2]", code))


def _suffix_float_literals(code: str) -> str:
    """Append `f` to every floating literal in code (not in strings, comments, preprocessor lines)."""
    out, pos = [], 0
    for m in _STRING_OR_COMMENT.finditer(code):
        out.append(_FLOAT_LITERAL.sub(r"\1f", code[pos:m.start()]))
        out.append(m.group(0))
        pos = m.end()
    out.append(_FLOAT_LITERAL.sub(r"\1f", code[pos:]))
    return "".join(out)


def _static_helpers(code: str) -> str:
    """`static` on the definitions of CasADi's internal helpers (the names it #defines through
    CASADI_PREFIX, e.g. casadi_sq, casadi_fmin) that it leaves external: they are used only in
    this file, and -Wmissing-prototypes wants every external function declared in a header."""
    names = set(re.findall(r"^#define (casadi_\w+) CASADI_PREFIX\(\w+\)", code, re.M))
    def fix(m):
        return m.group(0) if m.group(1).startswith("static") else "static " + m.group(0)
    pat = re.compile(r"^([A-Za-z_][\w \t\*]*?)\b(" + "|".join(map(re.escape, sorted(names))) + r")\(", re.M)
    return pat.sub(lambda m: fix(m) if m.group(2) in names else m.group(0), code) if names else code


def _matching_brace(code: str, open_idx: int) -> int:
    depth = 0
    for j in range(open_idx, len(code)):
        if code[j] == "{":
            depth += 1
        elif code[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    raise ValueError("unbalanced braces in generated code")


def _void_unused_parameters(code: str) -> str:
    """Insert `(void)p;` at the top of each function body that never uses parameter p."""
    inserts = []
    for m in _FUNC_DEF.finditer(code):
        params = [p.strip() for p in m.group(2).split(",")]
        if params in ([""], ["void"]):
            continue
        body_start = m.end() - 1
        body = code[body_start + 1:_matching_brace(code, body_start)]
        unused = []
        for p in params:
            pm = re.search(r"([A-Za-z_]\w*)\s*(?:\[[^\]]*\])*$", p)
            if pm and not re.search(rf"\b{pm.group(1)}\b", body):
                unused.append(pm.group(1))
        if unused:
            inserts.append((m.end(), "\n  " + " ".join(f"(void){u};" for u in unused)))
    for idx, text in reversed(inserts):
        code = code[:idx] + text + code[idx:]
    return code


def _work_sizes(code: str, f: ca.Function) -> dict:
    """sz_arg/res/iw/w as the generated `<name>_work` reports them (CasADi may keep w on the stack)."""
    m = re.search(rf"int {re.escape(f.name())}_work\([^)]*\)\s*\{{(.*?)\n\}}", code, re.S)
    got = dict(re.findall(r"\*sz_(arg|res|iw|w)\s*=\s*(\d+)", m.group(1))) if m else {}
    fallback = {"arg": f.sz_arg(), "res": f.sz_res(), "iw": f.sz_iw(), "w": f.sz_w()}
    return {k: int(got.get(k, v)) for k, v in fallback.items()}


# ----------------------------------------------------------------------------------------------
# text of the package


def _math_header(pkg: str, precision: str) -> str:
    guard = f"{pkg.upper()}_MATH_H"
    lines = [f"/* {pkg}_math.h: math functions for the generated code ({precision} precision). */",
             f"#ifndef {guard}", f"#define {guard}", "#include <math.h>"]
    if precision == "float":
        octants = TRIG_ACCURATE_RAD * 4 / math.pi  # the clamp is on x * 4/pi
        lines += _BOUNDED_MATH.replace("PKG", pkg).replace("ACCURATE", f"{octants:.1f}f").splitlines()
        lines.append("/* CasADi emits the double functions; map them to the float ones so that no")
        lines.append("   soft-double code (__aeabi_d*) is linked on a single-precision FPU. */")
        for fn in MATH_FUNCTIONS:
            lines.append(f"#undef {fn}")
            target = f"{pkg}_{fn}f" if fn in BOUNDED_FUNCTIONS else f"{fn}f"
            lines.append(f"#define {fn}(...) {target}(__VA_ARGS__)")
    lines += [f"#endif /* {guard} */", ""]
    return "\n".join(lines)


# Single-precision sin/cos/tan with a bounded cost: Cody-Waite reduction by pi/4 (pi/4 split in
# three parts, Cephes' sinf constants, accurate for |x| <= 8192 rad) to r in [-pi/4, pi/4], then the minimax
# polynomials of sin and cos on that interval (the Cephes single-precision coefficients). No loop
# and no call: the only data-dependent paths are the octant selection and the clamps, so every
# finite argument costs the same few instructions (newlib's sinf/cosf take a slow path for large
# arguments). Beyond |x| = TRIG_ACCURATE_RAD the result is finite but meaningless.
_BOUNDED_MATH = r"""
/* Bounded-cost trigonometry (see the README: worst-case instruction counts). */
static inline float PKG_trig_reduce(float ax, unsigned *octant) {
  float t = ax * 1.27323954473516f; /* 4/pi */
  float y, r;
  unsigned k;
  if (!(t < ACCURATE)) t = ACCURATE; /* large |x|: finite garbage instead of an unbounded loop */
  k = (unsigned)t;
  k = (k + 1u) & ~1u; /* even octant: r in [-pi/4, pi/4] */
  y = (float)k;
  r = ((ax - y * 0.78515625f) - y * 2.4187564849853515625e-4f) - y * 3.77489497744594108e-8f;
  if (r > 0.7853982f) r = 0.7853982f;
  if (r < -0.7853982f) r = -0.7853982f;
  *octant = k & 7u;
  return r;
}
static inline float PKG_sin_poly(float r) {
  float z = r * r;
  return ((-1.9515295891e-4f * z + 8.3321608736e-3f) * z - 1.6666654611e-1f) * z * r + r;
}
static inline float PKG_cos_poly(float r) {
  float z = r * r;
  return ((2.443315711809948e-5f * z - 1.388731625493765e-3f) * z + 4.166664568298827e-2f) * z * z
         - 0.5f * z + 1.0f;
}
static inline void PKG_sincosf(float x, float *s, float *c) {
  unsigned j;
  float r = PKG_trig_reduce(fabsf(x), &j);
  float ps = PKG_sin_poly(r), pc = PKG_cos_poly(r);
  float sv = (j == 2u || j == 6u) ? pc : ps, cv = (j == 2u || j == 6u) ? ps : pc;
  if (j >= 4u) sv = -sv;
  if (j == 2u || j == 4u) cv = -cv;
  *s = x < 0.0f ? -sv : sv;
  *c = cv;
}
static inline float PKG_sinf(float x) { float s, c; PKG_sincosf(x, &s, &c); return s; }
static inline float PKG_cosf(float x) { float s, c; PKG_sincosf(x, &s, &c); return c; }
static inline float PKG_tanf(float x) { float s, c; PKG_sincosf(x, &s, &c); return s / c; }
/* inputs are checked finite before any generated code runs, so a compare is fmin/fmax */
static inline float PKG_fminf(float a, float b) { return a < b ? a : b; }
static inline float PKG_fmaxf(float a, float b) { return a > b ? a : b; }
/* floor without a libm call (the angle wrap of the LQR error): beyond 2^23 every float is an integer */
static inline float PKG_floorf(float x) {
  float t;
  if (!(fabsf(x) < 8388608.0f)) return x;
  t = (float)(long)x; /* exact: truncation toward zero */
  return t > x ? t - 1.0f : t;
}
"""


def _comment_block(text: str, indent: str = " * ") -> list:
    return [indent + line if line else indent.rstrip() for line in text.strip().splitlines()]


def _param_decl(real: str, d: ArgDoc, is_input: bool) -> str:
    if is_input and d.struct:
        return f"const {d.struct} *{d.name}"
    if is_input:
        return f"{real} {d.name}" if d.size == 1 else f"const {real} {d.name}[{d.size}]"
    return f"{real} *{d.name}" if d.size == 1 else f"{real} {d.name}[{d.size}]"


def _signature(s: ExportedSymbol, real: str) -> str:
    params = [_param_decl(real, d, True) for d in s.inputs] + [_param_decl(real, d, False) for d in s.outputs]
    params.append(f"{s.c_name}_work_t *work")
    return f"int {s.c_name}({', '.join(params)})"


def _elem_macro(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", name).upper()


def _statuses(g: Guard) -> list:
    """The status names a function with guard g can return."""
    names = ["OK"]
    if g.saturation is not None:
        names.append("SATURATED")
    if g.singular:
        names.append("SINGULAR")
    names += ["ERR_WORK", "ERR_NONFINITE"] + (["ERR_STEP"] if g.step is not None else []) + ["ERR_OVERFLOW"]
    return names


def _safe_doc(s: ExportedSymbol) -> str:
    if s.guard.doc:
        return s.guard.doc
    parts = []
    for d in s.outputs:
        src = s.guard.hold.get(d.name)
        vals = ", ".join(f"{v:g}" for v in _safe_values(s, d))
        parts.append(f"{d.name} = a copy of {src} if {src} is finite, else ({vals})" if src
                     else f"{d.name} = ({vals})")
    return "; ".join(parts) + "."


def _function_header(pkg: str, s: ExportedSymbol, ef: ExportedFunction, real: str, precision: str) -> str:
    M = s.macro
    guard = f"{M}_H"
    L = [f"/* {s.c_name}.h -- generated by quadopt from CasADi function '{ef.function.name()}'.", " *"]
    L += _comment_block(ef.doc)
    L += [" *", f" * Precision: {precision} (all arrays are {real}). Matrices are flattened column-major.",
          " * Calling convention: scalars are passed by value (inputs) or through a pointer (outputs);",
          " * vectors are caller-owned arrays of the sizes below. Inputs and outputs must not overlap.",
          f" * Work memory is caller-supplied: one {s.c_name}_work_t per concurrent caller, e.g.",
          f" *   static {s.c_name}_work_t work;   (no malloc, no global state inside the library)",
          f" * The function is reentrant given distinct work structs.",
          f" * Returns a status ({pkg}_status.h): {pkg.upper()}_OK (0); a positive warning with valid outputs",
          " * (" + ", ".join(f"{pkg.upper()}_{n}" for n in _statuses(s.guard) if STATUS[n][0] > 0) + ");"
          " or a negative error (" + ", ".join(f"{pkg.upper()}_{n}" for n in _statuses(s.guard) if STATUS[n][0] < 0)
          + ") after writing the safe output:"]
    L += _comment_block(_safe_doc(s), " *   ")
    L += [" *", " * Inputs:"]
    for kind, docs in (("in", s.inputs), ("out", s.outputs)):
        if kind == "out":
            L.append(" * Outputs:")
        for d in docs:
            L.append(f" *   {d.name}[{d.size}]")
            for i, (en, unit, meaning) in enumerate(d.elements):
                L.append(f" *     [{i:2d}] {en:<10s} [{unit}]  {meaning}")
    L += [" */", f"#ifndef {guard}", f"#define {guard}", f'#include "{pkg}_status.h"']
    if any(d.struct for d in s.inputs):
        L.append(f'#include "{pkg}_params.h"')
    L += ["",
          "#ifdef __cplusplus", 'extern "C" {', "#endif", ""]
    for d in list(s.inputs) + list(s.outputs):
        L.append(f"#define {M}_{d.name.upper()}_SIZE {d.size}")
        for i, (en, _unit, _m) in enumerate(d.elements):
            L.append(f"#define {M}_{d.name.upper()}_{_elem_macro(en)}_IDX {i}")
    L += ["", "/* Work sizes reported by CasADi's work(): pointer slots, int and real scratch elements. */",
          f"#define {M}_SZ_ARG {s.sz_arg}", f"#define {M}_SZ_RES {s.sz_res}",
          f"#define {M}_SZ_IW {s.sz_iw}", f"#define {M}_SZ_W {s.sz_w}", "",
          f"/* Scratch memory for one call (array lengths are at least 1, as C99 requires). */",
          "typedef struct {",
          f"  const {real} *arg[{max(1, s.sz_arg)}];",
          f"  {real} *res[{max(1, s.sz_res)}];",
          f"  int iw[{max(1, s.sz_iw)}];",
          f"  {real} w[{max(1, s.sz_w)}];",
          f"}} {s.c_name}_work_t;", "",
          _signature(s, real) + ";", "", "#ifdef __cplusplus", "}", "#endif", f"#endif /* {guard} */", ""]
    return "\n".join(L)


def _params_header(pkg: str, structs: dict, real: str) -> str:
    P = pkg.upper()
    L = [f"/* {pkg}_params.h -- parameters read at run time (--parameters runtime). */",
         f"#ifndef {P}_PARAMS_H", f"#define {P}_PARAMS_H", ""]
    for name, d in structs.items():
        L.append("typedef struct {")
        L += [f"  {real} {en}; /* [{unit}] {meaning} */" for en, unit, meaning in d.elements]
        L += [f"}} {name};", "",
              f"/* the vehicle file's values (in flash); copy and change it for a re-tuned vehicle */",
              f"extern const {name} {name[:-2] if name.endswith('_t') else name}_default;", ""]
    L += ["#endif", ""]
    return "\n".join(L)


def _params_source(pkg: str, structs: dict, real: str) -> str:
    L = [f"/* {pkg}_params.c -- the vehicle file's parameter values. */", f'#include "{pkg}_params.h"', ""]
    for name, d in structs.items():
        vals = ", ".join(_real_literal(v, real) for v in d.default)
        L.append(f"const {name} {name[:-2] if name.endswith('_t') else name}_default = {{{vals}}};")
    return "\n".join(L + [""])


def _status_header(pkg: str, real: str) -> str:
    P = pkg.upper()
    L = [f"/* {pkg}_status.h -- the status every {pkg} function returns, and helpers of the wrappers.",
         " * Negative: an error; the outputs hold the function's documented safe output.",
         " * Positive: the outputs are valid, with a warning. */",
         f"#ifndef {P}_STATUS_H", f"#define {P}_STATUS_H", ""]
    for name, (value, meaning) in STATUS.items():
        v = f"({value})" if value < 0 else str(value)
        L.append(f"#define {P}_{name} {v} /* {meaning} */")
    L += ["", "#endif", ""]
    return "\n".join(L)


def _guard_source(pkg: str, real: str) -> str:
    """Static helpers of the wrappers (src/, not part of the API)."""
    return "\n".join([
        f"/* {pkg}_guard.h -- finiteness test used by the wrappers (no libm call: a compare). */",
        f"#ifndef {pkg.upper()}_GUARD_H", f"#define {pkg.upper()}_GUARD_H",
        f"static inline int {pkg}_all_finite(const {real} *v, int n) {{",
        "  int i;",
        f"  {real} acc = {_real_literal(0.0, real)};",
        "  /* v - v is 0 for a finite v and NaN for NaN or +-inf (IEEE 754; no -ffast-math), so acc is",
        "     0 exactly when every element is finite. No branch on the data: the cost is fixed. */",
        "  /* the sizes are constants at every call: unrolled, 2 instructions per element instead of 5 */",
        "#pragma GCC unroll 16",
        "  for (i = 0; i < n; i++) acc += v[i] - v[i];",
        f"  return acc == {_real_literal(0.0, real)};", "}", "#endif", ""])


def _real_literal(v: float, real: str) -> str:
    v = float(v)
    if v == 0.0:
        return "0.0f" if real == "float" else "0.0"
    return repr(v) + ("f" if real == "float" else "")


def _safe_values(s: ExportedSymbol, d: ArgDoc) -> list:
    vals = s.guard.safe.get(d.name)
    return [0.0] * d.size if vals is None else [float(v) for v in vals]


def _wrapper_source(pkg: str, s: ExportedSymbol, real: str) -> str:
    P, g = pkg.upper(), s.guard
    by_name = {d.name: d for d in s.inputs}
    ref = lambda d: f"&{d.name}" if d.size == 1 else d.name  # noqa: E731 - input as a pointer
    L = [f"/* {s.c_name}.c -- checked wrapper over the CasADi-generated {s.core_name}(). */",
         f'#include "{s.c_name}.h"', f'#include "{pkg}_casadi.h"', f'#include "{pkg}_math.h"',
         f'#include "{pkg}_guard.h"', ""]
    for d in s.outputs:
        L.append(f"static const {real} safe_{d.name}[{d.size}] = "
                 f"{{{', '.join(_real_literal(v, real) for v in _safe_values(s, d))}}};")
    # the safe output: a copy of the held input where that input is finite, else the constants
    params = [_param_decl(real, d, True) for d in s.inputs] + [_param_decl(real, d, False) for d in s.outputs]
    L += ["", f"static void write_safe({', '.join(params)}) {{", "  int i;"]
    used = set()
    for d in s.outputs:
        src = g.hold.get(d.name)
        if src is not None:
            used.add(src)
            L.append(f"  const int held_{d.name} = {pkg}_all_finite({ref(by_name[src])}, {d.size});")
    for d in s.outputs:
        src = g.hold.get(d.name)
        value = (f"held_{d.name} ? {ref(by_name[src])}[i] : safe_{d.name}[i]" if src is not None
                 else f"safe_{d.name}[i]")
        L.append(f"  for (i = 0; i < {d.size}; i++) {d.name}[i] = {value};")
    for d in s.inputs:
        if d.name not in used:
            L.append(f"  (void){d.name};")
    L += ["}", ""]
    args = ", ".join([d.name for d in s.inputs] + [d.name for d in s.outputs])
    L += [_signature(s, real) + " {", f"  int rc;"]
    structs = [d for d in s.inputs if d.struct]
    for d in structs:  # the struct's members as the array the generated code reads
        L.append(f"  {real} {d.name}_v[{d.size}];")
    L.append(f"  if (!work{''.join(f' || !{d.name}' for d in structs)}) return {P}_ERR_WORK;")
    for d in structs:
        L += [f"  {d.name}_v[{i}] = {d.name}->{e[0]};" for i, e in enumerate(d.elements)]
    ref = lambda d: f"{d.name}_v" if d.struct else (f"&{d.name}" if d.size == 1 else d.name)  # noqa: E731
    finite = " ||\n      ".join(f"!{pkg}_all_finite({ref(d)}, {d.size})" for d in s.inputs)
    L += [f"  if ({finite}) {{", f"    write_safe({args});", f"    return {P}_ERR_NONFINITE;", "  }"]
    if g.step is not None:
        h, h_max = g.step
        L += [f"  if (!({h} > {_real_literal(0.0, real)} && {h} <= {_real_literal(h_max, real)})) {{",
              f"    write_safe({args});", f"    return {P}_ERR_STEP;", "  }"]
    for i, d in enumerate(s.inputs):
        L.append(f"  work->arg[{i}] = {ref(d)};")
    for i, d in enumerate(s.outputs):
        L.append(f"  work->res[{i}] = {d.name};")
    L += [f"  rc = {s.core_name}(work->arg, work->res, work->iw, work->w, 0);"]
    outs_finite = " ||\n      ".join(f"!{pkg}_all_finite({d.name}, {d.size})" for d in s.outputs)
    L += [f"  if (rc != 0 ||\n      {outs_finite}) {{", f"    write_safe({args});", f"    return {P}_ERR_OVERFLOW;", "  }"]
    if g.singular:
        tests = " ||\n      ".join(f"fabs(cos({name}[{idx}])) < {_real_literal(g.singular_margin, real)}"
                                   for name, idx in g.singular)
        L += [f"  if ({tests}) return {P}_SINGULAR;"]
    if g.saturation is not None:
        out, lo, hi = g.saturation
        size = next(d.size for d in s.outputs if d.name == out)
        L += ["  {", "    int i, at_limit = 0;",
              f"    for (i = 0; i < {size}; i++) at_limit |= ({out}[i] <= {_real_literal(lo, real)} || "
              f"{out}[i] >= {_real_literal(hi, real)});",
              f"    if (at_limit) return {P}_SATURATED;", "  }"]
    L += [f"  return {P}_OK;", "}", ""]
    return "\n".join(L)


def _umbrella(pkg: str, symbols, precision: str, real: str, extra_headers=()) -> str:
    guard = f"{pkg.upper()}_H"
    L = [f"/* {pkg}.h -- all functions of the {pkg} export. */", f"#ifndef {guard}", f"#define {guard}",
         f"#define {pkg.upper()}_PRECISION_{precision.upper()} 1", f"typedef {real} {pkg}_real;",
         f'#include "{pkg}_status.h"']
    L += [f'#include "{s.c_name}.h"' for s in symbols]
    L += [f'#include "{h}"' for h in extra_headers]
    L += [f"#endif /* {guard} */", ""]
    return "\n".join(L)


def _example(pkg: str, symbols, real: str, target: str) -> str:
    L = ["/* Minimal example: call every exported function once on zero inputs. */", f'#include "{pkg}.h"']
    if target == "host":
        L.append("#include <stdio.h>")
    L.append("")
    for s in symbols:
        L.append(f"static {s.c_name}_work_t {s.c_name}_work; /* caller-supplied scratch memory */")
    L += ["", "int main(void) {", "  int status = 0; /* 1 if any call returned an error status (< 0) */"]
    for s in symbols:
        L.append("  {")
        for d in s.inputs:
            L.append(f"    {real} {d.name}{'' if d.size == 1 else f'[{d.size}]'} = {{0}};" if d.size > 1
                     else f"    {real} {d.name} = 0;")
        for d in s.outputs:
            L.append(f"    static {real} {d.name}[{d.size}];")
        args = [d.name for d in s.inputs] + [d.name for d in s.outputs] + [f"&{s.c_name}_work"]
        L.append(f"    if ({s.c_name}({', '.join(args)}) < 0) status = 1;")
        if target == "host":
            d = s.outputs[0]
            L.append(f'    printf("{s.c_name}: {d.name}[0] = %g\\n", (double){d.name}[0]);')
        L.append("  }")
    L += ["  return status;", "}", ""]
    return "\n".join(L)


def _makefile(pkg: str, symbols, precision: str, target: str, params: bool = False, extra_src=()) -> str:
    cc, ar = ("gcc", "ar") if target == "host" else ("arm-none-eabi-gcc", "arm-none-eabi-ar")
    flags = " ".join(compile_flags(precision, target))
    srcs = " ".join([f"src/{pkg}_casadi.c"] + [f"src/{s.c_name}.c" for s in symbols]
                    + ([f"src/{pkg}_params.c"] if params else []) + list(extra_src))
    example_rule = ("example/main: example/main.c lib$(PKG).a\n\t$(CC) $(CFLAGS) -o $@ $< -L. -l$(PKG) -lm\n"
                    if target == "host" else
                    "example/main: example/main.c lib$(PKG).a\n"
                    "\t$(CC) $(CFLAGS) --specs=nosys.specs -o $@ $< -L. -l$(PKG) -lm\n")
    return (f"# Builds lib{pkg}.a ({precision} precision, target {target}).\n"
            f"PKG = {pkg}\nCC = {cc}\nAR = {ar}\nCFLAGS = {flags} -Iinclude -Isrc\n"
            f"SRCS = {srcs}\nOBJS = $(SRCS:.c=.o)\n\n"
            ".PHONY: all clean example\nall: lib$(PKG).a\nexample: example/main\n\n"
            "lib$(PKG).a: $(OBJS)\n\t$(AR) rcs $@ $^\n\n%.o: %.c\n\t$(CC) $(CFLAGS) -c -o $@ $<\n\n"
            + example_rule +
            "\nclean:\n\trm -f $(OBJS) lib$(PKG).a example/main src/*.su\n")


_FLAGS_DOC = [
    "The flags, and why each is needed:", "",
    "- `-std=c99 -Wall -Wextra -Wpedantic -Werror`: portable C99, every warning an error (the package has none).",
    "- `-Wdouble-promotion`: no float silently promoted to double (double is software-emulated on the "
    "M4F's single-precision FPU: slow, and it links the soft-double library).",
    "- `-Wconversion`: no implicit conversion that may change a value (double to float, float to int).",
    "- `-Wmissing-prototypes`: every external function is declared in a header, so a caller and the "
    "definition cannot disagree on a signature.",
    "- `-Wshadow`: no local name hides another.",
    "- `-fno-math-errno`: `sqrtf` becomes the one `vsqrt.f32` instruction, and no libm function writes "
    "`errno`; with errno, newlib links its reentrancy struct: measured on the FPV250 export with Debian's "
    "newlib, 0 B of RAM with the flag and 1,080 B of `.data` without it.",
    "- `-fsingle-precision-constant` (float): unsuffixed literals are float.",
    "- `-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard` (stm32f4): the M4F and its FPU, floats "
    "passed in FPU registers; `-ffunction-sections -fdata-sections`: link with `-Wl,--gc-sections` to keep "
    "only the functions you call.", ""]


def _readme(pkg: str, symbols, precision: str, target: str, real: str, extra: str) -> str:
    flags = " ".join(compile_flags(precision, target))
    L = [f"# {pkg}: generated C export", "",
         f"Generated by quadopt with CasADi {ca.__version__}. C99, {precision} precision (`{real}`), "
         f"target `{target}`. No dynamic memory, no I/O, no global mutable state: every function takes a "
         "caller-supplied work struct (declare it `static`).", "",
         "## Build", "", "```sh", "make            # -> lib" + pkg + ".a", "make example    # example/main", "```", "",
         "or by hand:", "", "```sh",
         f"{'gcc' if target == 'host' else 'arm-none-eabi-gcc'} {flags} -Iinclude -Isrc -c src/*.c", "```", ""]
    L += _FLAGS_DOC
    if precision == "float":
        L += ["`src/" + pkg + "_math.h` maps `sqrt`, ... to `sqrtf`, ..., and `sin`, `cos`, `tan`, `fmin`, `fmax` to "
              f"the package's own bounded-cost versions (`{pkg}_sinf`, ...: Cody-Waite reduction to [-pi/4, pi/4] "
              f"and fixed polynomials, no loop; accurate for |angle| <= {TRIG_ACCURATE_RAD:g} rad, finite beyond). "
              "Every literal in the generated code carries an `f` suffix; `-fsingle-precision-constant` and "
              "`-Wdouble-promotion -Werror` guard against any double arithmetic slipping in. Link with `-lm`.", ""]
    L += ["## Status", "",
          f"Every function returns an `int` status (`include/{pkg}_status.h`). Negative: an error, and the outputs "
          "hold the function's safe output (below, and in each header). Positive: a warning, the outputs are valid.",
          "", "| status | value | meaning |", "|---|---|---|"]
    L += [f"| `{pkg.upper()}_{n}` | {v} | {m} |" for n, (v, m) in STATUS.items()]
    L += ["", "| function | statuses | safe output on an error |", "|---|---|---|"]
    L += [f"| `{s.c_name}` | {', '.join(_statuses(s.guard))} | {_safe_doc(s)} |" for s in symbols]
    L += ["", "## Functions", ""]
    for s in symbols:
        L += [f"### `{s.c_name}`", "", "```c", _signature(s, real) + ";", "```", "",
              f"Work struct `{s.c_name}_work_t`: sz_arg={s.sz_arg}, sz_res={s.sz_res}, sz_iw={s.sz_iw}, "
              f"sz_w={s.sz_w} (macros `{s.macro}_SZ_*`; "
              + (f"{s.work_bytes(8, 4 if precision == 'float' else 8)} bytes on a 64-bit host)."
                 if target == "host" else
                 f"{s.work_bytes(4, 4 if precision == 'float' else 8)} bytes on the 32-bit Cortex-M4)."), "",
              "| argument | size | elements |", "|---|---|---|"]
        for kind, docs in (("in", s.inputs), ("out", s.outputs)):
            for d in docs:
                el = "; ".join(f"{n} [{u}]" for n, u, _ in d.elements)
                L.append(f"| {d.name} ({kind}) | {d.size} | {el} |")
        L += ["", f"See `include/{s.c_name}.h` for the meaning of each element.", ""]
    L += ["## Example", "", "`example/main.c` is a complete program (`make example`). In short:", "", "```c",
          f'#include "{pkg}.h"',
          f"static {symbols[0].c_name}_work_t work;", "/* ... fill inputs ... */",
          f"int status = {symbols[0].c_name}(/* inputs, outputs, */ &work);", "```", ""]
    if extra:
        L += [extra.strip(), ""]
    return "\n".join(L)


# ----------------------------------------------------------------------------------------------


def export_package(functions, out_dir, *, precision: str = "float", target: str = "stm32f4",
                   package_name: str, readme_extra: str = "", example_source: str | None = None,
                   extra_files: dict | None = None, makefile_extra: str = "") -> EmbeddedPackage:
    """Write a self-contained C99 package for `functions` (a list of ExportedFunction) into out_dir.

    readme_extra: Markdown appended to the README; example_source: the text of example/main.c (default:
    call every function once on zero inputs). The example must build under the package's flags.
    extra_files: {relative path: text} written as they are (e.g. a firmware folder); of them, `src/*.c`
    are part of the library (Makefile, `sources`) and `include/*.h` are included by the umbrella header
    (hand-written glue around the generated functions); makefile_extra: rules appended to the Makefile."""
    _check_choice("precision", precision, PRECISIONS)
    _check_choice("target", target, TARGETS)
    _check_ident("package_name", package_name)
    if not functions:
        raise ValueError("export_package needs at least one ExportedFunction")
    for ef in functions:
        _validate(ef)
    names = [ef.function.name() for ef in functions]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate function names: {names}")
    pkg, real = package_name, PRECISIONS[precision]
    out = Path(out_dir)
    (out / "include").mkdir(parents=True, exist_ok=True)
    (out / "src").mkdir(exist_ok=True)
    (out / "example").mkdir(exist_ok=True)

    prepared = []
    cg = ca.CodeGenerator(f"{pkg}_casadi.c", {"casadi_real": real, "casadi_int": "int", "with_header": True,
                                              "with_mem": False, "main": False, "verbose": False})
    for ef in functions:
        c_name = f"{pkg}_{ef.function.name()}"
        g = _dense_renamed(ef.function, f"{c_name}_casadi", [d.name for d in ef.inputs],
                           [d.name for d in ef.outputs])
        cg.add(g)
        prepared.append((ef, c_name, g))
    cg.generate(str(out / "src") + "/")

    csrc = out / "src" / f"{pkg}_casadi.c"
    code = csrc.read_text()
    if "#include <math.h>" not in code:
        raise RuntimeError("unexpected CasADi output: no '#include <math.h>' to redirect")
    # the entry points' own header too, so that every external function has a prototype
    code = code.replace("#include <math.h>", f'#include "{pkg}_math.h"\n#include "{pkg}_casadi.h"', 1)
    if precision == "float":
        code = _suffix_float_literals(code)
    code = _void_unused_parameters(_static_helpers(_drop_null_checks(code)))
    csrc.write_text(code)
    (out / "src" / f"{pkg}_math.h").write_text(_math_header(pkg, precision))
    (out / "src" / f"{pkg}_guard.h").write_text(_guard_source(pkg, real))
    (out / "include" / f"{pkg}_status.h").write_text(_status_header(pkg, real))

    symbols = []
    for ef, c_name, g in prepared:
        ws = _work_sizes(code, g)
        s = ExportedSymbol(c_name=c_name, core_name=g.name(), function=g, inputs=tuple(ef.inputs),
                           outputs=tuple(ef.outputs), sz_arg=ws["arg"], sz_res=ws["res"], sz_iw=ws["iw"],
                           sz_w=ws["w"], header=out / "include" / f"{c_name}.h", source=out / "src" / f"{c_name}.c",
                           guard=ef.guard)
        s.header.write_text(_function_header(pkg, s, ef, real, precision))
        s.source.write_text(_wrapper_source(pkg, s, real))
        symbols.append(s)

    extra_src = tuple(rel for rel in extra_files or {} if rel.startswith("src/") and rel.endswith(".c"))
    extra_h = tuple(rel[len("include/"):] for rel in extra_files or {} if rel.startswith("include/")
                    and rel.endswith(".h"))
    (out / "include" / f"{pkg}.h").write_text(_umbrella(pkg, symbols, precision, real, extra_h))
    (out / "example" / "main.c").write_text(example_source if example_source is not None
                                             else _example(pkg, symbols, real, target))
    structs = {d.struct: d for ef in functions for d in ef.inputs if d.struct}
    if structs:
        (out / "include" / f"{pkg}_params.h").write_text(_params_header(pkg, structs, real))
        (out / "src" / f"{pkg}_params.c").write_text(_params_source(pkg, structs, real))
    for rel, text in (extra_files or {}).items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(text)
    (out / "Makefile").write_text(_makefile(pkg, symbols, precision, target, bool(structs), extra_src)
                                  + makefile_extra)
    (out / "README.md").write_text(_readme(pkg, symbols, precision, target, real, readme_extra))
    extra_src = ((out / "src" / f"{pkg}_params.c",) if structs else ()) + tuple(out / rel for rel in extra_src)
    return EmbeddedPackage(out_dir=out, package_name=pkg, precision=precision, target=target,
                           symbols=tuple(symbols), sources=(csrc,) + tuple(s.source for s in symbols) + extra_src,
                           include_dirs=(out / "include", out / "src"))
