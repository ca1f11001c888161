"""Simple references for the closed loop: hover, point, step; each ``reference(t) -> x_ref`` (12,).

A reference is any callable of time (s) returning a 12-state (order
:data:`quadx.names.STATE_NAMES`). These are set-points (velocities, tilt and rates zero); the
trajectory references (circle, figure-eight, helix) live with the MPC in :mod:`quadx.mpc`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from quadx.errors import ParameterError
from quadx.names import NX, STATE_INDEX

__all__ = [
    "PointReference",
    "Reference",
    "StepReference",
    "hover_reference",
    "point_reference",
    "step_reference",
]

#: The reference contract: ``reference(t) -> x_ref``, t in s, x_ref of shape (12,).
Reference = Callable[[float], np.ndarray]

_IPSI = STATE_INDEX["psi"]


def _pos(value, name: str) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ParameterError(f"{name} must be three finite coordinates [x, y, z] in m, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _angle(value, name: str) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be a finite angle in rad, got {value!r}")
    return v


def _setpoint(position: tuple[float, float, float], psi: float) -> np.ndarray:
    x = np.zeros(NX)
    x[0:3] = position
    x[_IPSI] = psi
    return x


@dataclass(frozen=True)
class PointReference:
    """A constant set-point: hover at ``position`` (m) with yaw ``psi`` (rad) for all t."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    psi: float = 0.0

    def __call__(self, t: float) -> np.ndarray:
        """The set-point state (12,) at time ``t`` (s)."""
        return _setpoint(self.position, self.psi)


@dataclass(frozen=True)
class StepReference:
    """A set-point step: ``start`` (m, yaw ``psi_start``) until ``t_step`` (s), then ``target``."""

    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target: tuple[float, float, float] = (1.0, 0.0, 0.0)
    t_step: float = 1.0
    psi_start: float = 0.0
    psi_target: float = 0.0

    def __call__(self, t: float) -> np.ndarray:
        """The set-point state (12,) at time ``t`` (s)."""
        if t < self.t_step:
            return _setpoint(self.start, self.psi_start)
        return _setpoint(self.target, self.psi_target)


def hover_reference(position=(0.0, 0.0, 0.0), psi: float = 0.0) -> PointReference:
    """Hold hover at ``position`` [x, y, z] (m) with yaw ``psi`` (rad).

    Examples
    --------
    >>> hover_reference((0.0, 0.0, 1.0))(3.0)[:3].tolist()
    [0.0, 0.0, 1.0]
    """
    return PointReference(_pos(position, "position"), _angle(psi, "psi"))


def point_reference(target=(1.0, 1.0, 1.0), psi: float = 0.0) -> PointReference:
    """Fly to ``target`` [x, y, z] (m) and hover there with yaw ``psi`` (rad), from t = 0."""
    return PointReference(_pos(target, "target"), _angle(psi, "psi"))


def step_reference(
    target=(1.0, 0.0, 0.0),
    *,
    start=(0.0, 0.0, 0.0),
    t_step: float = 1.0,
    psi: float = 0.0,
    psi_start: float = 0.0,
) -> StepReference:
    """A set-point step from ``start`` to ``target`` (m) at ``t_step`` (s); yaw ``psi_start`` -> ``psi``.

    Examples
    --------
    >>> r = step_reference((1.0, 0.0, 0.0), t_step=0.5)
    >>> float(r(0.4)[0]), float(r(0.5)[0])
    (0.0, 1.0)
    """
    t_step = float(t_step)
    if not math.isfinite(t_step) or t_step < 0:
        raise ParameterError(f"t_step must be a finite time >= 0 in s, got {t_step!r}")
    return StepReference(
        _pos(start, "start"), _pos(target, "target"), t_step, _angle(psi_start, "psi_start"), _angle(psi, "psi")
    )
