"""Nonlinear MPC with IPOPT: built once, warm-started, and surviving failed solves.

Each call solves the multiple-shooting NLP of :mod:`quadx.mpc._ocp` for the current state and
the reference sampled at ``t + j dt`` (j = 0..N), and returns the first rotor command. The
NLP and its two IPOPT solvers (cold, and warm with a tiny initial barrier parameter) are made
once in the constructor; a step only fills the parameter vector and calls the solver.

Warm start: the previous solution's states, inputs and *both* multiplier vectors (``lam_x``,
``lam_g``) are shifted by one interval; the first state is replaced by the measured one and
the new last state is the step model applied to the last one.

Failures (the rules of :class:`quadx.mpc._fallback.PlanFallback`, shared with the fast MPCs): a
solve that does not converge (or raises) falls back to the previous plan shifted
by the steps since it was made, then, once that plan is used up, to the fallback controller
(by default the LQR), else to hover; each fallback is recorded and counted, the run goes on.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from quadx.errors import ParameterError
from quadx.model import check_state
from quadx.mpc._fallback import PlanFallback, ensure_reference
from quadx.mpc._ocp import NZ, ShootingNLP, build_shooting_nlp
from quadx.mpc._references import check_reference, sample_reference
from quadx.mpc._settings import NMPCSettings, weight_matrix
from quadx.names import NX, STATE_INDEX
from quadx.params import QuadParams
from quadx.sim import Controller, StepRecord

__all__ = ["NMPC", "NMPCPrediction", "ipopt_options", "lqr_terminal_cost", "mpc_setup"]

#: IPOPT statuses after which the returned iterate is still a good place to continue from.
_RESUMABLE = frozenset({"Maximum_Iterations_Exceeded", "Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded"})

log = logging.getLogger(__name__)

_IPSI = STATE_INDEX["psi"]

#: IPOPT options of every solve, chosen for speed on this small problem that is scaled by
#: construction: no gradient-based NLP scaling (saves a Jacobian evaluation per solve), MUMPS's
#: own scaling and permutation off (0.3-0.5 ms per solve at this size), no forced
#: iterative-refinement step, no output and no banner.
_BASE_IPOPT: dict[str, Any] = {
    "print_level": 0,
    "sb": "yes",
    "linear_solver": "mumps",
    "nlp_scaling_method": "none",
    "mumps_permuting_scaling": 0,
    "mumps_scaling": 0,
    "min_refinement_steps": 0,
}

#: Added for warm-started solves: start from the given primal-dual point and barely push it off
#: the bounds (the multipliers are already consistent).
_WARM_IPOPT: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
}


def ipopt_options(settings: NMPCSettings, *, warm: bool) -> dict[str, Any]:
    """The IPOPT options of the cold (``warm=False``) or warm solver for ``settings``.

    Parameters
    ----------
    settings : NMPCSettings
        Tolerance, iteration and time limits, warm barrier parameter, extra options.
    warm : bool
        Options of the warm-started solver.
    """
    opts = dict(_BASE_IPOPT, tol=settings.tol, max_iter=settings.max_iter)
    if settings.max_wall_time_s is not None:
        opts["max_wall_time"] = settings.max_wall_time_s
    if warm:
        opts.update(_WARM_IPOPT, mu_init=settings.mu_init_warm)
    opts.update(settings.ipopt_options)
    return opts


def lqr_terminal_cost(params: QuadParams, settings: NMPCSettings) -> np.ndarray:
    """The discrete LQR Riccati matrix for the stage weights of ``settings`` at hover (12 x 12).

    Parameters
    ----------
    params : QuadParams
        The vehicle.
    settings : NMPCSettings
        Its ``Q``, ``R`` and ``dt`` are used (``control.dlqr`` on the zero-order-hold model).
    """
    from quadx.linearize import design_lqr

    return np.asarray(design_lqr(params, Q=settings.Q, R=settings.R, dt=settings.dt).S, dtype=float)


def mpc_setup(params, reference, settings, settings_cls: type, terminal_cost, fallback):
    """The checks and defaults every MPC controller's constructor shares.

    Parameters
    ----------
    params : QuadParams
        The prediction model's vehicle.
    reference : callable or None
        ``reference(t) -> x_ref`` (12,).
    settings : settings_cls or None
        The controller's settings (``None``: ``settings_cls()``).
    settings_cls : type
        The settings class (``NMPCSettings``, ``LinearMPCSettings``); it has ``Q``, ``R``, ``dt``, ``Q_e``.
    terminal_cost : array_like or None
        Terminal weight overriding ``settings.Q_e``; without either, :func:`lqr_terminal_cost`.
    fallback : Controller or None or "lqr"
        See :class:`quadx.mpc._fallback.PlanFallback`.

    Returns
    -------
    (settings, Q_e, PlanFallback)
    """
    if not isinstance(params, QuadParams):
        raise ParameterError(f"params must be a QuadParams, got {type(params).__name__}")
    settings = settings_cls() if settings is None else settings
    if not isinstance(settings, settings_cls):
        article = "an" if settings_cls.__name__[0] in "AEIOUN" else "a"
        raise ParameterError(f"settings must be {article} {settings_cls.__name__}, got {type(settings).__name__}")
    if reference is not None and not callable(reference):
        raise ParameterError("reference must be a callable t -> x_ref (12,)")
    if terminal_cost is not None:
        Q_e = weight_matrix(terminal_cost, NX, "Q_e", owner=settings_cls.__name__)
    elif settings.Q_e is not None:
        Q_e = settings.Q_e
    else:
        Q_e = lqr_terminal_cost(params, settings)
    plan_fallback = PlanFallback(params, fallback)
    if reference is not None:
        plan_fallback.bind(reference)
    return settings, Q_e, plan_fallback


@dataclass(frozen=True)
class NMPCPrediction:
    """The plan of the last successful solve.

    Attributes
    ----------
    t : numpy.ndarray, shape (N + 1,)
        Times of the predicted states, s.
    X : numpy.ndarray, shape (N + 1, 12)
        Predicted states (SI units).
    U : numpy.ndarray, shape (N, 4)
        Planned rotor speeds, rad/s.
    X_ref : numpy.ndarray, shape (N + 1, 12)
        The reference the plan tracked.
    """

    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    X_ref: np.ndarray


class NMPC:
    """Nonlinear MPC tracking a reference with IPOPT; a :class:`quadx.sim.Controller`.

    Parameters
    ----------
    params : QuadParams
        The prediction model's vehicle (the plant may differ).
    reference : callable, optional
        ``reference(t) -> x_ref`` (12,), ideally with ``sample(times)`` (see
        :mod:`quadx.mpc`). Default: hover where the first call finds the vehicle.
    settings : NMPCSettings, optional
        Horizon, weights, solver options; default the benchmark problem with an LQR terminal cost.
    terminal_cost : array_like, optional
        Terminal weight Q_e (12 x 12), overriding ``settings.Q_e``. Without either, the LQR
        Riccati matrix (:func:`lqr_terminal_cost`).
    fallback : Controller or None or "lqr"
        Used when a solve fails and the previous plan is used up. ``"lqr"`` (default): an
        :class:`quadx.linearize.LQRController` on the same reference; ``None``: hover speeds.

    Attributes
    ----------
    last_step : StepRecord
        Of the latest call: IPOPT status, success, iterations, solve time (s), fallback.
    n_solves, n_failures, n_fallbacks : int
        Counters since the last :meth:`reset`.
    solver : casadi.Function
        The warm-started IPOPT solver (an ``nlpsol`` Function), built once.

    Examples
    --------
    >>> import numpy as np
    >>> from quadx.mpc import NMPC, NMPCSettings, hover_reference
    >>> p = QuadParams.preset("crazyflie")
    >>> mpc = NMPC(p, hover_reference((0.0, 0.0, 1.0)), settings=NMPCSettings(N=10, compiled=False),
    ...            terminal_cost=np.eye(12), fallback=None)
    >>> x = np.zeros(12); x[2] = 1.0
    >>> u = mpc(0.0, x)
    >>> mpc.last_step.success, bool(np.allclose(u, p.omega_h, rtol=1e-4))
    (True, True)
    """

    def __init__(
        self,
        params: QuadParams,
        reference: Callable[[float], np.ndarray] | None = None,
        *,
        settings: NMPCSettings | None = None,
        terminal_cost=None,
        fallback: Controller | str | None = "lqr",
    ) -> None:
        settings, Q_e, self._fallback = mpc_setup(params, reference, settings, NMPCSettings, terminal_cost, fallback)
        self.params, self.settings, self.reference, self.Q_e = params, settings, reference, Q_e

        self.ocp: ShootingNLP = build_shooting_nlp(params, settings, Q_e)
        base = {"print_time": False, "calc_lam_p": False, "error_on_fail": False, **self.ocp.solver_functions}
        nlp = self.ocp.nlp
        self._cold = ca.nlpsol("nmpc_cold", "ipopt", nlp, {**base, "ipopt": ipopt_options(settings, warm=False)})
        self.solver = ca.nlpsol("nmpc", "ipopt", nlp, {**base, "ipopt": ipopt_options(settings, warm=True)})
        self._lbw, self._ubw = ca.DM(self.ocp.lbw), ca.DM(self.ocp.ubw)
        self._zero_g = ca.DM.zeros(self.ocp.n_g, 1)
        self._zero_w = ca.DM.zeros(self.ocp.n_w, 1)
        self._offsets = settings.dt * np.arange(settings.N + 1)
        self._u_lo, self._u_hi = params.omega_min, params.omega_max
        self.reset()

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget the previous plan (the next solve is cold) and zero the counters."""
        self._warm: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # where the next solve starts
        self._warm_age = 0
        self._prediction: tuple[np.ndarray, np.ndarray, np.ndarray] | NMPCPrediction | None = None
        self._checked_until = -np.inf  # the reference is known to be feasible up to this time, s
        self.n_solves = self.n_failures = self.n_fallbacks = 0
        self.last_step = StepRecord()
        self._fallback.reset()  # forgets the last converged plan

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """Rotor speeds (4,), rad/s, for state ``x`` (12,) at time ``t`` (s).

        Raises
        ------
        ParameterError
            A malformed state or reference.
        InfeasibleReferenceError
            The horizon's reference needs thrust outside the rotors' range.
        """
        t_call = time.perf_counter()
        t = float(t)
        x = check_state(x, name="x")
        ensure_reference(self, x)
        times = t + self._offsets
        X_ref = sample_reference(self.reference, times)
        # Yaw is an angle: move the reference by whole turns to within half a turn of the state.
        turns = np.round((x[_IPSI] - X_ref[0, _IPSI]) / (2 * np.pi))
        if turns:
            X_ref[:, _IPSI] += 2 * np.pi * turns
        if self.settings.check_reference:
            new = times[times > self._checked_until]  # a sliding horizon: check each time once
            if new.size:
                check_reference(self.reference, self.params, new)
                self._checked_until = float(new[-1])
        p = np.concatenate([x, X_ref.ravel()])

        warm = self._warm is not None and self.settings.warm_start
        if warm:
            w0, lam_x0, lam_g0 = self._shifted(x)
            solver = self.solver
        else:
            w0, lam_x0, lam_g0 = self._cold_guess(x), self._zero_w, self._zero_g
            solver = self._cold
        t_solve = time.perf_counter()
        try:
            # Positional call with DMs (nlpsol_in order: x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0):
            # 0.1-0.2 ms cheaper than keyword arguments with numpy arrays.
            res = solver.call([ca.DM(w0), ca.DM(p), self._lbw, self._ubw, self._zero_g, self._zero_g,
                               ca.DM(lam_x0), ca.DM(lam_g0)])  # fmt: skip
            sol = {"x": res[0], "lam_x": res[3], "lam_g": res[4]}
            stats = solver.stats()
            status, success, iterations = str(stats["return_status"]), bool(stats["success"]), stats["iter_count"]
        except RuntimeError as exc:  # an evaluation error inside IPOPT
            sol, status, success, iterations = None, f"error: {exc}".splitlines()[0], False, 0
        solve_s = time.perf_counter() - t_solve
        self.n_solves += 1

        fallback = None
        iterate = self._iterate(sol)
        if success and iterate is not None:
            self._warm, self._warm_age = iterate, 0
            self._prediction = (iterate[0], times, X_ref)  # made into an NMPCPrediction on demand
            U = self._inputs(iterate[0])
            self._fallback.store(U)
            u = U[0]
        else:
            success = False
            self.n_failures += 1
            self.n_fallbacks += 1
            u, fallback = self._fallback(t, x)
            if iterate is not None and status in _RESUMABLE:
                # Not converged but still a sound point: the next solve continues from it.
                self._warm, self._warm_age = iterate, 0
            elif self._warm is not None:
                self._warm_age += 1
                if self._warm_age >= self.settings.N - 1:
                    self._warm = None
        u_clipped = np.clip(u, self._u_lo, self._u_hi)
        tol = 1e-6 * max(1.0, self.ocp.omega_h)
        saturated = bool(np.any(u_clipped <= self._u_lo + tol) or np.any(u_clipped >= self._u_hi - tol))
        self.last_step = StepRecord(
            status=status,
            success=success,
            iterations=int(iterations),
            solve_s=solve_s,
            fallback=fallback,
            saturated=saturated,
            extra={"warm": warm, "call_s": time.perf_counter() - t_call},
        )
        if not success:
            log.info("NMPC solve at t = %g s: %s; fallback %s", t, status, fallback)
        return u_clipped

    # ------------------------------------------------------------------ results
    @property
    def fallback(self) -> Controller | str | None:
        """The fallback controller (``"lqr"`` until the reference is known; ``None``: hover)."""
        return self._fallback.controller

    @property
    def prediction(self) -> NMPCPrediction | None:
        """The plan of the last successful solve (``None`` before the first)."""
        if isinstance(self._prediction, tuple):
            self._prediction = self._make_prediction(*self._prediction)
        return self._prediction

    # ------------------------------------------------------------------ internals
    def _inputs(self, w: np.ndarray) -> np.ndarray:
        """The planned rotor speeds (N, 4), rad/s, in a decision vector."""
        V = w[: self.settings.N * NZ].reshape(self.settings.N, NZ)[:, NX:]
        return self.ocp.omega_h + self.ocp.u_scale * V

    def _cold_guess(self, x: np.ndarray) -> np.ndarray:
        N = self.settings.N
        w = np.zeros(N * NZ + NX)
        xs = x / self.ocp.x_scale
        for k in range(N + 1):
            w[k * NZ : k * NZ + NX] = xs
        return w

    @staticmethod
    def _iterate(sol) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The primal-dual point IPOPT returned, or None if there is none or it is not finite."""
        if sol is None:
            return None
        out = tuple(np.asarray(sol[k], dtype=float).ravel() for k in ("x", "lam_x", "lam_g"))
        return out if all(np.isfinite(a).all() for a in out) else None

    def _shifted(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The warm-start point shifted by its age + 1 intervals, primal and dual."""
        w, lam_x, lam_g = self._warm
        N, m = self.settings.N, self._warm_age + 1
        cut = m * NZ
        last_v = w[(N - 1) * NZ + NX : N * NZ]
        x_last = w[N * NZ :]
        tail_w, tail_lx = [], []
        lx_last_v = lam_x[(N - 1) * NZ + NX : N * NZ]
        for _ in range(m):
            x_last = np.asarray(self.ocp.shoot(x_last, last_v), dtype=float).ravel()
            tail_w += [last_v, x_last]
            tail_lx += [lx_last_v, lam_x[N * NZ :]]
        w_new = np.concatenate([w[cut:], *tail_w])
        lx_new = np.concatenate([lam_x[cut:], *tail_lx])
        lg_new = np.concatenate([lam_g[m * NX :], np.tile(lam_g[-NX:], m)])
        w_new[:NX] = x / self.ocp.x_scale
        return w_new, lx_new, lg_new

    def _make_prediction(self, w: np.ndarray, times: np.ndarray, X_ref: np.ndarray) -> NMPCPrediction:
        N = self.settings.N
        X = np.vstack([w[k * NZ : k * NZ + NX] for k in range(N)] + [w[N * NZ :]]) * self.ocp.x_scale
        U = self._inputs(w)
        return NMPCPrediction(t=times, X=X, U=U, X_ref=X_ref)
