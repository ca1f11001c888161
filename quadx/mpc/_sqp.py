"""A converged Gauss-Newton SQP over the NMPC's shooting NLP: HPIPM QPs and an l1 merit line search.

The RTI's pieces, iterated to convergence (:func:`quadx.mpc.build_rti_functions`): at the
iterate w̄ the compiled preparation Function linearises the N shooting intervals
(``xs_{k+1} = A_k xs_k + B_k v_k + b_k``) and HPIPM (a Riccati-based interior point over the
stages, called directly on a workspace made once) solves the QP

    min 0.5 w' H w + g' w   s.t. the linearised dynamics, lbw <= w <= ubw, xs_0 = x0 / D

in the variables w themselves. H is the cost Hessian: the cost is quadratic, so this is the
Gauss-Newton Hessian, and a fixed point of the iteration is a KKT point of the NLP (the Hessian
only sets the rate, not the point). The step Δ = w_QP - w̄ is shortened, if needed, by
backtracking on the exact l1 merit function

    phi(w) = f(w) + sigma ||c(w)||_1,   c = the shooting gaps F(xs_k, v_k) - xs_{k+1} and xs_0 - x0 / D,

with sigma above the largest QP multiplier of the dynamics (Nocedal and Wright 2006, sec.
18.3; the Armijo test with the merit's directional derivative ∇f'Δ - sigma ||c||_1).

Convergence (the KKT residuals, as acados checks them): after a full step the QP's
stationarity carries over to the new point except for the change of the dynamics Jacobians
(the cost is quadratic), so the NLP's stationarity residual there, with the QP's multipliers
pi, is ``(J_new - J_old)' pi`` per interval; bounds and complementarity hold exactly (the QP's
bounds are the NLP's). The iteration stops when that residual and the gaps are below ``tol``
(infinity norms, scaled units), or when a QP's step and the gaps are.

A trial point's gaps come from the preparation Function evaluated there, which is also the next
iteration's linearisation: an accepted step costs one preparation and one QP.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import scipy.sparse

from quadx.mpc._hpipm import hpipm_available
from quadx.mpc._ocp import NZ, ShootingNLP
from quadx.mpc._rti import RTISettings, _Buffers, build_rti_functions
from quadx.mpc._settings import NMPCSettings
from quadx.names import NX

__all__ = ["SQPResult", "SQPSolver"]

log = logging.getLogger(__name__)

#: Armijo constant of the merit line search.
_ARMIJO = 1e-4
#: Backtracking halvings before a step counts as failed.
_MAX_HALVINGS = 12
#: Margin of the merit penalty over the largest dynamics multiplier.
_PENALTY_MARGIN = 1.5


@dataclasses.dataclass
class SQPResult:
    """What one SQP solve returns.

    Attributes
    ----------
    w : numpy.ndarray
        The last iterate (the solution when ``success``), scaled decision vector (a copy).
    success : bool
        Converged to ``tol``.
    status : str
        ``"Solve_Succeeded"``, ``"Maximum_Iterations_Exceeded"``, ``"QP failed: ..."`` or
        ``"Line_Search_Failed"``.
    iterations : int
        SQP iterations (QPs solved).
    qp_iterations : int
        HPIPM iterations, summed over the QPs.
    line_search_steps : int
        Steps shortened by the line search.
    """

    w: np.ndarray
    success: bool
    status: str
    iterations: int
    qp_iterations: int
    line_search_steps: int


class SQPSolver:
    """Gauss-Newton SQP with HPIPM QPs and a merit line search (the module docstring).

    Parameters
    ----------
    ocp : ShootingNLP
        The NMPC's multiple-shooting NLP.
    settings : NMPCSettings
        The problem, ``tol``, ``max_iter``, ``sqp_qp_tol``, ``compiled``.
    """

    def __init__(self, ocp: ShootingNLP, settings: NMPCSettings) -> None:
        N = settings.N
        rti = RTISettings(
            **settings.shooting_fields(),
            qp_solver="hpipm-direct" if hpipm_available() else "hpipm",
            hpipm_mode=settings.sqp_hpipm_mode,
            qp_tol=settings.sqp_qp_tol,
            qp_max_iter=settings.sqp_qp_max_iter,
        )
        if rti.qp_solver != "hpipm-direct":
            raise NotImplementedError("the SQP needs HPIPM called directly (CasADi 3.8.2's libhpipm)")
        self.ocp, self.N, self.settings = ocp, N, settings
        self.functions = build_rti_functions(ocp, N, rti, compiled=settings.compiled)
        self._buf = _Buffers(self.functions, ocp, N)
        # Each QP starts from the previous one's primal-dual solution (one IPM iteration fewer).
        self._buf.hpipm.set_warm_start(2)
        self._H = scipy.sparse.csr_matrix(np.asarray(self.functions.H.full(), dtype=float))
        # Views: interval Jacobians (N, 16, 12) as stored (column-major blocks), offsets (N, 12),
        # the interval variables z_k (N, 16) and the next states xs_{k+1} (N, 12) of an iterate.
        b = self._buf
        self._J = b.A.reshape(N, NZ, NX)
        self._b = b.lba.reshape(N, NX)
        self._next = (np.arange(1, N + 1)[:, None] * NZ + np.arange(NX)).ravel()
        self._x0s = np.zeros(NX)

    @property
    def compiled(self) -> bool:
        """Whether the preparation Function runs compiled C."""
        return self.functions.compiled

    def reset(self) -> None:
        """Forget HPIPM's previous QP solution."""
        self._buf.hpipm.reset_guess()

    # ------------------------------------------------------------------ pieces
    def _linearise(self) -> np.ndarray:
        """Linearise at ``buf.w`` (copied to ``buf.w_bar``); the gaps there (12 (N + 1),)."""
        b = self._buf
        b.prep()
        w = b.w_bar
        F = np.einsum("kji,kj->ki", self._J, w[: self.N * NZ].reshape(self.N, NZ)) + self._b
        return np.concatenate([w[:NX] - self._x0s, (F.ravel() - w[self._next])])

    def _cost(self, w: np.ndarray) -> float:
        return float(0.5 * w @ (self._H @ w) + self._buf.g @ w)

    # ------------------------------------------------------------------ the solve
    def solve(self, w0: np.ndarray, ref: np.ndarray, x0: np.ndarray) -> SQPResult:
        """Iterate from ``w0`` for the initial state ``x0`` and the horizon's reference ``ref``.

        Parameters
        ----------
        w0 : numpy.ndarray, shape (n_w,)
            Start (scaled decision vector).
        ref : numpy.ndarray, shape (12 (N + 1),)
            The reference x_ref,0 .. x_ref,N, SI units.
        x0 : numpy.ndarray, shape (12,)
            The measured state, SI units.

        Returns
        -------
        SQPResult
        """
        s, b, hp = self.settings, self._buf, self._buf.hpipm
        tol = s.tol
        self._x0s[:] = x0 / self.ocp.x_scale
        hp.set_initial_state(self._x0s)
        b.ref[:] = ref
        b.shift[0] = 0.0
        b.w[:] = w0
        c = self._linearise()
        sigma, qp_iterations, shortened = 0.0, 0, 0
        pi = hp.pi.reshape(self.N, NX)
        for it in range(1, s.max_iter + 1):
            w_bar, J_bar = b.w_bar.copy(), self._J.copy()
            code, k = hp.solve()
            qp_iterations += k
            if code != 0 or not np.isfinite(b.w).all():
                return SQPResult(w_bar, False, f"QP failed: hpipm status {code}", it, qp_iterations, shortened)
            step = b.w - w_bar
            if max(float(np.abs(step).max()), float(np.abs(c).max())) <= tol:
                return SQPResult(b.w.copy(), True, "Solve_Succeeded", it, qp_iterations, shortened)
            # Merit line search on phi = f + sigma ||c||_1.
            sigma = max(sigma, _PENALTY_MARGIN * float(np.abs(pi).max()))
            c1 = float(np.abs(c).sum())
            phi0 = self._cost(w_bar) + sigma * c1
            slope = float((self._H @ w_bar + b.g) @ step) - sigma * c1
            alpha = 1.0
            for _ in range(_MAX_HALVINGS):
                c = self._linearise()  # at b.w = w_bar + alpha step
                phi = self._cost(b.w_bar) + sigma * float(np.abs(c).sum())
                if phi <= phi0 + _ARMIJO * alpha * min(slope, 0.0):
                    break
                alpha *= 0.5
                b.w[:] = w_bar + alpha * step
            else:
                return SQPResult(w_bar, False, "Line_Search_Failed", it, qp_iterations, shortened)
            if alpha < 1.0:
                shortened += 1
                continue
            # A full step: the QP's stationarity holds at the new point up to the change of the
            # dynamics Jacobians (the cost is quadratic), so the NLP's stationarity residual
            # there, with the QP's multipliers, is (J_new - J_bar)' pi per interval.
            r = np.einsum("kji,ki->kj", self._J - J_bar, pi)
            if max(float(np.abs(r).max()), float(np.abs(c).max())) <= tol:
                return SQPResult(b.w_bar.copy(), True, "Solve_Succeeded", it, qp_iterations, shortened)
        return SQPResult(b.w_bar.copy(), False, "Maximum_Iterations_Exceeded", s.max_iter, qp_iterations, shortened)
