"""The NMPC's nonlinear program: direct multiple shooting over the model's RK4 step, built once.

Decision vector ``w = [xs_0, v_0, xs_1, v_1, ..., xs_{N-1}, v_{N-1}, xs_N]`` with scaled states
``x_k = D xs_k`` and scaled rotor speeds ``omega_k = omega_h + s v_k``; parameters
``p = [x0 (nx), x_ref,0 .. x_ref,N (12 each)]`` in SI units. Constraints ``g = [xs_0 - x0 / D,
F(xs_k, v_k) - xs_{k+1}]`` (all equalities), with F the scaled RK4 step of :mod:`quadx.model`.
Rotor limits and the optional tilt box are variable bounds.

The prediction model is the model of the parameters given: the seed's 12 states, or with the
physical terms on and ``tau_m > 0`` (``params.full()`` of the Crazyflie) 16, the seed's 12
followed by the four actual rotor speeds, ``u`` then being the commanded speed. The cost stays
on the 12 seed states and the commanded speeds; a 16 x 16 terminal weight also weighs the rotor
speeds' deviation from ``omega_h`` (the motor-aware LQR's Riccati matrix does). The rotor-speed
states are scaled like the inputs (``Omega = s xs``, so ``xs`` is about 1 at hover) and bounded
to [omega_min, omega_max] on states 1..N; the first-order lag keeps them there anyway when they
start inside (RK4 of the lag is a convex combination of the speed and its command for
``dt < 2.78 tau_m``), so the bounds are inactive unless the start is outside.

The Jacobian and Lagrangian Hessian handed to IPOPT are assembled from two small Functions of
one interval, mapped over the horizon (``block_derivatives``): they are exactly CasADi's
derivatives of the same step, but small enough to compile to C in a few seconds (once: the
cache is on disk), and their compiled code stays in the instruction cache, where the derivative
of the whole NLP would be a 150,000-instruction straight line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from quadx.compile_cache import maybe_compile
from quadx.model import build_model, fold_params, make_step
from quadx.mpc._settings import NMPCSettings, ShootingSettings
from quadx.names import NU, NX, STATE_INDEX
from quadx.params import QuadParams

__all__ = ["ShootingNLP", "build_shooting_nlp", "state_scale"]

#: Variables of one shooting interval of the seed's 12-state model (:attr:`ShootingNLP.nz` in general).
NZ = NX + NU


@dataclass(frozen=True, eq=False)
class ShootingNLP:
    """The multiple-shooting NLP and how to fill and read it.

    Attributes
    ----------
    nlp : dict
        ``{"x", "p", "f", "g"}`` SX expressions for :func:`casadi.nlpsol`.
    solver_functions : dict
        Derivative Functions for the nlpsol options (``jac_g``, ``hess_lag``); empty when CasADi
        derives them itself.
    shoot : casadi.Function
        ``shoot(xs, v) -> xs_next``, the scaled RK4 step of one interval.
    lbw, ubw : numpy.ndarray
        Variable bounds (scaled).
    x_scale : numpy.ndarray
        State scale D (nx,): 12, or 16 with motor states (the rotor speeds' scale is ``u_scale``).
    u_scale : float
        Input scale s, rad/s.
    omega_h : float
        Hover rotor speed, rad/s (the input offset).
    compiled : bool
        Whether the derivative Functions run compiled C.
    """

    nlp: dict
    solver_functions: dict
    shoot: ca.Function
    lbw: np.ndarray
    ubw: np.ndarray
    x_scale: np.ndarray
    u_scale: float
    omega_h: float
    compiled: bool

    @property
    def nx(self) -> int:
        """States of the prediction model: 12, or 16 with motor states."""
        return int(self.x_scale.size)

    @property
    def nz(self) -> int:
        """Variables of one shooting interval, ``nx + 4``."""
        return self.nx + NU

    @property
    def n_w(self) -> int:
        """Number of decision variables."""
        return int(self.nlp["x"].numel())

    @property
    def n_g(self) -> int:
        """Number of constraints."""
        return int(self.nlp["g"].numel())


def _block_derivatives(
    shoot: ca.Function, N: int, n_p: int, D: np.ndarray, hess_cost: ca.DM, compiled: bool | Literal["auto"]
):
    """Jacobian and Hessian Functions of the whole NLP from per-interval ones (mapped)."""
    nx = D.size  # 12, or 16 with motor states
    nz = nx + NU
    xs, v, lam = ca.SX.sym("xs", nx), ca.SX.sym("v", NU), ca.SX.sym("lam", nx)
    z = ca.vertcat(xs, v)
    F = shoot(xs, v)
    jac = ca.Function("nmpc_shoot_jac", [xs, v], [F, ca.jacobian(F, z)], ["xs", "v"], ["F", "J"])
    hess = ca.Function(
        "nmpc_shoot_hess", [xs, v, lam], [ca.triu(ca.hessian(ca.dot(lam, F), z)[0])], ["xs", "v", "lam"], ["H"]
    )
    jac, jac_c = maybe_compile(jac, compiled)
    hess, hess_c = maybe_compile(hess, compiled)
    used_c = jac_c and hess_c

    nw = N * nz + nx
    ng = (N + 1) * nx
    W, P = ca.MX.sym("x", nw), ca.MX.sym("p", n_p)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    x_scale = ca.DM(D)
    Z = ca.reshape(W[: N * nz], nz, N)
    X_next = ca.horzcat(Z[:nx, 1:], W[N * nz :])
    F_all, J_all = jac.map(N)(Z[:nx, :], Z[nx:, :])
    g = ca.vertcat(W[:nx] - P[:nx] / x_scale, ca.vec(F_all - X_next))
    offsets = list(range(0, N * nz + 1, nz))
    J_blocks = ca.horzcat(ca.diagcat(*ca.horzsplit(J_all, offsets)), ca.MX(N * nx, nx))
    minus_next = np.zeros((N * nx, nw))
    for k in range(N):
        minus_next[k * nx : (k + 1) * nx, (k + 1) * nz : (k + 1) * nz + nx] = -np.eye(nx)
    first = np.zeros((nx, nw))
    first[:, :nx] = np.eye(nx)
    J_g = ca.vertcat(ca.sparsify(ca.DM(first)), J_blocks + ca.sparsify(ca.DM(minus_next)))
    jac_g = ca.Function("nlp_jac_g", [W, P], [g, J_g], ["x", "p"], ["g", "jac_g_x"])

    H_all = hess.map(N)(Z[:nx, :], Z[nx:, :], ca.reshape(lam_g[nx:], nx, N))
    H = lam_f * hess_cost + ca.diagcat(*ca.horzsplit(H_all, offsets), ca.MX(nx, nx))
    hess_lag = ca.Function(
        "nlp_hess_l", [W, P, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]
    )
    return {"jac_g": jac_g, "hess_lag": hess_lag}, used_c


def state_scale(params: QuadParams, settings: ShootingSettings, nx: int) -> np.ndarray:
    """The state scale D (nx,) of the shooting NLP.

    ``settings.state_scale`` (default 1) on the 12 seed states; with motor states (nx = 16) the
    rotor speeds are scaled like the inputs, by ``settings.input_scale`` (default omega_h, rad/s).

    Parameters
    ----------
    params : QuadParams
        The prediction model's vehicle (its hover speed, rad/s).
    settings : ShootingSettings
        ``state_scale`` and ``input_scale``.
    nx : int
        States of the prediction model.
    """
    D = np.ones(NX) if settings.state_scale is None else np.asarray(settings.state_scale, dtype=float)
    if nx == NX:
        return D
    return np.concatenate([D, np.full(nx - NX, float(settings.input_scale or params.omega_h))])


def build_shooting_nlp(params: QuadParams, settings: NMPCSettings, Q_e: np.ndarray) -> ShootingNLP:
    """Build the multiple-shooting NLP of ``settings``.

    For ``params``, once per controller.

    Parameters
    ----------
    params : QuadParams
        The prediction model's vehicle: the seed's model (12 states) or, with motor states
        (``params.has_motor_states``), the 16-state model.
    settings : NMPCSettings
        Horizon, weights, scaling, tilt limit, derivative options.
    Q_e : numpy.ndarray, shape (12, 12) or (nx, nx)
        Terminal weight (resolved by the caller when ``settings.Q_e`` is None). With motor
        states a 12 x 12 weight is on the seed states alone; a 16 x 16 one also weighs the rotor
        speeds' deviation from omega_h.

    Returns
    -------
    ShootingNLP
    """
    N, dt = settings.N, settings.dt
    model = build_model(params)
    nx = model.nx
    nz = nx + NU
    step = fold_params(make_step(model.f, dt, "rk4", settings.substeps), model.p, name="nmpc_rk4_step")
    omega_h = params.omega_h
    s = float(settings.input_scale or omega_h)
    D = state_scale(params, settings, nx)

    xs, v = ca.SX.sym("xs", nx), ca.SX.sym("v", NU)
    F = step(D * xs, omega_h + s * v) / D
    shoot = ca.Function("nmpc_shoot", [xs, v], [F], ["xs", "v"], ["xs_next"])

    W = ca.SX.sym("w", N * nz + nx)
    P = ca.SX.sym("p", NX * (N + 1) + nx)
    x0, ref = P[:nx], ca.reshape(P[nx:], NX, N + 1)
    Q, R = ca.DM(settings.Q), ca.DM(settings.R * s * s)
    blocks = [W[k * nz : (k + 1) * nz] for k in range(N)]
    X = [b[:nx] for b in blocks] + [W[N * nz :]]
    V = [b[nx:] for b in blocks]
    Dc = D[:NX]  # the cost is on the seed states
    g = [X[0] - x0 / D]
    J = 0
    for k in range(N):
        e = Dc * X[k][:NX] - ref[:, k]
        J += ca.bilin(Q, e, e) + ca.bilin(R, V[k], V[k])
        g.append(shoot(X[k], V[k]) - X[k + 1])
    e = Dc * X[N][:NX] - ref[:, N]
    Q_e = np.asarray(Q_e, dtype=float)
    if Q_e.shape[0] > NX:  # the rotor speeds' deviation from hover, too
        e = ca.vertcat(e, D[NX:] * X[N][NX:] - omega_h)
    J += ca.bilin(ca.DM(Q_e), e, e)
    nlp = {"x": W, "p": P, "f": J, "g": ca.vertcat(*g)}

    lbw, ubw = np.full(N * nz + nx, -np.inf), np.full(N * nz + nx, np.inf)
    for k in range(N):
        lbw[k * nz + nx : (k + 1) * nz] = (params.omega_min - omega_h) / s
        ubw[k * nz + nx : (k + 1) * nz] = (params.omega_max - omega_h) / s
    for k in range(1, N + 1):  # the actual rotor speeds (motor states)
        lbw[k * nz + NX : k * nz + nx] = params.omega_min / D[NX:]
        ubw[k * nz + NX : k * nz + nx] = params.omega_max / D[NX:]
    box = settings.tilt_box_rad
    if box is not None:
        for k in range(1, N + 1):
            for name in ("phi", "theta"):
                i = k * nz + STATE_INDEX[name]
                lbw[i], ubw[i] = -box / D[STATE_INDEX[name]], box / D[STATE_INDEX[name]]

    functions, used_c = {}, False
    if settings.block_derivatives:
        hess_cost = ca.Function("hc", [W, P], [ca.triu(ca.hessian(J, W)[0])])(0, 0)
        functions, used_c = _block_derivatives(shoot, N, int(P.numel()), D, ca.sparsify(hess_cost), settings.compiled)
    return ShootingNLP(nlp, functions, shoot, lbw, ubw, D, s, omega_h, used_c)
