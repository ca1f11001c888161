"""Smooth trajectories (circle, helix, figure-eight), each one CasADi expression of time.

Each trajectory writes its position p(t) once, as a CasADi SX expression; the velocity and the
acceleration are its first and second derivatives by :func:`casadi.jacobian`, so they are exact.
:attr:`function` is that expression as a ``casadi.Function`` ``(t) -> (x_ref[12], a[3])``
(the C export generates code from it); ``sample``, ``acceleration`` and the scalar call evaluate
the same Function, mapped over the requested times, into numpy arrays held by a small cache.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import casadi as ca
import numpy as np

from quadx.names import NX, STATE_INDEX
from quadx.reference._checks import finite, times_array, vec3
from quadx.reference._protocol import SampledReference
from quadx.reference._window import FunctionWindow

__all__ = [
    "CircleReference",
    "FigureEightReference",
    "HelixReference",
    "circle_reference",
    "figure8_reference",
    "helix_reference",
]

_IPSI = STATE_INDEX["psi"]
#: Evaluators (one per number of times) kept per trajectory object before the cache is cleared.
_MAX_EVALUATORS = 16


class _Trajectory(SampledReference):
    """A trajectory from ``position(t)`` (SX, m) and a constant yaw ``psi`` (rad)."""

    psi: float
    #: Name of :attr:`function` (and of the C function generated from it, with a prefix).
    function_name: str = "trajectory_reference"

    def position(self, t: ca.SX) -> ca.SX:
        """The position (3,), m, as a CasADi expression of time.

        Parameters
        ----------
        t : casadi.SX
            The symbolic time, s.
        """
        return self._path(t)

    def _path(self, t: ca.SX) -> ca.SX:  # pragma: no cover - every subclass defines it
        """The trajectory's position expression (3,), m, of the symbolic time ``t`` (s)."""
        raise NotImplementedError

    @property
    def function(self) -> ca.Function:
        """``(t) -> (x_ref[12], a[3])``: the state (SI) and acceleration (m/s^2) at t (s)."""
        return _function(self)

    def sample(self, times) -> np.ndarray:
        """The reference states at ``times`` (s), shape (n, 12)."""
        t = times_array(times)
        return self._evaluator(t.size)(t).X.copy()

    def acceleration(self, times) -> np.ndarray:
        """The reference accelerations at ``times`` (s), shape (n, 3), m/s^2."""
        t = times_array(times)
        return self._evaluator(t.size)(t).A.copy()

    def evaluate(self, times) -> tuple[np.ndarray, np.ndarray]:
        """``(sample(times), acceleration(times))`` from one evaluation of :attr:`function`."""
        t = times_array(times)
        ev = self._evaluator(t.size)(t)
        return ev.X.copy(), ev.A.copy()

    def window(self, offsets, *, compiled: bool | Literal["auto"] = False) -> FunctionWindow:
        """The trajectory along a horizon: ``window(t)`` at ``t + offsets`` in one evaluation.

        A new :class:`quadx.reference.FunctionWindow` (its own arrays), equal bit for bit to
        ``evaluate(t + offsets)``.

        Parameters
        ----------
        offsets : array_like, shape (n,)
            Non-decreasing offsets from the window's time, s.
        compiled : bool or "auto"
            Evaluate compiled C (see :func:`quadx.compile_cache.maybe_compile`).
        """
        return FunctionWindow(_function(self), offsets, compiled=compiled)

    def _evaluator(self, n: int) -> _MappedEvaluator:
        """The evaluator for n times, made once per trajectory object and n (kept on the object)."""
        cache = self.__dict__.get("_evaluators")
        if cache is None:
            cache = {}
            object.__setattr__(self, "_evaluators", cache)  # frozen dataclasses: not a field
        ev = cache.get(n)
        if ev is None:
            if len(cache) >= _MAX_EVALUATORS:
                cache.clear()
            ev = cache[n] = _MappedEvaluator(_function(self), n)
        return ev

    def __getstate__(self) -> dict:
        """The fields only (the evaluators hold CasADi buffers, which do not pickle)."""
        return {k: v for k, v in self.__dict__.items() if k != "_evaluators"}


@lru_cache(maxsize=64)
def _function(ref: _Trajectory) -> ca.Function:
    t = ca.SX.sym("t")
    p = ref.position(t)
    v = ca.jacobian(p, t)
    a = ca.jacobian(v, t)
    x_ref = ca.SX.zeros(NX)
    x_ref[0:3] = p
    x_ref[3:6] = v
    x_ref[_IPSI] = ref.psi
    return ca.Function(ref.function_name, [t], [ca.densify(x_ref), ca.densify(a)], ["t"], ["x_ref", "a"])


class _MappedEvaluator:
    """:attr:`_Trajectory.function` mapped over n times (one SX graph), evaluated into numpy buffers."""

    def __init__(self, function: ca.Function, n: int) -> None:
        self.t, self.X, self.A = np.zeros(n), np.zeros((n, NX)), np.zeros((n, 3))
        # Column-major (12, n) and (3, n) outputs are row-major (n, 12) and (n, 3) arrays.
        self._buf, self._run = function.map(n).expand().buffer()
        self._buf.set_arg(0, memoryview(self.t))
        self._buf.set_res(0, memoryview(self.X))
        self._buf.set_res(1, memoryview(self.A))

    def __call__(self, times: np.ndarray) -> _MappedEvaluator:
        self.t[:] = times
        self._run()
        return self


@dataclass(frozen=True)
class CircleReference(_Trajectory):
    """Horizontal circle, climbing at ``climb_rate``.

    p = center + radius [cos(w t), sin(w t), 0] + [0, 0, climb_rate t], ``w = 2 pi / period``.

    Parameters
    ----------
    radius : float
        Radius, m.
    period : float
        Time of one turn, s.
    center : tuple of float
        Centre at t = 0, m.
    psi : float
        Yaw, rad (held).
    climb_rate : float
        Vertical speed, m/s.
    """

    radius: float = 1.0
    period: float = 5.0
    center: tuple[float, float, float] = (0.0, 0.0, 1.0)
    psi: float = 0.0
    climb_rate: float = 0.0
    function_name = "circle_reference"

    def _path(self, t: ca.SX) -> ca.SX:
        """center + r [cos(w t), sin(w t), 0] + [0, 0, climb_rate t], m; r = radius, w = 2 pi / period."""
        w = 2.0 * math.pi / self.period
        cx, cy, cz = self.center
        r = self.radius
        return ca.vertcat(cx + r * ca.cos(w * t), cy + r * ca.sin(w * t), cz + self.climb_rate * t)


@dataclass(frozen=True)
class HelixReference(CircleReference):
    """A circle climbing at ``climb_rate`` (m/s).

    The circle's p plus [0, 0, climb_rate t].

    Parameters
    ----------
    radius, period, center, psi, climb_rate
        As :class:`CircleReference` (here ``climb_rate`` is 0.2 m/s unless given).
    """

    climb_rate: float = 0.2
    function_name = "helix_reference"


@dataclass(frozen=True)
class FigureEightReference(_Trajectory):
    """Figure-eight at constant height.

    x = cx + a_x sin(w t), y = cy + a_y sin(2 w t), z = cz, w = 2 pi / period. The defaults are
    benchmark task B's path, x = sin(2 pi t / 5), y = 0.5 sin(4 pi t / 5), z = 1 m.

    Parameters
    ----------
    amplitude_x, amplitude_y : float
        Amplitudes a_x and a_y, m.
    period : float
        Time of one figure, s.
    center : tuple of float
        Centre (cx, cy, cz), m.
    psi : float
        Yaw, rad (held).
    """

    amplitude_x: float = 1.0
    amplitude_y: float = 0.5
    period: float = 5.0
    center: tuple[float, float, float] = (0.0, 0.0, 1.0)
    psi: float = 0.0
    function_name = "figure8_reference"

    def _path(self, t: ca.SX) -> ca.SX:
        """center + [amplitude_x sin(w t), amplitude_y sin(2 w t), 0], m; w = 2 pi / period."""
        w = 2.0 * math.pi / self.period
        cx, cy, cz = self.center
        return ca.vertcat(cx + self.amplitude_x * ca.sin(w * t), cy + self.amplitude_y * ca.sin(2 * w * t), cz)


def circle_reference(
    radius: float = 1.0, period: float = 5.0, *, center=(0.0, 0.0, 1.0), psi: float = 0.0
) -> CircleReference:
    """A horizontal circle about ``center``.

    Of ``radius`` (m), flown once per ``period`` (s), about ``center`` (m).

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
        finite(radius, "radius", positive=True),
        finite(period, "period", positive=True),
        vec3(center, "center"),
        finite(psi, "psi"),
    )


def helix_reference(
    radius: float = 1.0, period: float = 5.0, climb_rate: float = 0.2, *, center=(0.0, 0.0, 1.0), psi: float = 0.0
) -> HelixReference:
    """A climbing circle (helix) from ``center``.

    Of ``radius`` (m), one turn per ``period`` (s), climbing at ``climb_rate`` (m/s).

    Parameters
    ----------
    radius, period, center, psi
        As :func:`circle_reference` (``period`` per turn; ``center`` of the turn at t = 0).
    climb_rate : float
        Vertical speed, m/s (negative descends).
    """
    circle = circle_reference(radius, period, center=center, psi=psi)
    return HelixReference(circle.radius, circle.period, circle.center, circle.psi, finite(climb_rate, "climb_rate"))


def figure8_reference(
    amplitude_x: float = 1.0,
    amplitude_y: float = 0.5,
    period: float = 5.0,
    *,
    center=(0.0, 0.0, 1.0),
    psi: float = 0.0,
) -> FigureEightReference:
    """The figure-eight (by default benchmark task B's).

    Task B: x = sin(2 pi t/5), y = 0.5 sin(4 pi t/5), z = 1.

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
        finite(amplitude_x, "amplitude_x"),
        finite(amplitude_y, "amplitude_y"),
        finite(period, "period", positive=True),
        vec3(center, "center"),
        finite(psi, "psi"),
    )
