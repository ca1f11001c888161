"""The closed-loop runner: fly any :class:`Controller` on the nonlinear model, log, score.

One loop for every controller (LQR, NMPC, RTI, linear MPC, generated C): at each sample
t_k = k dt the controller sees the true state and returns rotor speeds, which the plant holds
over [t_k, t_k + dt] (zero-order hold) while the model's integrator (RK4 by default, parameters
folded in) advances the state. A controller is in the loop, so the loop is a Python loop.
"""

from __future__ import annotations

import logging
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from quadx.errors import ParameterError
from quadx.model import METHODS, THETA_LIMIT, Method, build_model, fold_params, initial_state, make_step
from quadx.names import NU, NX, STATE_INDEX
from quadx.params import QuadParams
from quadx.sim._protocol import Controller, StepRecord

__all__ = [
    "SETTLE_TOL_M",
    "SUMMARY_METRICS",
    "ClosedLoopResult",
    "closed_loop_metrics",
    "plant_step",
    "run_closed_loop",
    "tilt_deg",
]

log = logging.getLogger(__name__)

#: Default position band (m) for the settling time: the error must stay within it to the end.
SETTLE_TOL_M: float = 0.05

#: The scores of :func:`closed_loop_metrics` a summary of runs reports (the demo's, a campaign's).
SUMMARY_METRICS: tuple[str, ...] = (
    "rmse_m",
    "final_position_error_m",
    "max_tilt_deg",
    "saturation_fraction",
    "settling_time_s",
    "solve_ms",
    "mean_iterations",
    "fallbacks",
)

#: Relative slack on the rotor limits when checking a controller's command.
_LIMIT_RTOL: float = 1e-9

_IPHI, _ITHETA = STATE_INDEX["phi"], STATE_INDEX["theta"]


LOST_REASONS: tuple[str, ...] = ("non-finite state", "theta at the Euler singularity", "flipped over: tilt past 90 deg")


def vehicle_lost(X: np.ndarray) -> np.ndarray:
    """Where the vehicle is lost along states ``X`` (..., 12+).

    Lost, by reason (an index into :data:`LOST_REASONS`, -1 while it flies): 0 a non-finite
    state; 1 pitch at the Euler singularity (``abs(theta) >= THETA_LIMIT``); 2 flipped over,
    the body z axis pointing down (``cos(phi) cos(theta) <= 0``, tilt past 90 deg).

    Parameters
    ----------
    X : numpy.ndarray, shape (..., nx)
        States (seed order first), SI units.

    Returns
    -------
    numpy.ndarray of int, shape (...)
        The first reason that applies, or -1.
    """
    X = np.asarray(X, dtype=float)
    if X.ndim == 1:  # one state, the closed loop's every step: the same tests on plain floats
        if not np.isfinite(X).all():
            return np.int64(0)
        phi, theta = float(X[_IPHI]), float(X[_ITHETA])
        if not abs(theta) < THETA_LIMIT:
            return np.int64(1)
        return np.int64(-1 if math.cos(phi) * math.cos(theta) > 0.0 else 2)
    finite = np.isfinite(X).all(axis=-1)
    with np.errstate(invalid="ignore"):
        phi, theta = X[..., _IPHI], X[..., _ITHETA]
        singular = ~(np.abs(theta) < THETA_LIMIT)
        flipped = ~(np.cos(phi) * np.cos(theta) > 0.0)
    return np.where(~finite, 0, np.where(singular, 1, np.where(flipped, 2, -1)))


@lru_cache(maxsize=32)
def plant_step(params: QuadParams, dt: float, method: Method = "rk4", substeps: int = 1) -> ca.Function:
    """The plant's ``step(x, u) -> x_next`` over ``dt`` (s): the model's step with ``params`` folded."""
    model = build_model(params)
    return fold_params(make_step(model.f, dt, method, substeps), model.p, name=f"plant_{method}")


def tilt_deg(X: np.ndarray) -> np.ndarray:
    """Tilt of the body z axis from vertical, deg, per row of ``X``.

    arccos(cos(phi) cos(theta)).

    Parameters
    ----------
    X : array_like, shape (n, 12) or (12,)
        States.
    """
    X = np.atleast_2d(X)
    c = np.clip(np.cos(X[:, _IPHI]) * np.cos(X[:, _ITHETA]), -1.0, 1.0)
    return np.degrees(np.arccos(c))


@dataclass
class ClosedLoopResult:
    """A closed-loop flight: trajectories, records and metrics.

    Attributes
    ----------
    t : numpy.ndarray, shape (N + 1,)
        Sample times, s.
    X : numpy.ndarray, shape (N + 1, 12) or (N + 1, 16)
        States at ``t`` (order :data:`quadx.names.STATE_NAMES`, then the 4 actual rotor speeds
        for a plant with motor states).
    U : numpy.ndarray, shape (N, 4)
        Rotor speeds held over each interval, rad/s.
    X_ref : numpy.ndarray, shape (N + 1, 12)
        The reference at ``t``.
    records : list of StepRecord
        The controller's record of each step (length N).
    dt : float
        Sample time, s.
    params : QuadParams
        The plant's parameters.
    diverged : bool
        The vehicle was lost (:func:`vehicle_lost`: a non-finite state, ``abs(theta) >= 89 deg``
        or flipped over past 90 deg of tilt); the trajectories stop at the last state before.
    message : str
        Why the run stopped early, or ``""``.
    metrics : dict
        :func:`closed_loop_metrics` of the run.
    """

    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    X_ref: np.ndarray
    records: list[StepRecord]
    dt: float
    params: QuadParams
    diverged: bool = False
    message: str = ""
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def position_error(self) -> np.ndarray:
        """||p - p_ref|| at each sample, m."""
        return np.linalg.norm(self.X[:, 0:3] - self.X_ref[:, 0:3], axis=1)

    def converged(self, tol_m: float = SETTLE_TOL_M, *, tol_speed: float = 0.1) -> bool:
        """Whether the run ends at the reference, nearly at rest.

        Parameters
        ----------
        tol_m : float
            Largest final position error, m.
        tol_speed : float
            Largest final speed, m/s.
        """
        if self.diverged:
            return False
        return bool(self.position_error[-1] <= tol_m and np.linalg.norm(self.X[-1, 3:6]) <= tol_speed)

    def save(self, path: str | Path) -> Path:
        """Write the run to a ``.npz`` file.

        The arrays, the per-step solve times and the metrics (as JSON).

        Parameters
        ----------
        path : str or pathlib.Path
            The file.
        """
        import json

        from quadx._json import to_jsonable

        path = Path(path)
        np.savez(
            path,
            t=self.t,
            X=self.X,
            U=self.U,
            X_ref=self.X_ref,
            solve_s=np.array([r.solve_s for r in self.records]),
            iterations=np.array([r.iterations for r in self.records]),
            saturated=np.array([r.saturated for r in self.records]),
            success=np.array([r.success for r in self.records]),
            state_names=np.array(build_model(self.params).state_names),
            metrics_json=np.array(json.dumps(to_jsonable(self.metrics))),
        )
        return path


def _percentile_ms(values: np.ndarray) -> dict[str, float | None]:
    if values.size == 0:
        return {"median": None, "p90": None, "max": None}
    ms = values * 1e3
    return {"median": float(np.median(ms)), "p90": float(np.percentile(ms, 90)), "max": float(ms.max())}


def closed_loop_metrics(result: ClosedLoopResult, *, settle_tol_m: float = SETTLE_TOL_M) -> dict[str, Any]:
    """Scores of a closed-loop run.

    Parameters
    ----------
    result : ClosedLoopResult
        The run.
    settle_tol_m : float
        Position error within which the run counts as settled, m.

    Returns
    -------
    dict
        ``rmse_m`` (RMS of the position error over all samples, m), ``final_position_error_m``,
        ``max_tilt_deg``, ``saturation_fraction`` (fraction of steps with a rotor at a limit or
        clipped by the controller), ``settling_time_s`` (first time after which the position error
        stays within ``settle_tol_m`` to the end; ``None`` if it does not), ``solve_ms``
        (``median``, ``p90``, ``max`` of the controller's step time), ``mean_iterations``,
        ``fallbacks`` (steps with a fallback), ``failures`` (steps whose solve did not succeed),
        ``min_rotor_speed``/``max_rotor_speed`` (rad/s), ``diverged``, ``duration_s``,
        ``final_state`` (by name).
    """
    err = result.position_error
    U = result.U
    lo, hi = result.params.omega_min, result.params.omega_max
    tol = _LIMIT_RTOL * max(1.0, hi if math.isfinite(hi) else lo)
    at_limit = ((U <= lo + tol) | (U >= hi - tol)).any(axis=1) if U.size else np.zeros(0, bool)
    clipped = np.array([r.at_limit for r in result.records], dtype=bool)
    sat = at_limit | clipped if U.size else at_limit
    inside = err <= settle_tol_m
    if result.diverged or not inside[-1]:
        settling = None
    else:
        outside = np.flatnonzero(~inside)
        settling = 0.0 if outside.size == 0 else float(result.t[outside[-1] + 1])
    solve_s = np.array([r.solve_s for r in result.records], dtype=float)
    return {
        "rmse_m": float(np.sqrt(np.mean(err**2))),
        "final_position_error_m": float(err[-1]),
        "max_tilt_deg": float(tilt_deg(result.X).max()),
        "saturation_fraction": float(sat.mean()) if sat.size else 0.0,
        "settling_time_s": settling,
        "settle_tol_m": settle_tol_m,
        "solve_ms": _percentile_ms(solve_s),
        "mean_iterations": float(np.mean([r.iterations for r in result.records])) if result.records else 0.0,
        "fallbacks": int(sum(r.fallback is not None for r in result.records)),
        "failures": int(sum(not r.success for r in result.records)),
        "min_rotor_speed": float(U.min()) if U.size else None,
        "max_rotor_speed": float(U.max()) if U.size else None,
        "diverged": result.diverged,
        "duration_s": float(result.t[-1]),
        "final_state": dict(zip(build_model(result.params).state_names, result.X[-1].tolist(), strict=True)),
    }


def _reference_fn(reference, controller, x0: np.ndarray) -> Callable[[float], np.ndarray]:
    if reference is None:
        reference = getattr(controller, "reference", None)
    if reference is None:
        hover = np.zeros(NX)
        hover[0:3] = x0[0:3]
        hover[STATE_INDEX["psi"]] = x0[STATE_INDEX["psi"]]
        return lambda t: hover
    if callable(reference):
        return reference
    fixed = np.asarray(reference, dtype=float)
    if fixed.shape != (NX,) or not np.isfinite(fixed).all():
        raise ParameterError(f"reference must be a callable t -> x_ref or a finite ({NX},) state, got {reference!r}")
    return lambda t: fixed


def _eval_reference(ref: Callable[[float], np.ndarray], t: float) -> np.ndarray:
    r = np.asarray(ref(float(t)), dtype=float)
    if r.shape != (NX,) or not np.isfinite(r).all():
        raise ParameterError(f"reference({t:g}) must be a finite state of shape ({NX},), got shape {r.shape}: {r!r}")
    return r


def run_closed_loop(
    params: QuadParams,
    controller: Controller,
    x0,
    duration: float,
    dt: float,
    *,
    reference: Callable[[float], np.ndarray] | np.ndarray | None = None,
    plant_method: Method = "rk4",
    substeps: int = 1,
    settle_tol_m: float = SETTLE_TOL_M,
    reset: bool = True,
    progress: bool = False,
    plant: Callable[[int, np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> ClosedLoopResult:
    """Fly ``controller`` on the nonlinear model.

    For ``duration`` s, sampling every ``dt`` s.

    Parameters
    ----------
    params : QuadParams
        The plant's parameters (the controller may have been designed on others).
    controller : Controller
        ``u = controller(t, x)`` (rad/s, within [omega_min, omega_max]), ``reset()``,
        ``last_step``. The controller owns its reference; this runner only logs and scores one.
    x0 : array_like, shape (12,) or (16,)
        Initial state (m, m/s, rad, rad/s). For a plant with motor states
        (``params.has_motor_states``) the 4 actual rotor speeds (rad/s) follow; a 12-state ``x0``
        starts them at the hover speed (:func:`quadx.model.initial_state`). The controller is
        called with the first ``controller.nx`` entries of the plant state (12 if it has no
        ``nx``): a seed-model controller sees the seed's 12 states of a 16-state plant.
    duration : float
        Flight time, s; N = round(duration / dt) steps.
    dt : float
        Sample time, s: the controller is called every ``dt`` and its command held (zero-order hold).
    reference : callable or array_like, optional
        ``reference(t) -> x_ref`` (12,) for the log and the metrics, or a fixed state. Default
        the controller's ``reference`` attribute if it has one, else hover at x0's position and yaw.
    plant_method : {"rk4", "euler", "cvodes"}
        The plant integrator (:func:`quadx.model.make_step`).
    substeps : int
        Integrator steps per sample (Euler, RK4).
    settle_tol_m : float
        Band for the settling time, m.
    reset : bool
        Call ``controller.reset()`` first.
    progress : bool
        Show a progress bar on stderr.
    plant : callable, optional
        ``plant(k, x, u) -> x_next``: a plant of the caller's over sample ``k`` (e.g. with wind or
        rotor noise, :func:`quadx.campaign.fly_disturbed`) in place of the model's step; the
        controller, the checks, the log and the metrics stay this runner's.

    Returns
    -------
    ClosedLoopResult
        With ``metrics`` filled. A plant that reaches the Euler singularity, flips over (tilt
        past 90 deg) or reaches a non-finite state ends the run early with ``diverged=True``
        (no exception).

    Raises
    ------
    ParameterError
        Bad arguments; a command of the wrong shape, non-finite or outside the rotor limits
        (the error names the step and the rotor).

    Examples
    --------
    >>> from quadx.sim import OpenLoop
    >>> p = QuadParams.preset("crazyflie")
    >>> res = run_closed_loop(p, OpenLoop(p), np.zeros(12), 1.0, 0.01)
    >>> res.metrics["final_position_error_m"] < 1e-12
    True
    """
    if not isinstance(params, QuadParams):
        raise ParameterError(f"params must be a QuadParams, got {type(params).__name__}")
    if plant_method not in METHODS:
        raise ParameterError(f"plant_method must be one of {METHODS}, got {plant_method!r}")
    for name in ("__call__", "reset"):
        if not callable(getattr(controller, name, None)):
            raise ParameterError(f"controller must implement quadx.sim.Controller (missing {name})")
    dt, duration = float(dt), float(duration)
    if not (math.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a positive finite sample time in s, got {dt!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ParameterError(f"duration must be a positive finite time in s, got {duration!r}")
    n = round(duration / dt)
    if n < 1:
        raise ParameterError(f"duration ({duration} s) must be at least one sample time dt ({dt} s)")
    x = initial_state(params, x0)
    nx_ctrl = int(getattr(controller, "nx", NX))
    if nx_ctrl > x.size:
        raise ParameterError(
            f"the controller needs {nx_ctrl} states but the plant has {x.size}: a controller designed with "
            "motor states cannot fly a plant without them"
        )
    ref = _reference_fn(reference, controller, x)
    if plant is None:
        step = plant_step(params, dt, plant_method, substeps)

        def plant(k: int, x: np.ndarray, u: np.ndarray) -> np.ndarray:
            return step(x, u)

    lo, hi = params.omega_min, params.omega_max
    slack = _LIMIT_RTOL * max(1.0, hi if math.isfinite(hi) else lo)

    t = np.arange(n + 1) * dt
    X = np.empty((n + 1, x.size))
    U = np.empty((n, NU))
    X_ref = np.empty((n + 1, NX))
    records: list[StepRecord] = []
    X[0] = x
    if reset:
        controller.reset()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, file=sys.stderr, desc="closed loop", unit="step", leave=False)
    diverged, message, k_end = False, "", n
    for k in range(n):
        X_ref[k] = _eval_reference(ref, t[k])
        u = np.asarray(controller(float(t[k]), X[k, :nx_ctrl].copy()), dtype=float)
        if u.shape != (NU,) or not np.isfinite(u).all():
            raise ParameterError(f"controller returned {u!r} at step {k} (t = {t[k]:g} s): need 4 finite rotor speeds")
        bad = (u < lo - slack) | (u > hi + slack)
        if bad.any():
            j = int(np.argmax(bad))
            raise ParameterError(
                f"controller commanded omega_{j + 1} = {u[j]:g} rad/s at step {k} (t = {t[k]:g} s), outside "
                f"[omega_min, omega_max] = [{lo:g}, {hi:g}]"
            )
        U[k] = u
        rec = getattr(controller, "last_step", None)
        records.append(rec.copy() if isinstance(rec, StepRecord) else StepRecord())
        x_next = np.asarray(plant(k, X[k], u), dtype=float).ravel()
        why = int(vehicle_lost(x_next))
        if why >= 0:
            diverged, k_end = True, k
            message = f"vehicle lost at t = {t[k + 1]:g} s ({LOST_REASONS[why]})"
            log.info(message)
            break
        X[k + 1] = x_next
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    if diverged:
        t, X, U, X_ref = t[: k_end + 1], X[: k_end + 1], U[:k_end], X_ref[: k_end + 1]
        records = records[:k_end]
    X_ref[-1] = _eval_reference(ref, t[-1])
    result = ClosedLoopResult(
        t=t, X=X, U=U, X_ref=X_ref, records=records, dt=dt, params=params, diverged=diverged, message=message
    )
    result.metrics = closed_loop_metrics(result, settle_tol_m=settle_tol_m)
    return result
