"""Integrators: measured convergence orders, CVODES agreement, rollouts equal repeated steps."""

from __future__ import annotations

import numpy as np
import pytest

from quadx.model import build_model, make_step, rollout, simulate


def _manoeuvre(params, n, t_end):
    """A smooth attitude manoeuvre: differential rotor speeds that roll, pitch and yaw at once."""
    t = (np.arange(n) + 0.5) * t_end / n
    U = np.full((n, 4), params.omega_h)
    U += 40 * np.column_stack([np.sin(3 * t), -np.sin(3 * t + 0.4), np.cos(2 * t), -np.cos(2 * t) + 0.3])
    return U


def _reference(params, x0):
    """RK4 with 1024 substeps per interval over the input (64 intervals, 0.5 s): error ~1e-15."""
    U = _manoeuvre(params, 64, 0.5)
    return simulate(params, x0, U, 0.5 / 64, "rk4", substeps=1024, compiled=False)[-1], U


@pytest.mark.parametrize(("method", "order"), [("euler", 1), ("rk4", 4)])
def test_measured_convergence_order(crazyflie, method, order):
    x0 = np.zeros(12)
    x0[3:6] = [0.5, -0.2, 0.1]
    ref, U = _reference(crazyflie, x0)
    errors, hs = [], []
    subs = [1, 2, 4, 8] if method == "rk4" else [8, 16, 32, 64]
    for s in subs:
        x_end = simulate(crazyflie, x0, U, 0.5 / 64, method, substeps=s, compiled=False)[-1]
        errors.append(np.linalg.norm(x_end - ref))
        hs.append(0.5 / 64 / s)
    slope = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    assert slope == pytest.approx(order, abs=0.25), (errors, slope)


def test_cvodes_agrees_with_fine_rk4(crazyflie):
    x0 = np.zeros(12)
    ref, U = _reference(crazyflie, x0)
    adaptive = simulate(crazyflie, x0, U, 0.5 / 64, "cvodes")[-1]
    assert np.abs(adaptive - ref).max() < 1e-7 * np.abs(ref).max()
    assert np.abs(ref[6:9]).max() > 0.05  # the manoeuvre really rotated the vehicle


def test_rollout_equals_repeated_steps(crazyflie):
    model = build_model(crazyflie)
    step = make_step(model.f, 0.01, "rk4", 2)
    U = _manoeuvre(crazyflie, 30, 0.3)
    x = np.zeros(12)
    X_loop = []
    for k in range(30):
        x = np.array(step(x, U[k], model.p)).ravel()
        X_loop.append(x)
    X_roll = np.array(rollout(step, 30)(np.zeros(12), U.T, model.p)).T
    np.testing.assert_array_equal(X_roll, np.array(X_loop))


def test_make_step_rejects_bad_arguments(crazyflie):
    model = build_model(crazyflie)
    with pytest.raises(ValueError, match="dt"):
        make_step(model.f, -0.1, "rk4", 1)
    with pytest.raises(ValueError, match="substeps"):
        make_step(model.f, 0.1, "rk4", 0)
    with pytest.raises(ValueError, match="method"):
        make_step(model.f, 0.1, "rk45", 1)
    with pytest.raises(ValueError, match="n_steps"):
        rollout(make_step(model.f, 0.1, "rk4", 1), 0)
