"""The linear-MPC problem: model, weights, horizon, input bounds, optional state box, scaling.

The problem (``x_0`` measured, ``x_ref,k`` and the input offset ``u_off`` given)::

    min  sum_{k=0}^{N-1} 0.5 (x_k - x_ref,k)' Q (x_k - x_ref,k) + 0.5 (u_k - u_off)' R (u_k - u_off)
         + 0.5 (x_N - x_ref,N)' Q_e (x_N - x_ref,N)
    s.t. x_{k+1} = A x_k + B (u_k - u_off),   u_min <= u_k <= u_max,   k = 0..N-1,
         x_min,i <= x_k[j_i] <= x_max,i,   k = 1..N, for the bounded states j_i (none by default)

(the k = 0 state term is a constant). The solver works in scaled inputs
``v_k = S^-1 (u_k - u_off)`` with ``S = diag(u_scale)``: ``x_{k+1} = A x_k + B S v_k`` (the
states are those of a model whose equilibrium input is ``u_off``, as the hover linearisation in
absolute positions and angles), weight ``R_s = S R S`` and bounds
``S^-1 (u_min - u_off) <= v_k <= S^-1 (u_max - u_off)``. A state bound is in the same
coordinates as ``x``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from quadx.errors import ParameterError
from quadx.qp._condense import CondensedQP, StateRows, condense, state_rows
from quadx.qp._riccati import RiccatiGains, riccati_gains

__all__ = ["MPCProblem"]


def _matrix(value: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ParameterError(f"MPCProblem.{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ParameterError(f"MPCProblem.{name} has a non-finite entry (NaN or inf)")
    out = np.array(arr)
    out.setflags(write=False)
    return out


def _weight(value: Any, n: int, name: str, *, definite: bool) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n)
    elif arr.shape == (n,):
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise ParameterError(f"MPCProblem.{name} must be a scalar, ({n},) diagonal or ({n}, {n}) matrix")
    arr = _matrix(arr, (n, n), name)
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=0.0):
        raise ParameterError(f"MPCProblem.{name} must be symmetric")
    lowest = float(np.linalg.eigvalsh(arr).min())
    size = max(1.0, float(np.abs(arr).max()))
    if definite and lowest <= 1e-12 * size:
        raise ParameterError(f"MPCProblem.{name} must be positive definite (smallest eigenvalue {lowest:.3g})")
    if lowest < -1e-12 * size:
        raise ParameterError(f"MPCProblem.{name} must be positive semi-definite (smallest eigenvalue {lowest:.3g})")
    return arr


def _per_input(value: Any, nu: int, name: str, what: str = "input") -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(nu, float(arr))
    if arr.shape != (nu,):
        raise ParameterError(
            f"MPCProblem.{name} must be a scalar or have shape ({nu},) (one per {what}), got {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise ParameterError(f"MPCProblem.{name} has a non-finite entry (NaN or inf)")
    arr = np.array(arr)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class MPCProblem:
    """A linear MPC with input and optional state bounds, checked.

    Its gains and condensed QP are precomputed in double.

    Parameters
    ----------
    A : array_like, shape (nx, nx)
        Discrete state matrix (one sample).
    B : array_like, shape (nx, nu)
        Discrete input matrix, per input unit (rad/s for rotor speeds).
    Q : float or array_like
        Stage state weight on (x - x_ref): scalar, (nx,) diagonal or (nx, nx), positive
        semi-definite.
    R : float or array_like
        Stage input weight on (u - u_offset), per input unit squared: scalar, (nu,) or (nu, nu),
        positive definite.
    Q_e : float or array_like
        Terminal state weight on (x_N - x_ref,N), as ``Q``.
    N : int
        Horizon, samples (inputs u_0 .. u_{N-1}).
    u_min, u_max : float or array_like, shape (nu,)
        Input bounds (input units), ``u_min < u_max``.
    u_offset : float or array_like, shape (nu,)
        The input the cost measures ``u`` from (the hover input), input units.
    u_scale : float or array_like, shape (nu,)
        Scale of the solver's variables ``v = (u - u_offset) / u_scale``, input units; choose it
        so that ``v`` is of order one (single precision needs it).
    x_index : sequence of int
        The states bounded on the predicted x_1 .. x_N (distinct indices into x); empty (the
        default): input bounds only.
    x_min, x_max : float or array_like, shape (len(x_index),)
        Their bounds, state units, finite, ``x_min < x_max``, the same at every stage.

    Raises
    ------
    ParameterError
        A field of the wrong shape, non-finite, a weight not symmetric or not (semi-)definite,
        empty bounds, a non-positive scale or horizon, a state index out of range or repeated;
        the message names the field.
    """

    A: Any
    B: Any
    Q: Any
    R: Any
    Q_e: Any
    N: int
    u_min: Any
    u_max: Any
    u_offset: Any = 0.0
    u_scale: Any = 1.0
    x_index: Any = ()
    x_min: Any = ()
    x_max: Any = ()

    def __post_init__(self) -> None:
        if isinstance(self.N, bool) or not isinstance(self.N, (int, np.integer)) or self.N < 1:
            raise ParameterError(f"MPCProblem.N must be a positive integer, got {self.N!r}")
        object.__setattr__(self, "N", int(self.N))
        B = np.asarray(self.B, dtype=float)
        if B.ndim != 2 or B.shape[0] < 1 or B.shape[1] < 1:
            raise ParameterError(f"MPCProblem.B must be a (nx, nu) matrix, got shape {B.shape}")
        nx, nu = B.shape
        object.__setattr__(self, "A", _matrix(self.A, (nx, nx), "A"))
        object.__setattr__(self, "B", _matrix(B, (nx, nu), "B"))
        object.__setattr__(self, "Q", _weight(self.Q, nx, "Q", definite=False))
        object.__setattr__(self, "Q_e", _weight(self.Q_e, nx, "Q_e", definite=False))
        object.__setattr__(self, "R", _weight(self.R, nu, "R", definite=True))
        for name in ("u_min", "u_max", "u_offset", "u_scale"):
            object.__setattr__(self, name, _per_input(getattr(self, name), nu, name))
        if not (self.u_min < self.u_max).all():
            bad = int(np.argmin(self.u_max - self.u_min))
            raise ParameterError(
                f"MPCProblem.u_min must be below u_max for every input: input {bad} has "
                f"[{self.u_min[bad]:g}, {self.u_max[bad]:g}]"
            )
        if not (self.u_scale > 0).all():
            raise ParameterError(f"MPCProblem.u_scale must be positive, got {self.u_scale}")
        self._check_state_box(nx)

    def _check_state_box(self, nx: int) -> None:
        index = np.asarray(self.x_index)
        if index.ndim != 1 or (index.size and not np.issubdtype(index.dtype, np.integer)):
            raise ParameterError(f"MPCProblem.x_index must be a sequence of state indices, got {self.x_index!r}")
        index = index.astype(int)
        if index.size and (index.min() < 0 or index.max() >= nx):
            raise ParameterError(f"MPCProblem.x_index must index the {nx} states, got {index.tolist()}")
        if np.unique(index).size != index.size:
            raise ParameterError(f"MPCProblem.x_index must not repeat a state, got {index.tolist()}")
        index.setflags(write=False)
        object.__setattr__(self, "x_index", index)
        for name in ("x_min", "x_max"):
            object.__setattr__(self, name, _per_input(getattr(self, name), index.size, name, what="bounded state"))
        if not (self.x_min < self.x_max).all():
            bad = int(np.argmin(self.x_max - self.x_min))
            raise ParameterError(
                f"MPCProblem.x_min must be below x_max for every bounded state: state {index[bad]} has "
                f"[{self.x_min[bad]:g}, {self.x_max[bad]:g}]"
            )

    @property
    def nx(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def nu(self) -> int:
        """Number of inputs per stage."""
        return int(self.B.shape[1])

    @property
    def nv(self) -> int:
        """Number of decision variables, N nu."""
        return self.N * self.nu

    @cached_property
    def B_s(self) -> np.ndarray:
        """Input matrix of the scaled inputs, B diag(u_scale), (nx, nu)."""
        return self.B * self.u_scale[None, :]

    @cached_property
    def R_s(self) -> np.ndarray:
        """Input weight of the scaled inputs, diag(u_scale) R diag(u_scale), (nu, nu)."""
        return self.R * np.outer(self.u_scale, self.u_scale)

    @property
    def v_min(self) -> np.ndarray:
        """Lower bounds of the scaled inputs, (nu,)."""
        return (self.u_min - self.u_offset) / self.u_scale

    @property
    def v_max(self) -> np.ndarray:
        """Upper bounds of the scaled inputs, (nu,)."""
        return (self.u_max - self.u_offset) / self.u_scale

    @property
    def ns(self) -> int:
        """Number of bounded states per stage (0: input bounds only)."""
        return int(self.x_index.size)

    @cached_property
    def state_rows(self) -> StateRows:
        """The state bounds as rows of the condensed QP (double)."""
        return state_rows(self.condensed, self.x_index, self.x_min, self.x_max)

    @cached_property
    def gains(self) -> RiccatiGains:
        """The finite-horizon Riccati gains of the scaled problem (double)."""
        return riccati_gains(self.A, self.B_s, self.Q, self.R_s, self.Q_e, self.N)

    @cached_property
    def condensed(self) -> CondensedQP:
        """The condensed QP in the scaled inputs, with M = H^-1 (double)."""
        return condense(self.A, self.B_s, self.Q, self.R_s, self.Q_e, self.N)

    def check_window(self, x0: Any, X_ref: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(x0, X_ref)`` as float arrays, checked.

        Shapes (nx,) and (N + 1, nx), finite.

        Parameters
        ----------
        x0 : array_like, shape (nx,)
            Measured state.
        X_ref : array_like, shape (N + 1, nx)
            State reference x_ref,0 .. x_ref,N (x_ref,0 does not enter the cost).

        Raises
        ------
        ParameterError
            A wrong shape or a non-finite entry, named.
        """
        x0 = np.asarray(x0, dtype=float)
        X_ref = np.asarray(X_ref, dtype=float)
        if x0.shape != (self.nx,):
            raise ParameterError(f"x0 must have shape ({self.nx},), got {x0.shape}")
        if X_ref.shape != (self.N + 1, self.nx):
            raise ParameterError(f"X_ref must have shape ({self.N + 1}, {self.nx}) (N + 1 samples), got {X_ref.shape}")
        if not np.isfinite(x0).all():
            raise ParameterError("x0 has a non-finite entry (NaN or inf)")
        if not np.isfinite(X_ref).all():
            raise ParameterError("X_ref has a non-finite entry (NaN or inf)")
        return x0, X_ref
