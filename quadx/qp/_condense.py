"""The condensed QP of the linear MPC (states eliminated), in double.

With ``x_{1..N} = Phi x_0 + G v`` (stacked), ``Qbar = blkdiag(Q, .., Q, Q_e)`` on x_1 .. x_N and
``Rbar = blkdiag(R_s, ..)``, the MPC is ``min 0.5 v' H v + g' v`` subject to the input box, with
``H = Rbar + G' Qbar G`` and ``g = G' Qbar (Phi x_0 - r)``, ``r = [x_ref,1 .. x_ref,N]``. The
dual active set needs only ``M = H^-1`` (its principal submatrices are the active-set systems);
the unconstrained point ``-M g`` comes from the Riccati recursion instead. Bounds on states of
x_1 .. x_N are rows of ``Phi x_0 + G v`` (:func:`state_rows`): general inequalities on v with
constant normals, whose products with M the solver precomputes (:meth:`StateRows.bordered`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = ["CondensedQP", "StateRows", "condense", "state_rows"]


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


@dataclass(frozen=True, eq=False)
class StateRows:
    """Bounded states of x_1 .. x_N as rows of the condensed QP.

    Row ``r = (k - 1) ns + i`` is state ``index[i]`` of ``x_k``: ``x_k[index[i]] = Phi[r] x_0 +
    G[r] v``, bounded by ``lower[r] <= . <= upper[r]``.

    Attributes
    ----------
    index : numpy.ndarray of int, shape (ns,)
        The bounded states.
    G : numpy.ndarray, shape (N ns, N nu)
        Their rows of the condensed input-to-state map (the constraints' normals).
    Phi : numpy.ndarray, shape (N ns, nx)
        Their rows of the initial-state map.
    lower, upper : numpy.ndarray, shape (N ns,)
        The bounds per row, state units.
    """

    index: np.ndarray
    G: np.ndarray
    Phi: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def n(self) -> int:
        """Number of rows, N ns."""
        return int(self.G.shape[0])

    def values(self, x0: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The bounded states predicted under the plan ``v``.

        From ``x0``; shape (N ns,), state units.

        Parameters
        ----------
        x0 : numpy.ndarray, shape (nx,)
            Measured state.
        v : numpy.ndarray, shape (N nu,) or (N, nu)
            Scaled inputs v_0 .. v_{N-1}.
        """
        return self.Phi @ np.asarray(x0, dtype=float) + self.G @ np.ravel(v)

    def bordered(self, M: np.ndarray) -> np.ndarray:
        """``M`` bordered by the rows: ``[[M, M G'], [G M, G M G']]``.

        Symmetric. The products ``a' M b`` of every pair of constraint normals (unit vectors of the input
        bounds, then the rows of ``G``), and in its columns ``M a``.

        Parameters
        ----------
        M : numpy.ndarray, shape (N nu, N nu)
            The inverse Hessian of the condensed QP.
        """
        MG = M @ self.G.T
        GMG = self.G @ MG
        return np.block([[M, MG], [MG.T, 0.5 * (GMG + GMG.T)]])


def state_rows(cq: CondensedQP, index: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> StateRows:
    """The rows of states ``index`` of x_1 .. x_N in the condensed QP.

    Parameters
    ----------
    cq : CondensedQP
        The condensed QP.
    index : numpy.ndarray of int, shape (ns,)
        The bounded states.
    lower, upper : numpy.ndarray, shape (ns,)
        Their bounds, state units (the same at every stage).
    """
    nx = cq.Phi.shape[1]
    N = cq.Phi.shape[0] // nx
    rows = (nx * np.arange(N)[:, None] + np.asarray(index, dtype=int)[None, :]).ravel()
    ns = len(index)
    return StateRows(
        index=np.asarray(index, dtype=int),
        G=cq.G[rows],
        Phi=cq.Phi[rows],
        lower=np.tile(np.asarray(lower, dtype=float), N).reshape(N * ns),
        upper=np.tile(np.asarray(upper, dtype=float), N).reshape(N * ns),
    )
