"""The campaign's plant: perturbed parameters, a spread initial state, wind and rotor-speed noise.

The controller keeps the nominal model; only the plant is changed here. With no disturbance the
run is flown by :func:`quadx.sim.run_closed_loop` on the perturbed parameters, exactly as
``quadx simulate`` would. With wind or rotor noise the plant's step is the model's own
integrator step composed over an augmented right-hand side

    xdot = f(x, u, p) + [0, 0, 0, F_wind / m, 0, ..., 0]

(``f`` is :attr:`quadx.model.QuadModel.f`; ``F_wind`` is an inertial force in N, held over each
sample) and the rotors turn at ``clip(u + noise, omega_min, omega_max)`` instead of the command
``u``. The gust is a first-order Gauss-Markov process per axis, w_{k+1} = a w_k +
sqrt(1 - a^2) sigma e_k with a = exp(-dt / tau), started from its stationary law.

A plant with physical terms (``plant_model = "full"``) is the model of :mod:`quadx.model._full`
with those terms (16 states with motor lag); a wind *velocity* then acts through its drag terms
(the model's own wind input), beside any wind force.

What it ignores: a wind force acts on the centre of mass only (no torque, no effect on rotor
thrust); rotor noise is white per sample (on the command: with motor lag the motors filter it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from quadx.errors import ParameterError
from quadx.model import Method, build_model, make_step
from quadx.names import FULL_PARAM_INDEX, NP, NU, NX, PARAM_INDEX, STATE_INDEX
from quadx.params import QuadParams
from quadx.sim import ClosedLoopResult, Controller, run_closed_loop

__all__ = ["Disturbance", "fly_disturbed", "perturb_params", "spread_state", "wind_step"]

_IM = PARAM_INDEX["m"]
_ITHETA = STATE_INDEX["theta"]


def _draw(rng: np.random.Generator, size: float, distribution: str, n: int = 1) -> np.ndarray:
    if distribution == "normal":
        return size * rng.standard_normal(n)
    return size * rng.uniform(-1.0, 1.0, n)


def perturb_params(
    params: QuadParams, perturbation: Mapping[str, Any], rng: np.random.Generator
) -> tuple[QuadParams, dict[str, float]]:
    """The plant's parameters, perturbed.

    Each listed field scaled by (1 + d), d drawn from ``rng``.

    Parameters
    ----------
    params : QuadParams
        The nominal vehicle.
    perturbation : mapping
        ``distribution`` (``"uniform"``: d in [-s, s]; ``"normal"``: d ~ N(0, s^2)) and relative
        sizes ``s`` by field name (e.g. ``{"m": 0.2, "c_T": 0.1}``); fields are drawn in
        :data:`quadx.campaign.PERTURBABLE` order.
    rng : numpy.random.Generator
        The run's generator.

    Returns
    -------
    tuple
        The perturbed :class:`QuadParams` (validated again, so a non-positive draw raises) and
        the factors ``1 + d`` by field.
    """
    from quadx.campaign._spec import PERTURBABLE

    dist = perturbation.get("distribution", "uniform")
    factors = {}
    for name in PERTURBABLE:
        size = float(perturbation.get(name, 0.0))
        if size > 0:
            factors[name] = 1.0 + float(_draw(rng, size, dist)[0])
    plant = params.with_(**{k: getattr(params, k) * f for k, f in factors.items()}) if factors else params
    return plant, factors


def spread_state(x0, spread: Mapping[str, float], rng: np.random.Generator) -> np.ndarray:
    """``x0`` plus uniform offsets per component.

    Position +-``position_m`` (m), velocity +-``velocity_m_s`` (m/s), Euler angles
    +-``angles_deg`` (deg), body rates +-``rates_rad_s`` (rad/s).

    Parameters
    ----------
    x0 : array_like, shape (12,)
        The nominal initial state.
    spread : mapping
        Half-widths by name (missing ones are 0).
    rng : numpy.random.Generator
        The run's generator (12 uniform draws are always taken, so later draws do not depend on
        which spreads are set).
    """
    x = np.array(x0, dtype=float)
    half = np.repeat(
        [
            spread.get("position_m", 0.0),
            spread.get("velocity_m_s", 0.0),
            math.radians(spread.get("angles_deg", 0.0)),
            spread.get("rates_rad_s", 0.0),
        ],
        3,
    )
    return x + half * rng.uniform(-1.0, 1.0, NX)


@dataclass(frozen=True)
class Disturbance:
    """Plant-side disturbances, all off by default.

    Attributes
    ----------
    wind_force_N : tuple of float
        Constant inertial force on the centre of mass [F_x, F_y, F_z], N.
    gust_std_N : float
        Standard deviation of the gust force per axis, N (0: no gust).
    gust_time_constant_s : float
        Correlation time of the gust, s.
    rotor_noise_std_rad_s : float
        Standard deviation of white noise added to each rotor's commanded speed, rad/s.
    wind_velocity_m_s : tuple of float
        Constant inertial wind velocity [w_x, w_y, w_z], m/s, acting through the plant model's
        drag terms (a plant with physical terms only).
    """

    wind_force_N: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_N: float = 0.0
    gust_time_constant_s: float = 1.0
    rotor_noise_std_rad_s: float = 0.0
    wind_velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any]) -> Disturbance:
        """From a spec's ``[disturbance]`` table.

        Parameters
        ----------
        table : mapping
            The table's keys, named as the fields (missing ones keep their defaults).
        """
        return cls(
            wind_force_N=tuple(float(v) for v in table.get("wind_force_N", (0.0, 0.0, 0.0))),
            gust_std_N=float(table.get("gust_std_N", 0.0)),
            gust_time_constant_s=float(table.get("gust_time_constant_s", 1.0)),
            rotor_noise_std_rad_s=float(table.get("rotor_noise_std_rad_s", 0.0)),
            wind_velocity_m_s=tuple(float(v) for v in table.get("wind_velocity_m_s", (0.0, 0.0, 0.0))),
        )

    @property
    def active(self) -> bool:
        """Whether any disturbance is on."""
        return (
            any(self.wind_force_N)
            or self.gust_std_N > 0
            or self.rotor_noise_std_rad_s > 0
            or any(self.wind_velocity_m_s)
        )

    def wind_sequence(self, n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
        """Wind force held over each of ``n`` samples, N, shape (n, 3).

        Parameters
        ----------
        n : int
            Number of samples.
        dt : float
            Sample time, s (the gusts' correlation over one sample).
        rng : numpy.random.Generator
            The run's generator, for the gusts.
        """
        F = np.tile(np.asarray(self.wind_force_N, dtype=float), (n, 1))
        if self.gust_std_N > 0:
            a = math.exp(-dt / self.gust_time_constant_s)
            e = rng.standard_normal((n, 3))
            w = np.empty((n, 3))
            w[0] = self.gust_std_N * e[0]
            b = math.sqrt(1.0 - a * a) * self.gust_std_N
            for k in range(1, n):
                w[k] = a * w[k - 1] + b * e[k]
            F += w
        return F


@lru_cache(maxsize=16)
def _wind_rhs(f: ca.Function) -> ca.Function:
    nx, n_p = f.sparsity_in(0).numel(), f.sparsity_in(2).numel()
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", NU)
    pw = ca.SX.sym("p", n_p + 3)  # [p; F_wind]
    p = pw[0:n_p]
    push = ca.vertcat(ca.SX.zeros(3), pw[n_p : n_p + 3] / p[_IM], ca.SX.zeros(nx - 6))
    return ca.Function("f_wind", [x, u, pw], [f(x, u, p) + push], ["x", "u", "p"], ["xdot"])


@lru_cache(maxsize=32)
def wind_step(
    params: QuadParams,
    dt: float,
    method: Method = "rk4",
    substeps: int = 1,
    wind_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> ca.Function:
    """The plant's ``step(x, u, F_wind) -> x_next`` over ``dt`` (s) with an external force (N).

    The model's integrator step (:func:`quadx.model.make_step`) of ``f(x, u, p)`` plus the force
    over the mass, with ``params`` folded in. The state is the model's: 12, or 16 with motor
    states (``params.has_motor_states``).

    Parameters
    ----------
    params : QuadParams
        The plant's parameters.
    dt : float
        Sample time, s.
    method : {"rk4", "euler", "cvodes"}
        Integrator.
    substeps : int
        Integrator steps per sample.
    wind_velocity : tuple of float
        Constant inertial wind velocity, m/s (z up), acting through the model's drag terms; only
        a model with physical terms has them (``params.has_physical_terms``).

    Raises
    ------
    ParameterError
        A non-zero ``wind_velocity`` for a model without physical terms.
    """
    model = build_model(params)
    p = np.array(model.p, dtype=float).ravel()
    if any(wind_velocity):
        if p.size == NP:
            raise ParameterError(
                "a wind velocity acts through the drag terms, which the seed model has none of; "
                "fly the full model (plant_model = 'full') or give a wind force"
            )
        p[FULL_PARAM_INDEX["wind_x"] : FULL_PARAM_INDEX["wind_z"] + 1] = wind_velocity
    step = make_step(_wind_rhs(model.f), dt, method, substeps)
    nx = model.f.sparsity_in(0).numel()
    sym = ca.MX if step.is_a("MXFunction") else ca.SX
    x, u, F = sym.sym("x", nx), sym.sym("u", NU), sym.sym("F_wind", 3)
    x_next = step(x, u, ca.vertcat(p, F))
    return ca.Function("plant_wind", [x, u, F], [x_next], ["x", "u", "F_wind"], ["x_next"])


def fly_disturbed(
    params: QuadParams,
    controller: Controller,
    x0,
    n_steps: int,
    dt: float,
    *,
    reference: Callable[[float], np.ndarray],
    disturbance: Disturbance,
    rng: np.random.Generator,
    plant_method: Method = "rk4",
    substeps: int = 1,
) -> ClosedLoopResult:
    """Fly ``controller`` on the disturbed plant.

    For ``n_steps`` samples of ``dt`` s.

    :func:`quadx.sim.run_closed_loop` with a plant of its own: wind and rotor noise act on the
    plant side (the controller sees the true state, its command is held over the sample); ``U``
    logs the commands, the metrics are :func:`quadx.sim.closed_loop_metrics`.

    Parameters
    ----------
    params : QuadParams
        The plant's parameters.
    controller : Controller
        ``u = controller(t, x)``.
    x0 : array_like, shape (12,) or (16,)
        Initial state; with motor states in the plant and 12 values, the rotors start at the
        hover speed (as in :func:`quadx.sim.run_closed_loop`).
    n_steps : int
        Number of samples.
    dt : float
        Sample time, s.
    reference : callable
        ``reference(t) -> x_ref`` (12,), for the log and the metrics.
    disturbance : Disturbance
        Wind and rotor noise.
    rng : numpy.random.Generator
        Draws the gust and the rotor noise.
    plant_method : {"rk4", "euler", "cvodes"}
        Integrator.
    substeps : int
        Integrator steps per sample.
    """
    step = wind_step(params, float(dt), plant_method, substeps, disturbance.wind_velocity_m_s)
    wind = disturbance.wind_sequence(n_steps, dt, rng)
    noise = disturbance.rotor_noise_std_rad_s * rng.standard_normal((n_steps, NU))
    lo, hi = params.omega_min, params.omega_max

    def plant(k: int, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return step(x, np.clip(u + noise[k], lo, hi), wind[k])

    return run_closed_loop(params, controller, x0, n_steps * dt, dt, reference=reference, plant=plant)
