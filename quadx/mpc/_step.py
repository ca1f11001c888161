"""The control step every MPC shares; each controller supplies only its solve.

:class:`MPCStep` is the template of ``u = controller(t, x)`` for :class:`quadx.mpc.NMPC`,
:class:`quadx.mpc.RTI` and :class:`quadx.mpc.LinearMPC`:

1. check the state; without a reference, hover where the vehicle is (and bind the fallback);
2. the reference window: the horizon's reference sampled once, at ``t + j dt`` (j = 0..N), by
   :func:`quadx.reference.reference_window` (a trajectory: one compiled evaluation into arrays
   the controller holds; any other reference: its ``evaluate``); its yaw moved by whole turns
   to within half a turn of the vehicle's (so a heading of +179 deg seen from -179 deg is 2 deg
   away, not 358); the times the window reaches for the first time checked for thrust
   (:class:`quadx.reference.ThrustCheck`; each time once, as the horizon slides);
3. the controller's solve (:meth:`MPCStep._solve`, returning a :class:`SolveOutcome`);
4. the fallback chain after a failed solve (:class:`quadx.mpc._fallback.PlanFallback`: the
   previous plan shifted, then the fallback controller, then hover), counted;
5. the command clipped to [omega_min, omega_max] and the :class:`quadx.sim.StepRecord`.

The plan of the last successful solve is kept as the solve returned it (with the window's
arrays, held) and unpacked into an :class:`MPCPrediction` (copies) only when
:attr:`MPCStep.prediction` is read.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from quadx.compile_cache import maybe_compile
from quadx.errors import ParameterError
from quadx.model import THETA_LIMIT, build_model, check_state
from quadx.mpc._fallback import PlanFallback
from quadx.mpc._ocp import ShootingNLP
from quadx.mpc._settings import MPCSettings, weight_matrix
from quadx.names import NU, NX, STATE_INDEX
from quadx.params import QuadParams
from quadx.reference import Reference, ReferenceWindow, ThrustCheck, as_reference, hover_reference, reference_window
from quadx.sim import Controller, StepRecord

__all__ = [
    "MPCPrediction",
    "MPCStep",
    "ShootingReadout",
    "ShootingStep",
    "SolveOutcome",
    "all_finite",
    "lqr_terminal_cost",
    "pad_state_weight",
]

log = logging.getLogger(__name__)

_IPSI = STATE_INDEX["psi"]
_ITHETA = STATE_INDEX["theta"]
_FLOAT64, _STRIDES = np.dtype(np.float64), (np.dtype(np.float64).itemsize,)
_TWO_PI = 2.0 * math.pi
#: A time within this much (s) after the last checked one counts as checked (float rounding of t + j dt).
_CHECKED_SLACK_S = 1e-9
#: Whether a trajectory's window runs compiled C, for controllers without a ``compiled`` setting.
_WINDOW_COMPILED = "auto"
#: A rotor speed within this fraction of omega_h of a limit is at the limit (StepRecord.at_limit).
_AT_LIMIT_RTOL = 1e-6


@dataclass(frozen=True)
class MPCPrediction:
    """The plan of an MPC's last successful solve.

    Attributes
    ----------
    t : numpy.ndarray, shape (N + 1,)
        Times of the predicted states, s.
    X : numpy.ndarray, shape (N + 1, nx)
        Predicted states (SI units); ``X[0]`` is the state the solve started from. nx = 12, or
        16 for a prediction model with motor states (the actual rotor speeds last, rad/s).
    U : numpy.ndarray, shape (N, 4)
        Planned rotor speeds, rad/s.
    X_ref : numpy.ndarray, shape (N + 1, 12)
        The reference the plan tracked (its yaw moved by whole turns next to the vehicle's).
    """

    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    X_ref: np.ndarray


class SolveOutcome:
    """What a controller's solve hands back to the step template.

    Parameters
    ----------
    success : bool
        Whether the solve converged with a finite solution.
    status : str
        The solver's status.
    iterations : int
        Solver iterations.
    solve_s : float
        Wall time of the solver work, s (:attr:`quadx.sim.StepRecord.solve_s`).
    U : numpy.ndarray or None
        Planned rotor speeds (N, 4), rad/s, when ``success``.
    plan : object
        What :meth:`MPCStep._unpack` turns into the predicted states (kept, not copied).
    extra : dict
        Controller-specific figures for :attr:`quadx.sim.StepRecord.extra`; the step adds
        ``window_s`` (from the call's start to the reference window ready: the state check, the
        window, its thrust check and yaw, s), ``checks_s`` (the state check and the thrust
        check within it, s) and ``call_s`` (the whole call, s).
    """

    __slots__ = ("U", "extra", "iterations", "plan", "solve_s", "status", "success")

    def __init__(
        self,
        success: bool,
        status: str,
        iterations: int,
        solve_s: float,
        U: np.ndarray | None = None,
        plan: Any = None,
        extra: dict[str, Any] | None = None,
    ) -> None:
        self.success, self.status, self.iterations, self.solve_s = success, status, iterations, solve_s
        self.U, self.plan = U, plan
        self.extra = {} if extra is None else extra


def lqr_terminal_cost(params: QuadParams, settings: MPCSettings) -> np.ndarray:
    """The discrete LQR Riccati matrix at hover, nx x nx.

    For the stage weights of ``settings``: 12 x 12 on the seed's model; with motor states
    (``params.has_motor_states``) 16 x 16, the Riccati matrix of the motor-aware (16-state)
    linearisation for the stage cost the MPCs use, ``Q`` on the seed states and no weight on
    the actual rotor speeds.

    Parameters
    ----------
    params : QuadParams
        The vehicle.
    settings : MPCSettings
        Its ``Q``, ``R`` and ``dt`` are used (``control.dlqr`` on the zero-order-hold model).
    """
    from quadx.linearize import design_lqr

    nx = NX + NU if params.has_motor_states else NX
    Q = pad_state_weight(settings.Q, nx)
    return np.asarray(design_lqr(params, Q=Q, R=settings.R, dt=settings.dt).S, dtype=float)


def pad_state_weight(W: np.ndarray, nx: int) -> np.ndarray:
    """A seed-state weight padded to nx x nx (zero on rotor speeds).

    Parameters
    ----------
    W : numpy.ndarray, shape (12, 12) or (nx, nx)
        The weight (an nx x nx one is returned as it is).
    nx : int
        States of the prediction model.
    """
    if W.shape[0] == nx:
        return W
    out = np.zeros((nx, nx))
    out[:NX, :NX] = W
    return out


@lru_cache(maxsize=8)
def _input_index(N: int, nx: int = NX) -> np.ndarray:
    """Indices (N, 4) of the scaled inputs v_0 .. v_{N-1} in a shooting NLP's decision vector."""
    index = np.arange(N)[:, None] * (nx + NU) + nx + np.arange(NU)
    index.setflags(write=False)
    return index


def all_finite(a: np.ndarray) -> bool:
    """Whether every entry of the vector ``a`` is finite.

    Its dot product with itself first (one BLAS call): finite means every entry is; only a
    non-finite one (a NaN or inf, or an overflow) is looked at entry by entry.
    """
    return math.isfinite(a.dot(a)) or bool(np.isfinite(a).all())


def shooting_inputs(ocp: ShootingNLP, N: int, w: np.ndarray) -> np.ndarray:
    """The planned rotor speeds (N, 4), rad/s, in a shooting NLP's decision vector ``w``."""
    U = w[_input_index(N, ocp.nx)]  # a copy: the products and sums below in place
    U *= ocp.u_scale
    U += ocp.omega_h
    return U


class ShootingReadout:
    """A shooting NLP's solution read out in one compiled call.

    From the solver's vector ``w`` (the array given, which the solver overwrites): the planned
    rotor speeds ``U = omega_h + u_scale v`` (N, 4), rad/s, a copy of ``w`` and ``w . w`` (finite
    exactly when every entry is, unless it overflows: then the entries are looked at). The
    arithmetic is numpy's :func:`shooting_inputs`, operation for operation, so the values agree
    to the last bit. Two sets of output arrays take turns: :meth:`keep` after a successful
    solve makes the next read-out write the other set, so a kept plan stays valid.

    Parameters
    ----------
    ocp : ShootingNLP
        The NLP (its ``u_scale`` and ``omega_h``).
    N : int
        Horizon, intervals.
    w : numpy.ndarray
        The solver's solution vector (n_w,), read in place.
    compiled : bool or "auto"
        Compile the read-out (:func:`quadx.compile_cache.maybe_compile`).
    """

    def __init__(self, ocp: ShootingNLP, N: int, w: np.ndarray, *, compiled: bool | str = "auto") -> None:
        n = w.size
        ws = ca.SX.sym("w", n)
        # The inputs stage by stage (k-major), as numpy's (N, 4) rows: omega_h + u_scale * v.
        v = ca.vertcat(*[ws[int(i)] for i in _input_index(N, ocp.nx).ravel()])
        U = ocp.omega_h + ocp.u_scale * v
        fun = ca.Function("shooting_readout", [ws], [U, ws, ca.dot(ws, ws)], ["w"], ["U", "w_copy", "ww"])
        self.function, self.compiled = maybe_compile(fun, compiled)
        self._sets = []
        for _ in range(2):
            U_out, w_out, ww = np.zeros((N, NU)), np.zeros(n), np.zeros(1)
            buf, run = self.function.buffer()
            buf.set_arg(0, memoryview(w))
            for i, a in enumerate((U_out, w_out, ww)):
                buf.set_res(i, memoryview(a))
            self._sets.append((run, U_out, w_out, ww, buf))
        self._w = w
        self._next = 0

    def __call__(self) -> tuple[bool, np.ndarray, np.ndarray]:
        """``(finite, U (N, 4), w copy)`` of the solver's current ``w``.

        The arrays are the read-out's own; the next call overwrites them unless :meth:`keep`.
        """
        run, U, w_copy, ww, _ = self._sets[self._next]
        run()
        finite = math.isfinite(ww[0]) or bool(np.isfinite(self._w).all())
        return finite, U, w_copy

    def keep(self) -> None:
        """Keep the arrays of the latest read-out; the next one writes the other set."""
        self._next = 1 - self._next


def shooting_states(ocp: ShootingNLP, N: int, w: np.ndarray) -> np.ndarray:
    """The predicted states (N + 1, nx), SI units, in a shooting NLP's decision vector ``w``."""
    nx, nz = ocp.nx, ocp.nz
    return np.vstack([w[: N * nz].reshape(N, nz)[:, :nx], w[N * nz :]]) * ocp.x_scale


def shooting_cold_guess(ocp: ShootingNLP, N: int, x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Fill ``w`` with the cold guess: every state ``x`` (nx,), every input hover; ``w`` returned."""
    nx, nz = ocp.nx, ocp.nz
    xs = x / ocp.x_scale
    w[: N * nz].reshape(N, nz)[:, :nx] = xs
    w[: N * nz].reshape(N, nz)[:, nx:] = 0.0
    w[N * nz :] = xs
    return w


class MPCStep:
    """The control step shared by the MPCs (see the module docstring); a :class:`quadx.sim.Controller`.

    A subclass names its settings class (``_settings_class``), builds its solver in
    :meth:`_build`, implements :meth:`_solve` (and :meth:`_unpack` for :attr:`prediction`), and
    may extend :meth:`reset` with its solver state.

    Parameters
    ----------
    params : QuadParams
        The prediction model's vehicle: with motor states (``params.has_motor_states``, e.g.
        ``QuadParams.preset("crazyflie").full()``) the MPC predicts with the 16-state model and is
        called with the 16-state x, the seed's 12 followed by the actual rotor speeds (rad/s). In
        simulation these come from the plant state (:func:`quadx.sim.run_closed_loop` passes the
        first :attr:`nx` entries); on a vehicle they would come from the ESCs' speed telemetry or
        an estimator. The reference stays the seed's 12 states.
    reference : Reference or callable, optional
        What to track (a plain callable ``t -> x_ref`` is adapted by
        :func:`quadx.reference.as_reference`). Default: hover where the first call finds the
        vehicle.
    settings : MPCSettings, optional
        The controller's settings, an instance of its ``_settings_class`` (``None``: the
        defaults).
    terminal_cost : array_like, optional
        Terminal weight Q_e overriding ``settings.Q_e``: 12 x 12 on the seed states, or with
        motor states also 16 x 16; without either, :func:`lqr_terminal_cost` (16 x 16 with
        motor states). A 12 x 12 weight on a 16-state model leaves the rotor speeds unweighted.
    fallback : Controller or None or "lqr"
        Used when a solve fails and the previous plan is used up
        (:class:`quadx.mpc._fallback.PlanFallback`).

    Attributes
    ----------
    params : QuadParams
        The prediction model's vehicle.
    settings : MPCSettings
        The controller's settings.
    reference : Reference or None
        What the controller tracks (``None`` until the first call without one).
    Q_e : numpy.ndarray
        The terminal weight in use, nx x nx.
    nx : int
        Length of the state the controller is called with: 12, or 16 with motor states.
    last_step : StepRecord
        Of the latest call; its ``extra`` has the controller's figures, ``window_s`` (the state
        check and the reference window with its thrust check, s), ``checks_s`` (the two checks
        within it, s) and ``call_s`` (the whole call, s).
    n_solves, n_failures, n_fallbacks : int
        Counters since the last :meth:`reset`.
    """

    #: The controller's name in log messages.
    _label = "MPC"
    #: The controller's settings class.
    _settings_class: type[MPCSettings] = MPCSettings

    params: QuadParams
    settings: MPCSettings
    reference: Reference | None
    Q_e: np.ndarray
    last_step: StepRecord

    def __init__(
        self,
        params: QuadParams,
        reference: Reference | None = None,
        *,
        settings: MPCSettings | None = None,
        terminal_cost=None,
        fallback: Controller | str | None = "lqr",
    ) -> None:
        settings_cls = self._settings_class
        if not isinstance(params, QuadParams):
            raise ParameterError(f"params must be a QuadParams, got {type(params).__name__}")
        settings = settings_cls() if settings is None else settings
        if not isinstance(settings, settings_cls):
            article = "an" if settings_cls.__name__[0] in "AEIOUNMR" else "a"
            raise ParameterError(f"settings must be {article} {settings_cls.__name__}, got {type(settings).__name__}")
        model = build_model(params)
        self.nx = model.nx
        self._state_model = model if model.has_motor_states else None  # check_state's shape
        if terminal_cost is not None:
            n = self.nx if np.shape(terminal_cost) in ((self.nx, self.nx), (self.nx,)) else NX
            Q_e = pad_state_weight(weight_matrix(terminal_cost, n, "Q_e", owner=settings_cls.__name__), self.nx)
        elif settings.Q_e is not None:
            Q_e = pad_state_weight(settings.Q_e, self.nx)
        else:
            Q_e = lqr_terminal_cost(params, settings)
        self.params, self.settings, self.Q_e = params, settings, Q_e
        self.reference = None if reference is None else as_reference(reference)
        self._fallback = PlanFallback(params, fallback)
        if self.reference is not None:
            self._fallback.bind(self.reference)
        self._offsets = settings.dt * np.arange(settings.N + 1)
        self._offset_list: list[float] = self._offsets.tolist()
        self._window_of: tuple[Reference, ReferenceWindow] | None = None  # the reference's window, made once
        self._thrust_check = ThrustCheck(params)
        self._u_lo, self._u_hi = float(params.omega_min), float(params.omega_max)
        self._at_limit_tol = _AT_LIMIT_RTOL * max(1.0, params.omega_h)
        self._build()
        if self.reference is not None:
            self._window_for(self.reference)  # made (and compiled) now rather than in the first call
        self.reset()

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget the plan and the checked reference times, reset the fallback, zero the counters."""
        self._checked_until = -math.inf  # the reference is known to be feasible up to this time, s
        self._thrust_s = 0.0  # the latest window's thrust check, s
        self._plan: tuple[np.ndarray, np.ndarray, Any] | None = None  # (times, X_ref, plan)
        self._fallback.reset()
        self.n_solves = self.n_failures = self.n_fallbacks = 0
        self.last_step = StepRecord()

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """Rotor speeds (4,), rad/s, for state ``x`` (:attr:`nx`,) at time ``t`` (s).

        Raises
        ------
        ParameterError
            A malformed state or reference.
        InfeasibleReferenceError
            The reference needs thrust outside the rotors' range at a time the horizon reaches.
        """
        t_call = time.perf_counter()
        t = float(t)
        x = self._checked_state(x)
        t_state = time.perf_counter()
        if self.reference is None:
            self._hover_here(x)
        self._thrust_s = 0.0  # set by the window if it checks (a window prepared before the call does not)
        times, X_ref = self._reference_window(t, x)
        t_window = time.perf_counter()
        out = self._solve(t, x, X_ref)
        self.n_solves += 1
        if out.success:
            U = out.U
            self._fallback.store(U)
            self._keep_plan(times, X_ref, out.plan)
            u, fallback = U[0], None
        else:
            self.n_failures += 1
            self.n_fallbacks += 1
            u, fallback = self._fallback(t, x)
            log.info("%s step at t = %g s: %s; fallback %s", self._label, t, out.status, fallback)
        lo, hi = self._u_lo, self._u_hi
        values = u.tolist()  # four Python floats: cheaper to test than numpy reductions
        u_min, u_max = min(values), max(values)
        saturated = u_min < lo or u_max > hi
        u_out = np.clip(u, lo, hi) if saturated else np.array(values)
        tol = self._at_limit_tol
        at_limit = saturated or u_min <= lo + tol or u_max >= hi - tol
        extra = out.extra
        self.last_step = StepRecord(
            out.status, out.success, int(out.iterations), out.solve_s, fallback, saturated, at_limit, extra
        )
        extra["checks_s"] = t_state - t_call + self._thrust_s
        extra["window_s"] = t_window - t_call
        extra["call_s"] = time.perf_counter() - t_call
        return u_out

    def _checked_state(self, x: np.ndarray) -> np.ndarray:
        """``x`` as :func:`quadx.model.check_state` returns it; its tests in plain floats when they pass."""
        # The seed's 12 states in a contiguous 1-D float64 array (strides 8: check_state would
        # return x itself); a model with motor states is checked by check_state.
        if self._state_model is None and type(x) is np.ndarray and x.dtype is _FLOAT64 and x.strides == _STRIDES:
            values = x.tolist()
            # A finite sum means finite entries; a sum that overflows is looked at closer below.
            if len(values) == NX and math.isfinite(sum(values)) and -THETA_LIMIT < values[_ITHETA] < THETA_LIMIT:
                return x
        return check_state(x, name="x", model=self._state_model)

    # ------------------------------------------------------------------ results
    @property
    def fallback(self) -> Controller | str | None:
        """The fallback controller (``"lqr"`` until the reference is known; ``None``: hover)."""
        return self._fallback.controller

    @property
    def prediction(self) -> MPCPrediction | None:
        """The plan of the last successful solve (``None`` before the first)."""
        if self._plan is None:
            return None
        times, X_ref, plan = self._plan
        X, U = self._unpack(plan)
        return MPCPrediction(t=times.copy(), X=X, U=U, X_ref=X_ref.copy())

    # ------------------------------------------------------------------ hooks
    def _build(self) -> None:  # pragma: no cover
        """Build the controller's solver from :attr:`params`, :attr:`settings` and :attr:`Q_e` (once)."""
        raise NotImplementedError

    def _solve(self, t: float, x: np.ndarray, X_ref: np.ndarray) -> SolveOutcome:  # pragma: no cover
        """Solve for the state ``x`` (:attr:`nx`,) at ``t`` (s) tracking ``X_ref`` (N + 1, 12)."""
        raise NotImplementedError

    def _unpack(self, plan: Any) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        """``(X (N + 1, nx), U (N, 4))`` from what :meth:`_solve` returned as ``plan``."""
        raise NotImplementedError

    # ------------------------------------------------------------------ the reference window
    def _reference_window(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(times, X_ref)`` of the horizon at ``t`` for the vehicle in state ``x``."""
        return self._window(t, float(x[_IPSI]))

    def _window(self, t: float, psi: float | None) -> tuple[np.ndarray, np.ndarray]:
        """The horizon's times (N + 1,), s, and reference (N + 1, 12), yaw next to ``psi`` (rad).

        Checks the times not checked before (``settings.check_reference``). ``psi`` ``None``:
        the yaw as the reference gives it.
        """
        reference = self.reference
        if reference is None:
            raise ParameterError(f"{type(self).__name__} needs a reference (give one, or call it with a state)")
        made = self._window_of
        window = made[1] if made is not None and made[0] is reference else self._window_for(reference)
        offsets = self._offset_list
        last = t + offsets[-1]  # times[-1], as a float
        checked = self._checked_until + _CHECKED_SLACK_S
        if self.settings.check_reference and last > checked:
            times, X_ref, A = window(t)
            k = len(offsets) - 1  # the times not checked before: times[k:] (a slide by dt adds one)
            while k > 0 and t + offsets[k - 1] > checked:
                k -= 1
            t0 = time.perf_counter()
            self._thrust_check.rows(times, A, k)
            self._thrust_s = time.perf_counter() - t0
            self._checked_until = last
        else:
            times, X_ref, _ = window(t, acceleration=False)
        if psi is not None:
            turns = round((psi - float(X_ref[0, _IPSI])) / _TWO_PI)
            if turns:
                X_ref[:, _IPSI] += _TWO_PI * turns
        return times, X_ref

    def _window_for(self, reference: Reference) -> ReferenceWindow:
        """The window of ``reference`` along the horizon, made once per reference."""
        compiled = getattr(self.settings, "compiled", _WINDOW_COMPILED)
        window = reference_window(reference, self._offsets, compiled=compiled)
        self._window_of = (reference, window)
        return window

    def _keep_plan(self, times: np.ndarray, X_ref: np.ndarray, plan: Any) -> None:
        """Keep a successful solve's window (the window's own arrays, held) and plan."""
        self._plan = (times, X_ref, plan)
        if self._window_of is not None:
            self._window_of[1].hold()

    def _hover_here(self, x: np.ndarray) -> None:
        """Without a reference: hover where the vehicle is now (``x``), and bind the fallback to it."""
        self.reference = hover_reference(x[0:3], x[_IPSI])
        self._fallback.bind(self.reference)


class ShootingStep(MPCStep):
    """The step of the MPCs that solve the shooting NLP (the NMPC and the RTI).

    Their plan is the NLP's decision vector ``w``; a subclass sets :attr:`ocp` in :meth:`_build`.
    """

    ocp: ShootingNLP

    def _unpack(self, plan: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N = self.settings.N
        return shooting_states(self.ocp, N, plan), shooting_inputs(self.ocp, N, plan)
