"""HPIPM's OCP-QP interior-point solver called directly (ctypes), with a persistent workspace.

CasADi's ``hpipm`` conic plugin re-creates HPIPM's QP, solution and workspace structures and
copies the whole QP into them on every call (0.08 ms of its 0.2 ms on benchmark task B). Here
they are created once; a solve copies the stage data in (``d_ocp_qp_set_all``), runs
``d_ocp_qp_ipm_solve`` and writes the solution out (``d_ocp_qp_sol_get_all``), all through
pointers into numpy arrays fixed at construction, so a solve is three foreign calls.

The library is the ``libhpipm.so`` (and its BLASFEO) that CasADi ships, found by
:func:`quadx.compile_cache.hpipm_folder`; the binding follows the headers CasADi ships with it,
checked for CasADi :data:`TESTED_CASADI`. With another CasADi, or without the library,
:func:`hpipm_available` is False after a WARNING that names the version and the cost, and
:class:`quadx.mpc.RTI` uses the slower conic plugin instead.

Problem form (HPIPM's): stages k = 0..N with states x_k (nx) and inputs u_k (nu, none at N),
``min sum 0.5 [x; u]' [Q S'; S R] [x; u] + q' x + r' u``,
``x_{k+1} = A_k x_k + B_k u_k + b_k``, box bounds on the chosen state and input components.
"""

from __future__ import annotations

import ctypes
import logging
import time
from functools import lru_cache

import casadi as ca
import numpy as np

from quadx.compile_cache import casadi_is_tested, hpipm_folder

__all__ = ["TESTED_CASADI", "HpipmOCP", "hpipm_available"]

#: CasADi versions whose bundled HPIPM this binding was checked against.
TESTED_CASADI: frozenset[str] = frozenset({"3.8.2"})

_MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}  # enum hpipm_mode
_D = 8  # sizeof(double)

#: What is lost when the binding is off, for the warnings.
_LOST = (
    "the RTI's 'hpipm-direct' QP solver falls back to CasADi's hpipm conic plugin, which re-creates "
    "and copies the whole QP on every solve (slower per RTI step)"
)

log = logging.getLogger(__name__)


@lru_cache(maxsize=1)
def _library() -> ctypes.CDLL | None:
    if not casadi_is_tested(TESTED_CASADI, what="the HPIPM ctypes binding", lost=_LOST):
        return None
    folder = hpipm_folder()
    if folder is None:
        log.warning("CasADi %s ships no libhpipm.so and libblasfeo.so: %s", ca.__version__, _LOST)
        return None
    path = folder / "libhpipm.so"
    try:
        blasfeo = folder / "libblasfeo.so.0"
        if blasfeo.is_file():
            ctypes.CDLL(str(blasfeo), mode=ctypes.RTLD_GLOBAL)
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        log.warning("%s does not load (%s): %s", path, exc, _LOST)
        return None
    size_t, vp = ctypes.c_size_t, ctypes.c_void_p
    for name in ("dim", "", "sol", "ipm_arg", "ipm_ws"):
        fn = getattr(lib, f"d_ocp_qp_{name + '_' if name else ''}strsize")
        fn.restype, fn.argtypes = size_t, []
    lib.d_ocp_qp_dim_memsize.restype, lib.d_ocp_qp_dim_memsize.argtypes = size_t, [ctypes.c_int]
    for name in ("d_ocp_qp_memsize", "d_ocp_qp_sol_memsize", "d_ocp_qp_ipm_arg_memsize"):
        getattr(lib, name).restype, getattr(lib, name).argtypes = size_t, [vp]
    lib.d_ocp_qp_ipm_ws_memsize.restype, lib.d_ocp_qp_ipm_ws_memsize.argtypes = size_t, [vp, vp]
    lib.d_ocp_qp_set_all.restype = None
    lib.d_ocp_qp_set_all.argtypes = [vp] * 27
    lib.d_ocp_qp_sol_get_all.restype = None
    lib.d_ocp_qp_sol_get_all.argtypes = [vp] * 12
    lib.d_ocp_qp_ipm_solve.restype = None
    lib.d_ocp_qp_ipm_solve.argtypes = [vp] * 4
    return lib


def hpipm_available() -> bool:
    """Whether CasADi's HPIPM library can be called directly (tested CasADi version, library found).

    The first call that finds it unavailable logs a WARNING naming the reason (the installed
    CasADi version, or the missing library) and what is lost; the answer is cached.
    """
    return _library() is not None


def _buffer(n: int) -> ctypes.Array:
    return ctypes.create_string_buffer(int(n) + 64)


def _ptrs(addresses) -> ctypes.Array:
    return (ctypes.c_void_p * len(addresses))(*addresses)


class HpipmOCP:
    """An HPIPM OCP QP with uniform stages, its data bound to numpy arrays once.

    Variables are read from and written to the multiple-shooting layout
    ``w = [x_0, u_0, x_1, u_1, .., x_N]`` (stride nx + nu).

    Parameters
    ----------
    N : int
        Stages (intervals).
    nx, nu : int
        States and inputs per stage.
    H : numpy.ndarray, shape (n_w, n_w)
        Constant cost Hessian in the w layout (block diagonal per stage).
    lbw, ubw : numpy.ndarray, shape (n_w,)
        Variable bounds in the w layout; infinite entries are no constraint. The first state's
        bounds are set per solve (:meth:`set_initial_state`).
    J : numpy.ndarray, shape (nx (nx + nu) N,)
        Dynamics Jacobians [A_k B_k] (nx x (nx + nu), column-major), stage after stage; read at
        each solve.
    b : numpy.ndarray, shape (nx N,)
        Dynamics offsets b_k; read at each solve.
    g : numpy.ndarray, shape (n_w,)
        Cost gradient [q_0, r_0, .., q_N] in the w layout; read at each solve.
    w : numpy.ndarray, shape (n_w,)
        Where each solve writes the solution.
    mode : {"speed_abs", "speed", "balance", "robust"}
        HPIPM's preset.
    tol : float
        Stationarity, equality, inequality and complementarity tolerance.
    iter_max : int
        Iteration limit.
    warm_start : bool or int
        Start from the previous solution: ``True`` (1) its primal part, ``2`` primal and dual.

    Attributes
    ----------
    pi : numpy.ndarray, shape (nx N,)
        The dynamics multipliers pi_0 .. pi_{N-1} of the last solve, stage after stage.
    """

    def __init__(
        self,
        N: int,
        nx: int,
        nu: int,
        H: np.ndarray,
        lbw: np.ndarray,
        ubw: np.ndarray,
        J: np.ndarray,
        b: np.ndarray,
        g: np.ndarray,
        w: np.ndarray,
        *,
        mode: str = "speed_abs",
        tol: float = 1e-4,
        iter_max: int = 50,
        warm_start: bool | int = True,
    ) -> None:
        lib = _library()
        if lib is None:
            raise RuntimeError(f"HPIPM cannot be called directly with CasADi {ca.__version__}")
        self._lib = lib
        nz = nx + nu
        self.N, self.nx, self.nu = N, nx, nu
        ints = lambda v: (ctypes.c_int * len(v))(*v)  # noqa: E731
        # Boxes: all of x_0 (fixed to the measured state), the finite bounds elsewhere.
        self._idxbx, self._lbx, self._ubx, self._idxbu, self._lbu, self._ubu = [], [], [], [], [], []
        nbu: list[int] = []
        for k in range(N + 1):
            lo, hi = lbw[k * nz : k * nz + nx], ubw[k * nz : k * nz + nx]
            idx = np.arange(nx) if k == 0 else np.flatnonzero(np.isfinite(lo) | np.isfinite(hi))
            self._idxbx.append(np.ascontiguousarray(idx, dtype=np.int32))
            self._lbx.append(np.ascontiguousarray(np.maximum(lo[idx], -1e8)) if k else np.zeros(nx))
            self._ubx.append(np.ascontiguousarray(np.minimum(hi[idx], 1e8)) if k else np.zeros(nx))
            lo, hi = (lbw[k * nz + nx : (k + 1) * nz], ubw[k * nz + nx : (k + 1) * nz]) if k < N else ([], [])
            idx = np.flatnonzero(np.isfinite(lo) | np.isfinite(hi)) if k < N else np.zeros(0, dtype=int)
            nbu.append(int(idx.size))
            self._idxbu.append(np.ascontiguousarray(idx if idx.size else np.zeros(1), dtype=np.int32))
            self._lbu.append(np.ascontiguousarray(np.maximum(np.asarray(lo)[idx], -1e8)) if idx.size else np.zeros(1))
            self._ubu.append(np.ascontiguousarray(np.minimum(np.asarray(hi)[idx], 1e8)) if idx.size else np.zeros(1))
        nbx = [len(i) for i in self._idxbx]
        self._dims = [ints([nx] * (N + 1)), ints([nu] * N + [0]), ints(nbx), ints(nbu)]
        self._dims += [ints([0] * (N + 1)), ints([0] * (N + 1))]  # ng, ns

        self._dim, self._dim_mem = _buffer(lib.d_ocp_qp_dim_strsize()), _buffer(lib.d_ocp_qp_dim_memsize(N))
        lib.d_ocp_qp_dim_create(ctypes.c_int(N), self._dim, self._dim_mem)
        lib.d_ocp_qp_dim_set_all(*self._dims, self._dim)
        self._qp, self._qp_mem = _buffer(lib.d_ocp_qp_strsize()), _buffer(lib.d_ocp_qp_memsize(self._dim))
        lib.d_ocp_qp_create(self._dim, self._qp, self._qp_mem)
        self._sol, self._sol_mem = _buffer(lib.d_ocp_qp_sol_strsize()), _buffer(lib.d_ocp_qp_sol_memsize(self._dim))
        lib.d_ocp_qp_sol_create(self._dim, self._sol, self._sol_mem)
        self._arg = _buffer(lib.d_ocp_qp_ipm_arg_strsize())
        self._arg_mem = _buffer(lib.d_ocp_qp_ipm_arg_memsize(self._dim))
        lib.d_ocp_qp_ipm_arg_create(self._dim, self._arg, self._arg_mem)
        if mode not in _MODES:
            raise ValueError(f"mode must be one of {sorted(_MODES)}, got {mode!r}")
        lib.d_ocp_qp_ipm_arg_set_default(ctypes.c_int(_MODES[mode]), self._arg)
        t = ctypes.c_double(tol)
        for what in ("stat", "eq", "ineq", "comp"):
            getattr(lib, f"d_ocp_qp_ipm_arg_set_tol_{what}")(ctypes.byref(t), self._arg)
        lib.d_ocp_qp_ipm_arg_set_iter_max(ctypes.byref(ctypes.c_int(iter_max)), self._arg)
        lib.d_ocp_qp_ipm_arg_set_warm_start(ctypes.byref(ctypes.c_int(int(warm_start))), self._arg)
        self._ws = _buffer(lib.d_ocp_qp_ipm_ws_strsize())
        self._ws_mem = _buffer(lib.d_ocp_qp_ipm_ws_memsize(self._dim, self._arg))
        lib.d_ocp_qp_ipm_ws_create(self._dim, self._arg, self._ws, self._ws_mem)

        # Constant cost blocks (column-major), pointers into the caller's arrays.
        self._Q = [np.asfortranarray(H[k * nz : k * nz + nx, k * nz : k * nz + nx]) for k in range(N + 1)]
        self._R = [np.asfortranarray(H[k * nz + nx : (k + 1) * nz, k * nz + nx : (k + 1) * nz]) for k in range(N)]
        self._S = [np.asfortranarray(H[k * nz + nx : (k + 1) * nz, k * nz : k * nz + nx]) for k in range(N)]
        self._R.append(np.zeros(1))
        self._S.append(np.zeros(1))
        self._keep = (J, b, g, w)
        self._spare = np.zeros(max(nx, nu, 1) * 4 + 2 * (max(nbx) + max(nbu)) + 8)
        self._dummy_u = np.zeros(max(nu, 1))
        jd, bd, gd, wd, sd = (a.ctypes.data for a in (J, b, g, w, self._spare))
        blk = nx * nz
        null = _ptrs([0] * (N + 1))
        self._set_args = (
            _ptrs([jd + blk * k * _D for k in range(N)]),  # A
            _ptrs([jd + (blk * k + nx * nx) * _D for k in range(N)]),  # B
            _ptrs([bd + nx * k * _D for k in range(N)]),  # b
            _ptrs([a.ctypes.data for a in self._Q]),
            _ptrs([a.ctypes.data for a in self._S]),
            _ptrs([a.ctypes.data for a in self._R]),
            _ptrs([gd + nz * k * _D for k in range(N + 1)]),  # q
            _ptrs([gd + (nz * k + nx) * _D for k in range(N)] + [gd]),  # r
            _ptrs([a.ctypes.data for a in self._idxbx]),
            _ptrs([a.ctypes.data for a in self._lbx]),
            _ptrs([a.ctypes.data for a in self._ubx]),
            _ptrs([a.ctypes.data for a in self._idxbu]),
            _ptrs([a.ctypes.data for a in self._lbu]),
            _ptrs([a.ctypes.data for a in self._ubu]),
            null, null, null, null,  # C, D, lg, ug: no general constraints
            null, null, null, null,  # Zl, Zu, zl, zu: no slacks
            None, None,  # idxs, idxs_rev
            null, null,  # ls, us
            self._qp,
        )  # fmt: skip
        spare = _ptrs([sd] * (N + 1))
        #: The dynamics multipliers pi_0 .. pi_{N-1} (nx each) of the last solve.
        self.pi = np.zeros(nx * N)
        pd = self.pi.ctypes.data
        self._get_args = (
            self._sol,
            _ptrs([wd + (nz * k + nx) * _D for k in range(N)] + [self._dummy_u.ctypes.data]),  # u
            _ptrs([wd + nz * k * _D for k in range(N + 1)]),  # x
            spare, spare,  # ls, us (unused)
            _ptrs([pd + nx * k * _D for k in range(N)] + [sd]),  # pi
            *([spare] * 6),  # lam_lb, lam_ub, lam_lg, lam_ug, lam_ls, lam_us (unused)
        )  # fmt: skip
        self._status, self._iter = ctypes.c_int(0), ctypes.c_int(0)
        self.last_set_s = self.last_solve_s = 0.0

    def set_warm_start(self, level: int) -> None:
        """Start the next solves from nothing (0), the previous primal (1) or primal-dual (2) solution."""
        self._lib.d_ocp_qp_ipm_arg_set_warm_start(ctypes.byref(ctypes.c_int(int(level))), self._arg)

    def reset_guess(self) -> None:
        """Forget the previous solution (the next solve starts from zero instead)."""
        self._lib.d_ocp_qp_sol_set_zero(self._sol)

    def set_initial_state(self, x0: np.ndarray) -> None:
        """Fix the first stage's state to ``x0`` (nx,) (its bounds)."""
        self._lbx[0][:] = x0
        self._ubx[0][:] = x0

    def solve(self) -> tuple[int, int]:
        """Copy the bound data into HPIPM, solve, write the solution; ``(status, iterations)``.

        Status 0 is success (1: iteration limit, 2: minimum step length, 3: NaN). The wall times
        of the copy and of the solve (with the read-out) are in ``last_set_s``, ``last_solve_s``.
        """
        lib = self._lib
        t0 = time.perf_counter()
        lib.d_ocp_qp_set_all(*self._set_args)
        t1 = time.perf_counter()
        lib.d_ocp_qp_ipm_solve(self._qp, self._sol, self._arg, self._ws)
        lib.d_ocp_qp_sol_get_all(*self._get_args)
        lib.d_ocp_qp_ipm_get_status(self._ws, ctypes.byref(self._status))
        lib.d_ocp_qp_ipm_get_iter(self._ws, ctypes.byref(self._iter))
        self.last_set_s, self.last_solve_s = t1 - t0, time.perf_counter() - t1
        if self._status.value == 3:  # NaN in the iterates: do not warm-start the next solve from them
            self.reset_guess()
        return self._status.value, self._iter.value
