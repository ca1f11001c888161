"""Controllability and poles of a linearised model.

The rank is the dimension of the controllable subspace, found by the orthogonal staircase
(block Arnoldi) reduction of (A, B): each step keeps the directions of ``A V`` not yet spanned,
judged by their singular values against ``n^2 eps max(|A|_1, |B|_1)``. The Krylov matrix
C = [B, AB, ..., A^(n-1) B] of ``control.ctrb`` is still reported (its singular values), but its
numerical rank is not the rank: with motor states the continuous hover model's A has entries
1 / tau_m ~ 14 1/s beside couplings ~ 3e-3, the columns of C grow as 14^k and its singular values
span 18 decades, so numpy's tolerance sees rank 4 of 16 for a controllable pair. The
Popov-Belevitch-Hautus test (rank [A - lambda I, B] = n at each eigenvalue lambda of A) gives
:attr:`Controllability.pbh_margin`, a scale-aware distance from losing controllability.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadx.errors import ParameterError

__all__ = ["Controllability", "controllability", "controllable_dimension", "poles_as_pairs"]


@dataclass(frozen=True)
class Controllability:
    """Rank and conditioning of the controllability matrix.

    C = [B, AB, ..., A^(n-1) B].

    Attributes
    ----------
    rank : int
        Dimension of the controllable subspace (orthogonal staircase reduction; see the module).
    n_states : int
        Number of states n; the pair (A, B) is controllable when ``rank == n_states``.
    sigma_min, sigma_max : float
        Smallest and largest singular values of C (units mixed: those of the states per input).
    singular_values : numpy.ndarray
        All singular values of C, descending.
    pbh_margin : float
        Smallest singular value of [A - lambda I, B] over the eigenvalues lambda of A, relative
        to the largest of [A, B] (dimensionless; 0 when not controllable), with each column of B
        scaled to the 2-norm of A so that the inputs' units drop out.
    """

    rank: int
    n_states: int
    sigma_min: float
    sigma_max: float
    singular_values: np.ndarray
    pbh_margin: float = float("nan")

    @property
    def controllable(self) -> bool:
        """Whether the controllability matrix has full rank."""
        return self.rank == self.n_states


def _ab(sys_or_A, B=None) -> tuple[np.ndarray, np.ndarray]:
    import control

    if isinstance(sys_or_A, control.StateSpace):
        if B is not None:
            raise TypeError("give either a StateSpace or (A, B), not both")
        return np.asarray(sys_or_A.A, dtype=float), np.asarray(sys_or_A.B, dtype=float)
    if hasattr(sys_or_A, "A") and hasattr(sys_or_A, "B") and B is None:
        return np.asarray(sys_or_A.A, dtype=float), np.asarray(sys_or_A.B, dtype=float)
    A = np.asarray(sys_or_A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise ParameterError(f"A must be n x n and B n x m, got shapes {A.shape} and {B.shape}")
    return A, B


def controllable_dimension(A: np.ndarray, B: np.ndarray) -> int:
    """Dimension of the controllable subspace of (A, B).

    By the orthogonal staircase (block Arnoldi) reduction.

    Parameters
    ----------
    A : numpy.ndarray, shape (n, n)
        State matrix.
    B : numpy.ndarray, shape (n, m)
        Input matrix.

    Examples
    --------
    >>> controllable_dimension(np.diag([-1.0, -2.0]), np.array([[1.0], [0.0]]))
    1
    """
    n = A.shape[0]
    tol = n * n * np.finfo(float).eps * max(np.linalg.norm(A, 1), np.linalg.norm(B, 1))
    V = np.zeros((n, 0))
    W = B
    while V.shape[1] < n:
        for _ in range(2):  # Gram-Schmidt twice: orthogonal to working precision
            W = W - V @ (V.T @ W)
        U, s, _ = np.linalg.svd(W, full_matrices=False)
        r = int(np.sum(s > tol))
        if r == 0:
            break
        V = np.hstack([V, U[:, :r]])
        W = A @ U[:, :r]
    return V.shape[1]


def _pbh_margin(A: np.ndarray, B: np.ndarray) -> float:
    n = A.shape[0]
    norms = np.linalg.norm(B, axis=0)
    if not norms.any():
        return 0.0
    a = np.linalg.norm(A, 2) or 1.0
    B = B[:, norms > 0] * (a / norms[norms > 0])  # each input column as large as A: units drop out
    scale = np.linalg.norm(np.hstack([A, B]), 2)
    eye = np.eye(n)
    return min(
        float(np.linalg.svd(np.hstack([A - lam * eye, B]), compute_uv=False)[n - 1]) for lam in np.linalg.eigvals(A)
    ) / float(scale)


def controllability(sys_or_A, B=None) -> Controllability:
    """Controllability of (A, B): rank, PBH margin, ctrb's spectrum.

    The singular values are those of ``control.ctrb``.

    Parameters
    ----------
    sys_or_A : control.StateSpace, Linearization or array_like
        A model with ``A`` and ``B``, or the matrix A (n x n).
    B : array_like, optional
        The matrix B (n x m), when ``sys_or_A`` is A.

    Returns
    -------
    Controllability

    Examples
    --------
    >>> controllability([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]]).rank
    2
    """
    A, B = _ab(sys_or_A, B)
    import control

    C = np.asarray(control.ctrb(A, B), dtype=float)
    sv = np.linalg.svd(C, compute_uv=False)
    return Controllability(
        rank=controllable_dimension(A, B),
        n_states=A.shape[0],
        sigma_min=float(sv[min(C.shape) - 1]),
        sigma_max=float(sv[0]),
        singular_values=sv,
        pbh_margin=_pbh_margin(A, B),
    )


def poles_as_pairs(poles) -> list[list[float]]:
    """Complex poles as ``[[re, im], ...]``, JSON-ready.

    Sorted by real part, then imaginary part.

    Parameters
    ----------
    poles : array_like of complex
        The poles (any shape; flattened).
    """
    z = np.asarray(poles, dtype=complex).ravel()
    z = z[np.lexsort((z.imag, z.real))]
    return [[float(v.real), float(v.imag)] for v in z]
