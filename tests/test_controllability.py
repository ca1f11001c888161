"""The controllability rank: the orthogonal staircase, not the Krylov matrix's numerical rank.

With motor states the continuous hover model of the full Crazyflie has entries 1 / tau_m beside
couplings a thousand times smaller; ``control.ctrb``'s columns then grow as (1 / tau_m)^k and
numpy's rank of it reads 4 of 16 for a pair that the PBH test shows controllable.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from quadx import QuadParams
from quadx.linearize import controllability, controllable_dimension, design_lqr, linearize


@pytest.fixture(scope="module")
def full() -> QuadParams:
    return QuadParams.preset("crazyflie").full()


def _pbh_full_rank(A: np.ndarray, B: np.ndarray) -> bool:
    n = A.shape[0]
    return all(np.linalg.matrix_rank(np.hstack([A - lam * np.eye(n), B])) == n for lam in np.linalg.eigvals(A))


@pytest.mark.parametrize("dt", [None, 0.01, 0.002], ids=["continuous", "100Hz", "500Hz"])
@pytest.mark.parametrize("inputs", ["rotors", "wrench"])
def test_motor_augmented_hover_model_is_controllable_rank_16(full, dt, inputs):
    lin = linearize(full, inputs=inputs)
    sys = lin.state_space(dt)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    c = controllability(sys)
    assert A.shape == (16, 16) and _pbh_full_rank(A, B)
    assert c.rank == c.n_states == 16 and c.controllable
    assert 1e-6 < c.pbh_margin < 1.0
    assert design_lqr(full, dt=dt, inputs=inputs).to_dict()["controllability_rank"] == 16


@pytest.mark.parametrize("dt", [None, 0.01, 0.002], ids=["continuous", "100Hz", "500Hz"])
def test_seed_hover_model_is_rank_12(full, dt):
    for params in (full.seed(), QuadParams.preset("crazyflie"), QuadParams.preset("hummingbird")):
        c = controllability(linearize(params).state_space(dt))
        assert c.rank == c.n_states == 12 and c.pbh_margin > 1e-6
    # the seed model's Krylov matrix is well enough scaled for numpy's rank: the two agree
    lin = linearize(full.seed())
    assert np.linalg.matrix_rank(control.ctrb(lin.A, lin.B)) == 12


def test_the_krylov_matrix_rank_is_what_misread_the_motor_model(full):
    """Why the rank is not numpy's rank of ctrb: 18 decades of singular values on a controllable pair."""
    lin = linearize(full)
    C = np.asarray(control.ctrb(lin.A, lin.B))
    c = controllability(lin)
    assert np.linalg.matrix_rank(C) < 16 and c.rank == 16
    assert c.sigma_max / c.sigma_min > 1e18 and c.sigma_min == pytest.approx(np.linalg.svd(C, compute_uv=False)[-1])


@pytest.mark.parametrize("k", [0, 1, 3, 6, 9])
def test_controllable_dimension_of_a_hidden_kalman_decomposition(k):
    """Oracle: T blockdiag((A_c, B_c) controllable of size k, A_u) T^-1 has a k-dimensional controllable part."""
    rng = np.random.default_rng(k)
    n, m = 9, 2
    A = np.zeros((n, n))
    A[:k, :k] = rng.standard_normal((k, k))
    A[:k, k:] = rng.standard_normal((k, n - k))
    A[k:, k:] = rng.standard_normal((n - k, n - k))
    B = np.zeros((n, m))
    B[:k] = rng.standard_normal((k, m))
    T, _ = np.linalg.qr(rng.standard_normal((n, n)))
    T = T @ np.diag(np.logspace(-1, 1, n))  # a similarity that is not orthogonal
    At, Bt = T @ A @ np.linalg.inv(T), T @ B
    assert controllable_dimension(At, Bt) == k
    c = controllability(At, Bt)
    assert c.rank == k and c.controllable == (k == n)
    assert (c.pbh_margin < 1e-10) == (k < n)


def test_badly_scaled_integrator_chain_is_still_controllable():
    """A chain of 8 integrators behind a fast first-order lag (1 / tau = 1e3): rank 9 however scaled."""
    n = 9
    A = np.diag(np.full(n - 1, 1e-2), 1)
    A[-1, -1] = -1e3
    B = np.zeros((n, 1))
    B[-1, 0] = 1e3
    assert controllable_dimension(A, B) == n
    assert np.linalg.matrix_rank(control.ctrb(A, B)) < n
