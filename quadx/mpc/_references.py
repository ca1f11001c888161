"""Tracking references for the MPCs: set-points and smooth trajectories, vectorised over time.

The set-points (hover, point, step) are :mod:`quadx.sim`'s, re-exported here; the trajectories
(circle, figure-eight, helix) and user samples are defined here. A reference maps time (s) to a
12-state ``x_ref`` (order :data:`quadx.names.STATE_NAMES`):
position (m), velocity (m/s), Euler angles (rad; roll and pitch 0, yaw the reference heading) and
body rates (rad/s; 0). Every reference here is callable with a scalar time, giving shape (12,)
(the :mod:`quadx.sim` reference contract), and has ``sample(times) -> (n, 12)`` for a whole
horizon at once, plus ``acceleration(times) -> (n, 3)`` (m/s^2) for the thrust feasibility check
:func:`check_reference`. Velocities are the exact time derivatives of the positions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from quadx.errors import InfeasibleReferenceError, ParameterError
from quadx.names import NX, STATE_INDEX, STATE_NAMES
from quadx.params import QuadParams
from quadx.sim import PointReference, StepReference, hover_reference, point_reference, step_reference

__all__ = [
    "CircleReference",
    "FigureEightReference",
    "HelixReference",
    "InfeasibleReferenceError",
    "InterpolatedReference",
    "check_reference",
    "circle_reference",
    "figure8_reference",
    "helix_reference",
    "hover_reference",
    "point_reference",
    "reference_from_arrays",
    "sample_reference",
    "step_reference",
]

_IPSI = STATE_INDEX["psi"]


def _times(times) -> np.ndarray:
    t = np.atleast_1d(np.asarray(times, dtype=float))
    if t.ndim != 1 or not np.isfinite(t).all():
        raise ParameterError(f"times must be a finite scalar or 1-D array in s, got {times!r}")
    return t


def _vec3(value, name: str) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ParameterError(f"{name} must be three finite coordinates [x, y, z] in m, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _finite(value, name: str, *, positive: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0):
        kind = "a positive finite" if positive else "a finite"
        raise ParameterError(f"{name} must be {kind} number, got {value!r}")
    return v


def _states(pos: np.ndarray, vel: np.ndarray, psi) -> np.ndarray:
    out = np.zeros((pos.shape[0], NX))
    out[:, 0:3] = pos
    out[:, 3:6] = vel
    out[:, _IPSI] = psi
    return out


class _Trajectory:
    """Shared scalar call on top of ``sample``; subclasses define ``_pva(t) -> (p, v, a)``."""

    psi: float

    def _pva(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def sample(self, times) -> np.ndarray:
        """The reference states at ``times`` (s), shape (n, 12)."""
        t = _times(times)
        p, v, _ = self._pva(t)
        return _states(p, v, self.psi)

    def acceleration(self, times) -> np.ndarray:
        """The reference accelerations at ``times`` (s), shape (n, 3), m/s^2."""
        return self._pva(_times(times))[2]

    def __call__(self, t: float) -> np.ndarray:
        """The reference state (12,) at time ``t`` (s)."""
        return self.sample(t)[0]


@dataclass(frozen=True)
class CircleReference(_Trajectory):
    """Horizontal circle: p = center + radius [cos(w t), sin(w t), 0], w = 2 pi / period."""

    radius: float = 1.0
    period: float = 5.0
    center: tuple[float, float, float] = (0.0, 0.0, 1.0)
    psi: float = 0.0
    climb_rate: float = 0.0

    def _pva(self, t):
        w = 2.0 * math.pi / self.period
        c, s = np.cos(w * t), np.sin(w * t)
        r = self.radius
        cx, cy, cz = self.center
        p = np.column_stack([cx + r * c, cy + r * s, cz + self.climb_rate * t])
        v = np.column_stack([-r * w * s, r * w * c, np.full_like(t, self.climb_rate)])
        a = np.column_stack([-r * w * w * c, -r * w * w * s, np.zeros_like(t)])
        return p, v, a


@dataclass(frozen=True)
class HelixReference(CircleReference):
    """A circle climbing at ``climb_rate`` (m/s): the circle's p plus [0, 0, climb_rate t]."""

    climb_rate: float = 0.2


@dataclass(frozen=True)
class FigureEightReference(_Trajectory):
    """Figure-eight (benchmark task B): x = cx + a_x sin(w t), y = cy + a_y sin(2 w t), z = cz.

    ``w = 2 pi / period``; the defaults are task B's x = sin(2 pi t / 5), y = 0.5 sin(4 pi t / 5),
    z = 1 m.
    """

    amplitude_x: float = 1.0
    amplitude_y: float = 0.5
    period: float = 5.0
    center: tuple[float, float, float] = (0.0, 0.0, 1.0)
    psi: float = 0.0

    def _pva(self, t):
        w = 2.0 * math.pi / self.period
        ax, ay = self.amplitude_x, self.amplitude_y
        cx, cy, cz = self.center
        s1, c1, s2, c2 = np.sin(w * t), np.cos(w * t), np.sin(2 * w * t), np.cos(2 * w * t)
        p = np.column_stack([cx + ax * s1, cy + ay * s2, np.full_like(t, cz)])
        v = np.column_stack([ax * w * c1, 2 * ay * w * c2, np.zeros_like(t)])
        a = np.column_stack([-ax * w * w * s1, -4 * ay * w * w * s2, np.zeros_like(t)])
        return p, v, a


@dataclass(frozen=True)
class InterpolatedReference:
    """A reference from sampled (t, x_ref) arrays, linearly interpolated, held beyond the ends.

    Attributes
    ----------
    t : numpy.ndarray, shape (n,)
        Strictly increasing sample times, s.
    x_ref : numpy.ndarray, shape (n, 12)
        Reference states at ``t`` (SI units, order :data:`quadx.names.STATE_NAMES`).
    """

    t: np.ndarray
    x_ref: np.ndarray
    _acc: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        x = np.asarray(self.x_ref, dtype=float)
        if t.ndim != 1 or t.size < 2 or not np.isfinite(t).all() or np.any(np.diff(t) <= 0):
            raise ParameterError("t must be a strictly increasing, finite 1-D array of at least 2 times in s")
        if x.shape != (t.size, NX) or not np.isfinite(x).all():
            raise ParameterError(f"x_ref must be finite with shape ({t.size}, {NX}), got {x.shape}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "x_ref", x)
        object.__setattr__(self, "_acc", np.gradient(x[:, 3:6], t, axis=0))

    def sample(self, times) -> np.ndarray:
        """The interpolated states at ``times`` (s), shape (n, 12)."""
        tq = _times(times)
        return np.column_stack([np.interp(tq, self.t, self.x_ref[:, i]) for i in range(NX)])

    def acceleration(self, times) -> np.ndarray:
        """Accelerations (n, 3), m/s^2: the interpolated finite-difference slope of the velocities."""
        tq = _times(times)
        return np.column_stack([np.interp(tq, self.t, self._acc[:, i]) for i in range(3)])

    def __call__(self, t: float) -> np.ndarray:
        """The reference state (12,) at time ``t`` (s)."""
        return self.sample(t)[0]


def circle_reference(
    radius: float = 1.0, period: float = 5.0, *, center=(0.0, 0.0, 1.0), psi: float = 0.0
) -> CircleReference:
    """A horizontal circle of ``radius`` (m) flown once per ``period`` (s) about ``center`` (m).

    Parameters
    ----------
    radius : float
        Radius, m (> 0).
    period : float
        Time per lap, s (> 0).
    center : array_like, shape (3,)
        Centre, m; the path starts at ``center + [radius, 0, 0]``.
    psi : float
        Constant yaw, rad.
    """
    return CircleReference(
        _finite(radius, "radius", positive=True),
        _finite(period, "period", positive=True),
        _vec3(center, "center"),
        _finite(psi, "psi"),
    )


def helix_reference(
    radius: float = 1.0,
    period: float = 5.0,
    climb_rate: float = 0.2,
    *,
    center=(0.0, 0.0, 1.0),
    psi: float = 0.0,
) -> HelixReference:
    """A circle of ``radius`` (m) per ``period`` (s) climbing at ``climb_rate`` (m/s) from ``center``.

    Parameters
    ----------
    radius : float
        Radius, m (> 0).
    period : float
        Time per turn, s (> 0).
    climb_rate : float
        Vertical speed, m/s (negative descends).
    center : array_like, shape (3,)
        Centre of the first turn at t = 0, m.
    psi : float
        Constant yaw, rad.
    """
    return HelixReference(
        _finite(radius, "radius", positive=True),
        _finite(period, "period", positive=True),
        _vec3(center, "center"),
        _finite(psi, "psi"),
        _finite(climb_rate, "climb_rate"),
    )


def figure8_reference(
    amplitude_x: float = 1.0,
    amplitude_y: float = 0.5,
    period: float = 5.0,
    *,
    center=(0.0, 0.0, 1.0),
    psi: float = 0.0,
) -> FigureEightReference:
    """The figure-eight of benchmark task B (defaults): x = sin(2 pi t/5), y = 0.5 sin(4 pi t/5), z = 1.

    Parameters
    ----------
    amplitude_x, amplitude_y : float
        Half-widths along x and y, m.
    period : float
        Time per figure, s (> 0).
    center : array_like, shape (3,)
        Crossing point, m.
    psi : float
        Constant yaw, rad.

    Examples
    --------
    >>> ref = figure8_reference()
    >>> ref(1.25)[:5].round(6).tolist()
    [1.0, 0.0, 1.0, 0.0, -1.256637]
    """
    return FigureEightReference(
        _finite(amplitude_x, "amplitude_x"),
        _finite(amplitude_y, "amplitude_y"),
        _finite(period, "period", positive=True),
        _vec3(center, "center"),
        _finite(psi, "psi"),
    )


def reference_from_arrays(t, x_ref) -> InterpolatedReference:
    """A reference from user samples: times ``t`` (n,) and states (n, 12) or positions (n, 3).

    Parameters
    ----------
    t : array_like, shape (n,)
        Strictly increasing times, s (n >= 2).
    x_ref : array_like, shape (n, 12) or (n, 3)
        Reference states, or positions only (m): then the velocities are the finite-difference
        derivative (``numpy.gradient``) of the positions, and angles and rates are 0.

    Returns
    -------
    InterpolatedReference
        Linear interpolation in time; before ``t[0]`` and after ``t[-1]`` the end values are held.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x_ref, dtype=float)
    if x.ndim == 2 and x.shape[1] == 3 and t.ndim == 1 and x.shape[0] == t.size and t.size >= 2:
        if not np.isfinite(x).all() or not np.isfinite(t).all() or np.any(np.diff(t) <= 0):
            raise ParameterError("t must be strictly increasing and finite, x_ref finite")
        full = np.zeros((t.size, NX))
        full[:, 0:3] = x
        full[:, 3:6] = np.gradient(x, t, axis=0)
        x = full
    elif x.ndim != 2 or x.shape[1] != NX:
        raise ParameterError(f"x_ref must have shape (n, {NX}) or (n, 3) for n times, got {x.shape}")
    return InterpolatedReference(t=t, x_ref=x)


def sample_reference(reference: Callable[[float], np.ndarray], times) -> np.ndarray:
    """Sample any reference at ``times`` (s): its ``sample`` method, or one call per time.

    Parameters
    ----------
    reference : callable
        ``reference(t) -> x_ref`` (12,), optionally with ``sample(times) -> (n, 12)``.
    times : array_like, shape (n,)
        Sample times, s.

    Returns
    -------
    numpy.ndarray, shape (n, 12)

    Raises
    ------
    ParameterError
        A sample of the wrong shape or not finite (the message names the state).
    """
    t = _times(times)
    sample = getattr(reference, "sample", None)
    if sample is not None:
        X = np.asarray(sample(t), dtype=float)
    elif isinstance(reference, (PointReference, StepReference)):
        X = _sample_setpoint(reference, t)
    else:
        X = np.asarray([reference(float(tk)) for tk in t], dtype=float)
    if X.shape != (t.size, NX):
        raise ParameterError(f"the reference returned shape {X.shape} for {t.size} times; need ({t.size}, {NX})")
    if not np.isfinite(X).all():
        j = int(np.argwhere(~np.isfinite(X))[0][1])
        raise ParameterError(f"the reference returned a non-finite {STATE_NAMES[j]}")
    return X


def _sample_setpoint(reference: PointReference | StepReference, t: np.ndarray) -> np.ndarray:
    """:mod:`quadx.sim`'s set-points at many times at once (they are constant between steps)."""
    if isinstance(reference, PointReference):
        return np.tile(reference(0.0), (t.size, 1))
    before, after = reference(reference.t_step - 1.0), reference(reference.t_step)
    return np.where((t < reference.t_step)[:, None], before, after)


def _accelerations(reference, t: np.ndarray) -> np.ndarray:
    acc = getattr(reference, "acceleration", None)
    if acc is not None:
        return np.asarray(acc(t), dtype=float)
    if isinstance(reference, (PointReference, StepReference)):
        return np.zeros((t.size, 3))
    V = sample_reference(reference, t)[:, 3:6]
    return np.gradient(V, t, axis=0) if t.size > 1 else np.zeros((t.size, 3))


def check_reference(reference: Callable[[float], np.ndarray], params: QuadParams, times) -> None:
    """Raise if following ``reference`` at ``times`` needs thrust the rotors cannot give.

    The thrust that flies the reference's acceleration ``a`` is ``m |a + [0, 0, g]|`` (EQ 5.1.1
    solved for F_T); it must lie within ``4 c_T [omega_min^2, omega_max^2]`` (EQ 4.1.2).

    Parameters
    ----------
    reference : callable
        ``reference(t) -> x_ref``; its ``acceleration(times)`` is used when present, otherwise the
        finite-difference derivative of its velocities at ``times``.
    params : QuadParams
        The vehicle.
    times : array_like, shape (n,)
        Times to check, s.

    Raises
    ------
    InfeasibleReferenceError
        Naming the first time, the thrust needed and the range available.

    Examples
    --------
    >>> p = QuadParams.preset("crazyflie")
    >>> check_reference(figure8_reference(), p, [0.0, 1.0])
    >>> check_reference(figure8_reference(period=0.5), p, [0.0, 0.1])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    quadx.errors.InfeasibleReferenceError: the reference needs 7.17 N of thrust at t = 0.1 s, but ...
    """
    t = _times(times)
    a = _accelerations(reference, t)
    need = params.m * np.linalg.norm(a + np.array([0.0, 0.0, params.g]), axis=1)
    lo = 4.0 * params.c_T * params.omega_min**2
    hi = 4.0 * params.c_T * params.omega_max**2
    bad = (need > hi * (1 + 1e-9)) | (need < lo * (1 - 1e-9))
    if bad.any():
        k = int(np.argmax(bad))
        raise InfeasibleReferenceError(
            f"the reference needs {need[k]:.3g} N of thrust at t = {t[k]:.4g} s, but the rotors give "
            f"{lo:.3g} to {hi:.3g} N (4 c_T omega^2 for omega in [omega_min, omega_max] = "
            f"[{params.omega_min:g}, {params.omega_max:g}] rad/s); slow the reference down"
        )
