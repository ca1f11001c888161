"""Linear check of an LQR against motor lag: the closed loop's eigenvalues as tau_m grows.

The plant is the vehicle's full model linearised at hover (16 states with motor lag: the seed's
12 and the actual rotor speeds, the commanded speeds as inputs); the controller is the LQR
designed on the seed model (12 states, its gain acting on the first 12) or on the full model with
the same ``tau_m`` (the motor-aware LQR, 16 states), sampled every ``dt`` with a zero-order hold
as :func:`quadx.sim.run_closed_loop` flies it:

    x_{k+1} = (A_d - B_d K) x_k       (A_d, B_d: the plant's zero-order-hold model at dt)

or, with ``dt = None``, the continuous loop dx/dt = (A - B K) x. The loop is stable when every
eigenvalue is inside the unit disc (or in the open left half-plane). :func:`motor_lag_radius`
gives the spectral radius (largest real part), :func:`motor_lag_limit` the smallest ``tau_m``
at which the loop loses stability (bisection). Rotor saturation and the nonlinear terms are
not in this check; a campaign over ``vehicle.tau_m`` (``examples/campaigns/lqr-motor-lag.toml``)
flies the same question on the nonlinear plant.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal

import numpy as np

from quadx.errors import ParameterError
from quadx.params import QuadParams

__all__ = ["Design", "motor_lag_limit", "motor_lag_radius"]

#: ``"lqr"``: the continuous design (sampled at dt); ``"dlqr"``: the design at dt (zero-order hold).
Design = Literal["lqr", "dlqr"]


def _gain(params: QuadParams, tau_m: float, controller_model: str, design: Design, dt: float | None) -> np.ndarray:
    from quadx.linearize import design_lqr

    if controller_model not in ("seed", "full"):
        raise ParameterError(f"controller_model must be 'seed' or 'full', got {controller_model!r}")
    if design not in ("lqr", "dlqr"):
        raise ParameterError(f"design must be 'lqr' or 'dlqr', got {design!r}")
    if design == "dlqr" and dt is None:
        raise ParameterError("design = 'dlqr' needs the sample time dt")
    model = params.with_(tau_m=tau_m).full() if controller_model == "full" else params.seed()
    return design_lqr(model, dt=dt if design == "dlqr" else None).K


def motor_lag_radius(
    params: QuadParams,
    tau_m: float | Iterable[float],
    *,
    dt: float | None,
    controller_model: str = "seed",
    design: Design = "lqr",
) -> float | np.ndarray:
    """The LQR loop's spectral radius on a plant with motor lag.

    Largest ``|eigenvalue|`` of A_d - B_d K (dimensionless; stable below 1), or with ``dt = None``
    the largest real part of A - B K (1/s; stable below 0).

    Parameters
    ----------
    params : QuadParams
        The vehicle; its physical terms (drag) are on in the plant, its ``tau_m`` replaced.
    tau_m : float or iterable of float
        Motor time constant(s) of the plant, s (> 0).
    dt : float or None
        Controller sample time, s; None: the continuous loop.
    controller_model : {"seed", "full"}
        The seed LQR, or the motor-aware LQR designed on the plant's own model.
    design : {"lqr", "dlqr"}
        The continuous design or the design at ``dt``.

    Returns
    -------
    float or numpy.ndarray
        One value per ``tau_m``.

    Examples
    --------
    >>> p = QuadParams.preset("crazyflie")
    >>> bool(motor_lag_radius(p, 0.072, dt=0.01) > 1.0)  # the seed LQR at 100 Hz: unstable
    True
    >>> bool(motor_lag_radius(p, 0.072, dt=0.01, controller_model="full") < 1.0)
    True
    """
    from quadx.linearize import linearize

    taus = np.atleast_1d(np.asarray(tau_m, dtype=float))
    if not (np.isfinite(taus).all() and (taus > 0).all()):
        raise ParameterError(f"tau_m must be positive and finite (s), got {taus.tolist()}")
    if dt is not None and not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be positive (s) or None, got {dt!r}")
    out = np.empty(taus.size)
    for i, tau in enumerate(taus):
        plant = params.with_(tau_m=float(tau)).full()
        lin = linearize(plant)
        n = lin.A.shape[0]
        K = np.zeros((4, n))
        gain = _gain(params, float(tau), controller_model, design, dt)
        K[:, : gain.shape[1]] = gain
        if dt is None:
            out[i] = np.linalg.eigvals(lin.A - lin.B @ K).real.max()
        else:
            sys = lin.state_space(dt)
            out[i] = np.abs(np.linalg.eigvals(np.asarray(sys.A) - np.asarray(sys.B) @ K)).max()
    return float(out[0]) if np.ndim(tau_m) == 0 else out


def motor_lag_limit(
    params: QuadParams,
    *,
    dt: float | None,
    controller_model: str = "seed",
    design: Design = "lqr",
    tau_max: float = 0.5,
    tol: float = 1e-4,
) -> float:
    """The smallest tau_m at which the LQR loop is unstable, s.

    Bisection on :func:`motor_lag_radius` between 1 ms and ``tau_max``.

    Parameters
    ----------
    params : QuadParams
        The vehicle (its drag terms on in the plant).
    dt : float or None
        Controller sample time, s; None: the continuous loop.
    controller_model : {"seed", "full"}
        The seed LQR or the motor-aware LQR.
    design : {"lqr", "dlqr"}
        The continuous design or the design at ``dt``.
    tau_max : float
        Upper end of the search, s.
    tol : float
        Width of the final bracket, s.

    Returns
    -------
    float
        The limit, s; ``inf`` when the loop is still stable at ``tau_max``.

    Raises
    ------
    ParameterError
        The loop is unstable already at 1 ms, or a bad argument.
    """
    bound = 0.0 if dt is None else 1.0

    def unstable(tau: float) -> bool:
        return motor_lag_radius(params, tau, dt=dt, controller_model=controller_model, design=design) >= bound

    lo, hi = 1e-3, float(tau_max)
    if unstable(lo):
        raise ParameterError(f"the loop is unstable already at tau_m = {lo:g} s")
    if not unstable(hi):
        return float("inf")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return 0.5 * (lo + hi)
