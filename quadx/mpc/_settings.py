"""Settings of the nonlinear MPC, one frozen dataclass with a documented field per knob."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from quadx.errors import ParameterError
from quadx.names import NU, NX

__all__ = ["DEFAULT_Q", "DEFAULT_R", "NMPCSettings", "weight_matrix"]

#: Stage state weights of the benchmark problems (positions, velocities, angles, rates).
DEFAULT_Q: tuple[float, ...] = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1)
#: Stage input weight on (omega - omega_h), per (rad/s)^2, of the benchmark problems.
DEFAULT_R: float = 1e-6


def weight_matrix(value: Any, n: int, name: str, *, owner: str = "NMPCSettings") -> np.ndarray:
    """A symmetric positive semi-definite n x n weight from a scalar, a diagonal (n,) or a matrix.

    Parameters
    ----------
    value : float or array_like
        Scalar (times identity), diagonal of shape (n,), or matrix of shape (n, n).
    n : int
        Size.
    name : str
        Field name for error messages.
    owner : str
        The settings class named in error messages (``owner.name``).
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n)
    elif arr.shape == (n,):
        arr = np.diag(arr)
    if arr.shape != (n, n) or not np.isfinite(arr).all():
        raise ParameterError(f"{owner}.{name} must be a finite scalar, ({n},) diagonal or ({n}, {n}) matrix")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=0.0):
        raise ParameterError(f"{owner}.{name} must be symmetric")
    if np.linalg.eigvalsh(arr).min() < -1e-12 * max(1.0, float(np.abs(arr).max())):
        raise ParameterError(f"{owner}.{name} must be positive semi-definite")
    out = np.array(arr, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class NMPCSettings:
    """How the NMPC is built and solved; the defaults are benchmark task B's problem.

    Parameters
    ----------
    N : int
        Horizon length, intervals.
    dt : float
        Interval length, s (also the controller's sample time).
    substeps : int
        RK4 steps per interval in the prediction model.
    Q : float or array_like
        Stage state weight on (x - x_ref): scalar, (12,) diagonal or 12 x 12 (SI units squared
        inverse). Default :data:`DEFAULT_Q`.
    R : float or array_like
        Stage input weight on (omega - omega_h), per (rad/s)^2: scalar, (4,) or 4 x 4.
    Q_e : float or array_like, optional
        Terminal weight on (x_N - x_ref,N). ``None`` (default): the discrete LQR Riccati matrix
        for (Q, R) at hover (:func:`quadx.linearize.design_lqr` with ``dt``), so that near hover
        the NMPC's first move is the LQR's.
    tilt_max_deg : float, optional
        Tilt limit, deg, in (0, 90). Enforced on the predicted states 1..N as bounds on roll and
        pitch of ``acos(sqrt(cos(tilt_max)))`` each: the largest box inside the tilt cone, so that
        the tilt ``acos(cos(phi) cos(theta))`` stays within the limit. ``None``: no limit.
    tol : float
        IPOPT's convergence tolerance ``tol`` (scaled NLP error).
    max_iter : int
        IPOPT's iteration limit per solve; a solve that hits it counts as failed.
    mu_init_warm : float
        IPOPT's initial barrier parameter for warm-started solves. Small, because the shifted
        primal-dual guess is already close to the central path's end; 1e-8 lets a warm solve
        finish in 2 Newton steps on task B instead of 3.
    warm_start : bool
        Warm-start primal and dual variables from the shifted previous solution (IPOPT
        ``warm_start_init_point``). Off: every solve starts cold from hover at the current state.
    compiled : bool or "auto"
        Compile the per-interval derivative Functions to C (cached on disk,
        :func:`quadx.codegen.compile_function`). ``"auto"``: when a C compiler is found.
    block_derivatives : bool
        Give IPOPT constraint Jacobians and Lagrangian Hessians assembled from one small
        Function per shooting interval (mapped over the horizon), instead of CasADi's derivative
        of the whole NLP. Same numbers; the small Functions compile in seconds and stay in cache.
    input_scale : float, optional
        Scale of the rotor-speed decision variables, rad/s: omega = omega_h + input_scale * v.
        Default omega_h, so that v is O(1).
    state_scale : array_like, optional
        Scale (12,) of the state decision variables (x = state_scale * x_s), SI units. Default 1.
    max_wall_time_s : float, optional
        IPOPT's wall-time limit per solve, s (a real-time guard); hitting it counts as failed.
    check_reference : bool
        Check at each step that the horizon's reference needs thrust within the rotors' range
        (:func:`quadx.mpc.check_reference`) and raise :class:`InfeasibleReferenceError` if not.
    ipopt_options : mapping
        Extra IPOPT options, applied last to both the cold and the warm solver.

    Raises
    ------
    ParameterError
        A field out of range, named.
    """

    N: int = 20
    dt: float = 0.05
    substeps: int = 1
    Q: Any = DEFAULT_Q
    R: Any = DEFAULT_R
    Q_e: Any = None
    tilt_max_deg: float | None = None
    tol: float = 1e-6
    max_iter: int = 100
    mu_init_warm: float = 1e-8
    warm_start: bool = True
    compiled: bool | Literal["auto"] = "auto"
    block_derivatives: bool = True
    input_scale: float | None = None
    state_scale: Any = None
    max_wall_time_s: float | None = None
    check_reference: bool = True
    ipopt_options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("N", "substeps", "max_iter"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ParameterError(f"NMPCSettings.{name} must be a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        for name in ("dt", "tol", "mu_init_warm"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"NMPCSettings.{name} must be positive and finite, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        if self.tilt_max_deg is not None:
            v = float(self.tilt_max_deg)
            if not (0.0 < v < 90.0):
                raise ParameterError(f"NMPCSettings.tilt_max_deg must be in (0, 90) deg, got {self.tilt_max_deg!r}")
            object.__setattr__(self, "tilt_max_deg", v)
        if self.compiled not in (True, False, "auto"):
            raise ParameterError(f"NMPCSettings.compiled must be True, False or 'auto', got {self.compiled!r}")
        for name in ("input_scale", "max_wall_time_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(float(v)) and float(v) > 0):
                raise ParameterError(f"NMPCSettings.{name} must be positive and finite, got {v!r}")
        object.__setattr__(self, "Q", weight_matrix(self.Q, NX, "Q"))
        object.__setattr__(self, "R", weight_matrix(self.R, NU, "R"))
        if self.Q_e is not None:
            object.__setattr__(self, "Q_e", weight_matrix(self.Q_e, NX, "Q_e"))
        if self.state_scale is not None:
            s = np.asarray(self.state_scale, dtype=float)
            if s.shape != (NX,) or not np.isfinite(s).all() or np.any(s <= 0):
                raise ParameterError(f"NMPCSettings.state_scale must be {NX} positive finite numbers")
            object.__setattr__(self, "state_scale", s)
        if not isinstance(self.ipopt_options, Mapping):
            raise ParameterError("NMPCSettings.ipopt_options must be a mapping of IPOPT option names to values")
        object.__setattr__(self, "ipopt_options", dict(self.ipopt_options))

    @property
    def tilt_box_rad(self) -> float | None:
        """The roll/pitch bound enforcing :attr:`tilt_max_deg`, rad (``None`` without a limit)."""
        if self.tilt_max_deg is None:
            return None
        return math.acos(math.sqrt(math.cos(math.radians(self.tilt_max_deg))))
