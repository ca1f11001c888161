"""Rotations and Euler-rate maps, EQ 3.0.1-3.0.6 (errata E1, E2)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from quadx.model import (
    body_rates_from_euler_rates,
    euler_rates_from_body_rates,
    rot_x,
    rot_y,
    rot_z,
    rotation_zyx,
)

angle = st.floats(-np.pi, np.pi, allow_nan=False)
pitch = st.floats(-1.5, 1.5, allow_nan=False)  # |theta| < 86 deg


def _np(m) -> np.ndarray:
    return np.array(m, dtype=float)


@settings(max_examples=200, deadline=None)
@given(angle, pitch, angle)
def test_rotation_is_orthonormal_with_det_one(phi, theta, psi):
    R = _np(rotation_zyx(phi, theta, psi))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert abs(np.linalg.det(R) - 1.0) < 1e-14


@settings(max_examples=200, deadline=None)
@given(angle, pitch, angle)
def test_written_out_rotation_equals_rz_ry_rx(phi, theta, psi):
    product = _np(rot_z(psi)) @ _np(rot_y(theta)) @ _np(rot_x(phi))
    np.testing.assert_allclose(_np(rotation_zyx(phi, theta, psi)), product, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(angle, pitch)
def test_euler_rate_maps_are_inverses(phi, theta):
    W = _np(euler_rates_from_body_rates(phi, theta))
    W_inv = _np(body_rates_from_euler_rates(phi, theta))
    np.testing.assert_allclose(W @ W_inv, np.eye(3), atol=1e-12 / np.cos(theta) ** 2)
    np.testing.assert_allclose(W_inv @ W, np.eye(3), atol=1e-12 / np.cos(theta) ** 2)


def test_euler_rates_match_the_rotation_kinematics():
    """dR/dt = R [omega]x: the Euler-rate map is the one that makes R(angles(t)) rotate at omega."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        ang = rng.uniform([-1, -1.2, -3], [1, 1.2, 3])
        omega = rng.normal(size=3)
        dang = _np(euler_rates_from_body_rates(ang[0], ang[1])) @ omega
        h = 1e-6
        dR = (_np(rotation_zyx(*(ang + h * dang))) - _np(rotation_zyx(*(ang - h * dang)))) / (2 * h)
        R = _np(rotation_zyx(*ang))
        skew = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
        np.testing.assert_allclose(dR, R @ skew, atol=1e-8)
