"""Nonlinear MPC with IPOPT: built once, warm-started, and surviving failed solves.

Each call solves the multiple-shooting NLP of :mod:`quadx.mpc._ocp` for the current state and
the reference sampled at ``t + j dt`` (j = 0..N), and returns the first rotor command. The
NLP and its two IPOPT solvers (cold, and warm with a tiny initial barrier parameter) are made
once in the constructor; a step only fills the parameter vector and calls the solver.

Warm start: the previous solution's states, inputs and *both* multiplier vectors (``lam_x``,
``lam_g``) are shifted by one interval; the first state is replaced by the measured one and
the new last state is the step model applied to the last one.

The step around the solve (reference window, yaw, feasibility check, fallback chain, clipping,
record) is :class:`quadx.mpc._step.MPCStep`'s, shared with the RTI and the linear MPC. A solve
that does not converge (or raises) falls back to the previous plan shifted by the steps since it
was made, then to the fallback controller (by default the LQR), else to hover; each fallback is
recorded and counted, the run goes on.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from quadx.mpc._ocp import ShootingNLP, build_shooting_nlp
from quadx.mpc._settings import NMPCSettings
from quadx.mpc._step import ShootingStep, SolveOutcome, shooting_cold_guess, shooting_inputs

__all__ = ["NMPC", "ipopt_options"]

#: IPOPT statuses after which the returned iterate is still a good place to continue from.
_RESUMABLE = frozenset({"Maximum_Iterations_Exceeded", "Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded"})

#: IPOPT options of every solve, chosen for speed on this small problem that is scaled by
#: construction: no gradient-based NLP scaling (saves a Jacobian evaluation per solve), MUMPS's
#: own scaling and permutation off (slower than useful at this size), no forced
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
    """The IPOPT options of the cold or warm solver.

    For ``settings``; cold with ``warm=False``.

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


class NMPC(ShootingStep):
    """Nonlinear MPC tracking a reference with IPOPT.

    A :class:`quadx.sim.Controller`.

    Parameters
    ----------
    params : QuadParams
        The prediction model's vehicle (the plant may differ): with motor states
        (``params.full()`` of a preset with ``tau_m > 0``) the NLP is built on the 16-state model
        and the controller is called with the 16-state x (see :class:`quadx.mpc._step.MPCStep`).
    reference : Reference or callable, optional
        What to track (:class:`quadx.reference.Reference`, or a callable ``t -> x_ref`` (12,)).
        Default: hover where the first call finds the vehicle.
    settings : NMPCSettings, optional
        Horizon, weights, solver options; default task B's problem with an LQR terminal cost.
    terminal_cost : array_like, optional
        Terminal weight Q_e (12 x 12, or 16 x 16 with motor states), overriding
        ``settings.Q_e``. Without either, the LQR Riccati matrix
        (:func:`quadx.mpc.lqr_terminal_cost`, of the 16-state linearisation with motor states).
    fallback : Controller or None or "lqr"
        Used when a solve fails and the previous plan is used up. ``"lqr"`` (default): an
        :class:`quadx.linearize.LQRController` on the same reference; ``None``: hover speeds.

    Attributes
    ----------
    last_step : StepRecord
        Of the latest call: IPOPT status, success, iterations, ``solve_s`` (the IPOPT call, s),
        fallback; ``extra`` has ``warm`` (whether the solve was warm-started) and ``call_s``.
    n_solves, n_failures, n_fallbacks : int
        Counters since the last :meth:`reset`.
    solver : casadi.Function
        The warm-started IPOPT solver (an ``nlpsol`` Function), built once.
    ocp : ShootingNLP
        The multiple-shooting NLP.

    Examples
    --------
    >>> import numpy as np
    >>> from quadx.mpc import NMPC, NMPCSettings, hover_reference
    >>> from quadx import QuadParams
    >>> p = QuadParams.preset("crazyflie")
    >>> mpc = NMPC(p, hover_reference((0.0, 0.0, 1.0)), settings=NMPCSettings(N=10, compiled=False),
    ...            terminal_cost=np.eye(12), fallback=None)
    >>> x = np.zeros(12); x[2] = 1.0
    >>> u = mpc(0.0, x)  # the first solve starts cold, the next ones from the shifted plan
    >>> u = mpc(0.05, x)
    >>> mpc.last_step.success, mpc.last_step.extra["warm"], bool(np.allclose(u, p.omega_h, rtol=1e-4))
    (True, True, True)
    """

    _label = "NMPC"
    _settings_class = NMPCSettings
    settings: NMPCSettings

    def _build(self) -> None:
        settings = self.settings
        self.ocp: ShootingNLP = build_shooting_nlp(self.params, settings, self.Q_e)
        base = {"print_time": False, "calc_lam_p": False, "error_on_fail": False, **self.ocp.solver_functions}
        nlp = self.ocp.nlp
        self._cold = ca.nlpsol("nmpc_cold", "ipopt", nlp, {**base, "ipopt": ipopt_options(settings, warm=False)})
        self.solver = ca.nlpsol("nmpc", "ipopt", nlp, {**base, "ipopt": ipopt_options(settings, warm=True)})
        self._lbw, self._ubw = ca.DM(self.ocp.lbw), ca.DM(self.ocp.ubw)
        self._zero_g = ca.DM.zeros(self.ocp.n_g, 1)
        self._zero_w = ca.DM.zeros(self.ocp.n_w, 1)

    def reset(self) -> None:
        """Forget the previous plan and zero the counters.

        The next solve is cold.
        """
        super().reset()
        self._warm: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # where the next solve starts
        self._warm_age = 0

    # ------------------------------------------------------------------ the solve
    def _solve(self, t: float, x: np.ndarray, X_ref: np.ndarray) -> SolveOutcome:
        p = np.concatenate([x, X_ref.ravel()])
        warm = self._warm is not None and self.settings.warm_start
        if warm:
            w0, lam_x0, lam_g0 = self._shifted(x)
            solver = self.solver
        else:
            w0 = shooting_cold_guess(self.ocp, self.settings.N, x, np.zeros(self.ocp.n_w))
            lam_x0, lam_g0 = self._zero_w, self._zero_g
            solver = self._cold
        t_solve = time.perf_counter()
        try:
            # Positional call with DMs (nlpsol_in order: x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0):
            # cheaper than keyword arguments with numpy arrays.
            res = solver.call([ca.DM(w0), ca.DM(p), self._lbw, self._ubw, self._zero_g, self._zero_g,
                               ca.DM(lam_x0), ca.DM(lam_g0)])  # fmt: skip
            sol = (res[0], res[3], res[4])
            stats = solver.stats()
            status, success, iterations = str(stats["return_status"]), bool(stats["success"]), stats["iter_count"]
        except RuntimeError as exc:  # an evaluation error inside IPOPT
            sol, status, success, iterations = None, f"error: {exc}".splitlines()[0], False, 0
        solve_s = time.perf_counter() - t_solve
        iterate = self._iterate(sol)
        extra = {"warm": warm}
        if success and iterate is not None:
            self._warm, self._warm_age = iterate, 0
            w = iterate[0]
            U = shooting_inputs(self.ocp, self.settings.N, w)
            return SolveOutcome(True, status, iterations, solve_s, U, w, extra)
        if iterate is not None and status in _RESUMABLE:
            # Not converged but still a sound point: the next solve continues from it.
            self._warm, self._warm_age = iterate, 0
        elif self._warm is not None:
            self._warm_age += 1
            if self._warm_age >= self.settings.N - 1:
                self._warm = None
        return SolveOutcome(False, status, iterations, solve_s, extra=extra)

    @staticmethod
    def _iterate(sol) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The primal-dual point IPOPT returned, or None if there is none or it is not finite."""
        if sol is None:
            return None
        out = tuple(np.asarray(a, dtype=float).ravel() for a in sol)
        return out if all(np.isfinite(a).all() for a in out) else None

    def _shifted(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The warm-start point shifted by its age + 1 intervals, primal and dual."""
        w, lam_x, lam_g = self._warm
        N, m = self.settings.N, self._warm_age + 1
        nx, nz = self.ocp.nx, self.ocp.nz
        cut = m * nz
        last_v = w[(N - 1) * nz + nx : N * nz]
        x_last = w[N * nz :]
        tail_w, tail_lx = [], []
        lx_last_v = lam_x[(N - 1) * nz + nx : N * nz]
        for _ in range(m):
            x_last = np.asarray(self.ocp.shoot(x_last, last_v), dtype=float).ravel()
            tail_w += [last_v, x_last]
            tail_lx += [lx_last_v, lam_x[N * nz :]]
        w_new = np.concatenate([w[cut:], *tail_w])
        lx_new = np.concatenate([lam_x[cut:], *tail_lx])
        lg_new = np.concatenate([lam_g[m * nx :], np.tile(lam_g[-nx:], m)])
        w_new[:nx] = x / self.ocp.x_scale
        return w_new, lx_new, lg_new
