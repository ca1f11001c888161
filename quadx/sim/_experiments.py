"""Closed-loop experiments built on the runner: per-axis step responses and a region-of-attraction scan.

Both take a controller factory ``make_controller(reference) -> Controller`` so that any
controller (LQR, MPC, ...) is scored the same way, flying the nonlinear model.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadx.errors import ParameterError
from quadx.model import THETA_LIMIT
from quadx.names import STATE_INDEX
from quadx.params import QuadParams
from quadx.reference import Reference, hover_reference, step_reference
from quadx.sim._protocol import Controller
from quadx.sim._runner import SETTLE_TOL_M, ClosedLoopResult, run_closed_loop

__all__ = ["ControllerFactory", "RegionOfAttraction", "region_of_attraction", "step_responses", "tilted_state"]

#: ``make_controller(reference) -> Controller``: a fresh controller tracking ``reference``.
ControllerFactory = Callable[[Reference], Controller]


def step_responses(
    params: QuadParams,
    make_controller: ControllerFactory,
    *,
    axes: Sequence[str] = ("x", "y", "z", "psi"),
    size_m: float = 1.0,
    size_rad: float = math.pi / 4,
    t_step: float = 0.5,
    duration: float = 4.0,
    dt: float = 0.01,
) -> dict[str, ClosedLoopResult]:
    """A set-point step in each axis, from hover at the origin.

    Flown on the nonlinear model.

    Parameters
    ----------
    params : QuadParams
        The plant.
    make_controller : callable
        ``make_controller(reference) -> Controller``.
    axes : sequence of str
        Which of ``"x"``, ``"y"``, ``"z"``, ``"psi"`` to step.
    size_m : float
        Position step, m.
    size_rad : float
        Yaw step, rad.
    t_step : float
        Time of the step, s.
    duration : float
        Flight time, s.
    dt : float
        Sample time, s.

    Returns
    -------
    dict
        Axis name -> :class:`ClosedLoopResult`.
    """
    out: dict[str, ClosedLoopResult] = {}
    for axis in axes:
        if axis not in ("x", "y", "z", "psi"):
            raise ParameterError(f"axes must be among 'x', 'y', 'z', 'psi', got {axis!r}")
        target = [0.0, 0.0, 0.0]
        psi = 0.0
        if axis == "psi":
            psi = float(size_rad)
        else:
            target["xyz".index(axis)] = float(size_m)
        ref = step_reference(target, t_step=t_step, psi=psi)
        out[axis] = run_closed_loop(params, make_controller(ref), np.zeros(12), duration, dt, reference=ref)
    return out


def tilted_state(offset_m: float, tilt_deg: float, azimuth_deg: float) -> np.ndarray:
    """Hover state displaced and tilted away from the origin.

    Displaced ``offset_m`` along the azimuth ``azimuth_deg`` and tilted ``tilt_deg`` so that its
    thrust pushes further away along the same azimuth.

    The body z axis at yaw 0 is (cos phi sin theta, -sin phi, cos phi cos theta) (EQ 3.0.4), so
    phi = -asin(sin(tilt) sin(a)) and theta = asin(sin(tilt) cos(a) / cos(phi)); the tilt from
    vertical, arccos(cos phi cos theta), is ``tilt_deg``.

    Parameters
    ----------
    offset_m : float
        Distance from the origin in the x-y plane, m.
    tilt_deg : float
        Tilt of the body z axis from vertical, deg.
    azimuth_deg : float
        Direction of the offset and of the tilt, deg from +x in the x-y plane.
    """
    a, tau = math.radians(azimuth_deg), math.radians(tilt_deg)
    x = np.zeros(12)
    x[0], x[1] = offset_m * math.cos(a), offset_m * math.sin(a)
    phi = -math.asin(math.sin(tau) * math.sin(a))
    theta = math.asin(max(-1.0, min(1.0, math.sin(tau) * math.cos(a) / math.cos(phi))))
    x[STATE_INDEX["phi"]], x[STATE_INDEX["theta"]] = phi, theta
    return x


@dataclass(frozen=True)
class RegionOfAttraction:
    """Which initial tilts and offsets a controller brings back.

    Back to hover, per initial tilt and position offset.

    Attributes
    ----------
    tilts_deg : numpy.ndarray, shape (nt,)
        Initial tilts, deg (thrust pushing away from the target).
    offsets_m : numpy.ndarray, shape (no,)
        Initial horizontal distances from the target, m.
    azimuths_deg : numpy.ndarray, shape (na,)
        Directions of offset and tilt, deg from +x.
    converged : numpy.ndarray of bool, shape (nt, no, na)
        Ended within ``tol_m`` of the target, slower than 0.1 m/s, without losing the vehicle.
    diverged : numpy.ndarray of bool, shape (nt, no, na)
        The vehicle was lost (:func:`quadx.sim.vehicle_lost`).
    final_error_m : numpy.ndarray, shape (nt, no, na)
        Final distance to the target, m (``nan`` where diverged).
    max_tilt_deg : numpy.ndarray, shape (nt, no, na)
        Largest tilt during the run, deg.
    duration, dt, tol_m : float
        Flight time (s), sample time (s) and convergence band (m).
    """

    tilts_deg: np.ndarray
    offsets_m: np.ndarray
    azimuths_deg: np.ndarray
    converged: np.ndarray
    diverged: np.ndarray
    final_error_m: np.ndarray
    max_tilt_deg: np.ndarray
    duration: float
    dt: float
    tol_m: float

    @property
    def fraction(self) -> float:
        """Fraction of all initial conditions that converged."""
        return float(self.converged.mean())

    @property
    def fraction_map(self) -> np.ndarray:
        """Fraction converged per (tilt, offset), shape (nt, no).

        Averaged over azimuths.
        """
        return self.converged.mean(axis=2)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary of the scan.

        The grid, the fraction overall and per (tilt, offset).
        """
        return {
            "fraction_converged": self.fraction,
            "tilts_deg": self.tilts_deg,
            "offsets_m": self.offsets_m,
            "azimuths_deg": self.azimuths_deg,
            "fraction_map": self.fraction_map,
            "n_runs": int(self.converged.size),
            "n_diverged": int(self.diverged.sum()),
            "duration_s": self.duration,
            "dt_s": self.dt,
            "tol_m": self.tol_m,
        }


def _grid(values, name: str, lo: float, hi: float) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    if arr.ndim != 1 or arr.size == 0 or not np.isfinite(arr).all() or (arr < lo).any() or (arr > hi).any():
        raise ParameterError(f"{name} must be a non-empty list of finite values in [{lo:g}, {hi:g}], got {values!r}")
    return arr


def region_of_attraction(
    params: QuadParams,
    make_controller: ControllerFactory,
    *,
    tilts_deg: Sequence[float] = (0, 10, 20, 30, 40, 50, 60, 70, 80),
    offsets_m: Sequence[float] = (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0),
    azimuths_deg: Sequence[float] = (0.0, 45.0),
    duration: float = 8.0,
    dt: float = 0.01,
    tol_m: float = SETTLE_TOL_M,
    progress: bool = False,
) -> RegionOfAttraction:
    """Scan initial tilt x offset x direction, back to hover.

    Each start is flown back to hover at the origin.

    Each initial state is :func:`tilted_state` (at rest, yaw 0): displaced from the target and
    tilted so that its thrust pushes it further away, the harder case. With the X frame's
    symmetry, azimuths 0 deg (along a body axis) and 45 deg (along an arm) cover the directions.

    Parameters
    ----------
    params : QuadParams
        The plant.
    make_controller : callable
        ``make_controller(reference) -> Controller``; called once, then ``reset()`` per run.
    tilts_deg : sequence of float
        Initial tilts, deg, in [0, 89).
    offsets_m : sequence of float
        Initial horizontal distances from the target, m (>= 0).
    azimuths_deg : sequence of float
        Directions, deg.
    duration : float
        Flight time per run, s.
    dt : float
        Sample time, s.
    tol_m : float
        Convergence band on the final position error, m.
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    RegionOfAttraction
    """
    tilts = _grid(tilts_deg, "tilts_deg", 0.0, math.degrees(THETA_LIMIT) - 1e-9)
    offsets = _grid(offsets_m, "offsets_m", 0.0, math.inf)
    azimuths = _grid(azimuths_deg, "azimuths_deg", -360.0, 360.0)
    shape = (tilts.size, offsets.size, azimuths.size)
    converged = np.zeros(shape, dtype=bool)
    diverged = np.zeros(shape, dtype=bool)
    final_error = np.full(shape, np.nan)
    max_tilt = np.full(shape, np.nan)
    ref = hover_reference()
    controller = make_controller(ref)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=int(np.prod(shape)), file=sys.stderr, desc="region of attraction", leave=False)
    for idx in np.ndindex(shape):
        i, j, k = idx
        x0 = tilted_state(offsets[j], tilts[i], azimuths[k])
        res = run_closed_loop(params, controller, x0, duration, dt, reference=ref, settle_tol_m=tol_m)
        converged[idx] = res.converged(tol_m)
        diverged[idx] = res.diverged
        final_error[idx] = np.nan if res.diverged else res.metrics["final_position_error_m"]
        max_tilt[idx] = res.metrics["max_tilt_deg"]
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    return RegionOfAttraction(
        tilts_deg=tilts,
        offsets_m=offsets,
        azimuths_deg=azimuths,
        converged=converged,
        diverged=diverged,
        final_error_m=final_error,
        max_tilt_deg=max_tilt,
        duration=float(duration),
        dt=float(dt),
        tol_m=float(tol_m),
    )
