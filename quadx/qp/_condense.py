"""The condensed QP of the input-bounded MPC (states eliminated), in double.

With ``x_{1..N} = Phi x_0 + G v`` (stacked), ``Qbar = blkdiag(Q, .., Q, Q_e)`` on x_1 .. x_N and
``Rbar = blkdiag(R_s, ..)``, the MPC is ``min 0.5 v' H v + g' v`` subject to the input box, with
``H = Rbar + G' Qbar G`` and ``g = G' Qbar (Phi x_0 - r)``, ``r = [x_ref,1 .. x_ref,N]``. The
dual active set needs only ``M = H^-1`` (its principal submatrices are the active-set systems);
the unconstrained point ``-M g`` comes from the Riccati recursion instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = ["CondensedQP", "condense"]


@dataclass(frozen=True, eq=False)
class CondensedQP:
    """The condensed QP's matrices.

    Attributes
    ----------
    H : numpy.ndarray, shape (N nu, N nu)
        Hessian, symmetric positive definite.
    M : numpy.ndarray, shape (N nu, N nu)
        Its inverse.
    G : numpy.ndarray, shape (N nx, N nu)
        Input-to-state map of x_1 .. x_N.
    Phi : numpy.ndarray, shape (N nx, nx)
        Initial-state map of x_1 .. x_N.
    Qbar : numpy.ndarray, shape (N nx, N nx)
        State weights of x_1 .. x_N.
    """

    H: np.ndarray
    M: np.ndarray
    G: np.ndarray
    Phi: np.ndarray
    Qbar: np.ndarray

    @property
    def condition_number(self) -> float:
        """The 2-norm condition number of H."""
        ev = np.linalg.eigvalsh(self.H)
        return float(ev[-1] / ev[0])

    def gradient(self, x0: np.ndarray, X_ref: np.ndarray) -> np.ndarray:
        """The linear term g of the condensed QP, shape (N nu,).

        Parameters
        ----------
        x0, X_ref
            The measured state and the reference window, as for
            :meth:`quadx.qp.RiccatiGains.unconstrained`.
        """
        return self.G.T @ (self.Qbar @ (self.Phi @ x0 - np.ravel(X_ref[1:])))


def condense(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, Q_e: np.ndarray, N: int) -> CondensedQP:
    """Eliminate the states of the linear MPC's QP.

    The condensed Hessian, its inverse and the maps of the gradient.

    Parameters
    ----------
    A, B, Q, R, Q_e, N
        The model (scaled inputs), weights and horizon (samples), as for
        :func:`quadx.qp.riccati_gains`.
    """
    nx, nu = B.shape
    powers = [np.eye(nx)]
    for _ in range(N):
        powers.append(A @ powers[-1])
    Phi = np.vstack(powers[1:])
    G = np.zeros((N * nx, N * nu))
    for k in range(N):
        for j in range(k + 1):
            G[k * nx : (k + 1) * nx, j * nu : (j + 1) * nu] = powers[k - j] @ B
    Qbar = scipy.linalg.block_diag(*([Q] * (N - 1) + [Q_e]))
    H = np.kron(np.eye(N), R) + G.T @ Qbar @ G
    H = 0.5 * (H + H.T)
    M = scipy.linalg.cho_solve(scipy.linalg.cho_factor(H), np.eye(N * nu))
    M = 0.5 * (M + M.T)
    return CondensedQP(H=H, M=M, G=G, Phi=Phi, Qbar=Qbar)
