"""Compile the generated solver into a shared library, cached by content.

The library lives in the compile cache's folder (:func:`quadx.compile_cache.cache_dir`) under a
name holding the SHA-256 of everything it depends on: the generated header and source, the
compiler and its version, the flags and the machine. It is built in a temporary folder and
renamed into place with a SHA-256 side file; an entry whose library does not match its side
file is rebuilt, so a stale or truncated library is never loaded.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from quadx.compile_cache import cache_dir, find_compiler
from quadx.errors import CompileError
from quadx.qp._generate import QPSource

__all__ = ["HOST_FLAGS", "STRICT_FLAGS", "build_library", "load_with_workspace"]

#: The warnings the generated C is clean of, in either precision.
STRICT_FLAGS: tuple[str, ...] = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wdouble-promotion", "-Werror")
#: Flags of the host library: optimised, no FMA contraction (the same rounding as the C reads).
HOST_FLAGS: tuple[str, ...] = ("-O3", "-ffp-contract=off", *STRICT_FLAGS)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _valid(lib: Path) -> bool:
    side = lib.with_suffix(lib.suffix + ".sha256")
    try:
        return lib.is_file() and side.is_file() and side.read_text().strip() == _sha256(lib)
    except OSError:
        return False


def build_library(source: QPSource, *, flags: tuple[str, ...] = HOST_FLAGS, directory: Path | None = None) -> Path:
    """The shared library of ``source``.

    From the cache if a valid one exists, else compiled.

    Parameters
    ----------
    source : QPSource
        The generated solver.
    flags : tuple of str
        Compiler flags (``-fPIC -shared`` are added).
    directory : pathlib.Path, optional
        Cache folder; default :func:`quadx.compile_cache.cache_dir`.

    Returns
    -------
    pathlib.Path
        The library.

    Raises
    ------
    CompileError
        No C compiler, or it failed (its output in the message).
    """
    compiler = find_compiler()
    if compiler is None:
        raise CompileError("no C compiler found (set $CC or install gcc)")
    cc, cc_version = compiler
    key = hashlib.sha256(
        "\0".join([source.digest, cc_version, " ".join(flags), platform.machine()]).encode()
    ).hexdigest()[:20]
    root = Path(directory) if directory is not None else cache_dir()
    root.mkdir(parents=True, exist_ok=True)
    lib = root / f"quadx_qp_{source.precision}-{key}.so"
    if _valid(lib):
        return lib
    with tempfile.TemporaryDirectory(dir=root, prefix=".build-") as tmp:
        _, c_file = source.write(tmp)
        out = Path(tmp) / "lib.so"
        cmd = [cc, "-fPIC", "-shared", *flags, str(c_file), "-o", str(out)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise CompileError(f"{' '.join(cmd)} failed:\n{proc.stderr[-4000:]}")
        side = Path(tmp) / "lib.so.sha256"
        side.write_text(_sha256(out) + "\n")
        os.replace(out, lib)
        os.replace(side, lib.with_suffix(".so.sha256"))
    return lib


def load_with_workspace(library: Path, stem: str) -> tuple[ctypes.CDLL, np.ndarray, int]:
    """Load a built solver and allocate its workspace, 64-byte aligned.

    Parameters
    ----------
    library : pathlib.Path
        The shared library (:func:`build_library`).
    stem : str
        The C prefix: the library exports ``<stem>_work_bytes()`` (e.g. ``"quadx_qp"``).

    Returns
    -------
    tuple
        ``(lib, buffer, address)``: the loaded library, the zeroed byte buffer that owns the
        workspace (zero it again to reset the solver) and the aligned address inside it.
    """
    lib = ctypes.CDLL(str(library))
    work_bytes = getattr(lib, f"{stem}_work_bytes")
    work_bytes.restype = ctypes.c_ulong
    buffer = np.zeros(int(work_bytes()) + 64, np.uint8)
    address = buffer.ctypes.data
    return lib, buffer, address + (-address) % 64  # aligned for any member
