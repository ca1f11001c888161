"""C code generation: compile CasADi Functions with the system compiler, cached on disk.

Contract: :func:`compile_function` returns a ``casadi.external`` Function computing exactly what
the symbolic one computes; the cache never reuses a library built from other source, flags,
compiler or CasADi version, and rebuilds an entry that is corrupt.
"""

from quadx.codegen._build import DEFAULT_FLAGS, cache_dir, compile_function, find_compiler, generate_source

__all__ = ["DEFAULT_FLAGS", "cache_dir", "compile_function", "find_compiler", "generate_source"]
