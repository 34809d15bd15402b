"""C code generation: host shared libraries (cached on disk) for fast evaluation and NLPs.

See :mod:`quadopt.codegen.host` for what is generated and why, and :mod:`quadopt.codegen.cache` for
the cache layout, its verification and its concurrency guarantees (with :mod:`~quadopt.codegen.compiler`,
how the compiler runs and stops, and :mod:`~quadopt.codegen.leftovers`, what a killed build leaves).
"""

from .cache import BuildCancelled, CompileStats, CompilerError, compile_stats, default_cache_dir
from .host import (
    DERIVATIVE_LEVELS,
    OPT_LEVELS,
    compile_function,
    compile_functions,
    derivative_functions,
    generate_source,
)

__all__ = [
    "BuildCancelled",
    "CompileStats",
    "CompilerError",
    "compile_stats",
    "default_cache_dir",
    "DERIVATIVE_LEVELS",
    "OPT_LEVELS",
    "compile_function",
    "compile_functions",
    "derivative_functions",
    "generate_source",
]
