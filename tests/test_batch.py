"""Batch rollouts equal the sequential simulation of each vehicle."""

from __future__ import annotations

import numpy as np
import pytest

from quadx.campaign import simulate_batch
from quadx.errors import ParameterError
from quadx.linearize import LQRController, design_lqr
from quadx.model import simulate
from quadx.sim import run_closed_loop, vehicle_lost

M, N, DT = 6, 50, 0.01


def _inputs(params, rng):
    x0 = np.zeros((M, 12))
    x0[:, 0:3] = rng.uniform(-0.5, 0.5, (M, 3))
    x0[:, 6:8] = rng.uniform(-0.2, 0.2, (M, 2))
    U = params.omega_h + rng.uniform(-20.0, 20.0, (M, N, 4))
    return x0, U


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_open_loop_equals_simulate(crazyflie, threads):
    rng = np.random.default_rng(0)
    x0, U = _inputs(crazyflie, rng)
    res = simulate_batch(crazyflie, x0, U, DT, threads=threads)
    assert res.X.shape == (M, N + 1, 12) and not res.diverged.any()
    for i in range(M):
        # equal but for the last bit of a few sin/cos (BATCH_FLAGS)
        np.testing.assert_allclose(
            res.X[i], simulate(crazyflie, x0[i], U[i], DT, compiled=True), rtol=1e-12, atol=1e-14
        )


def test_batch_per_vehicle_params_equals_simulate(crazyflie):
    rng = np.random.default_rng(1)
    x0, U = _inputs(crazyflie, rng)
    plist = [crazyflie.with_(m=crazyflie.m * f, c_T=crazyflie.c_T * g) for f, g in rng.uniform(0.9, 1.1, (M, 2))]
    res = simulate_batch(plist, x0, U, DT, threads=2)
    for i in range(M):
        np.testing.assert_allclose(res.X[i], simulate(plist[i], x0[i], U[i], DT), rtol=1e-12, atol=1e-12)


def test_batch_shared_inputs_and_vm_path(crazyflie):
    rng = np.random.default_rng(2)
    x0, U = _inputs(crazyflie, rng)
    res = simulate_batch(crazyflie, x0, U[0], DT, compiled=False)
    for i in range(M):
        np.testing.assert_allclose(res.X[i], simulate(crazyflie, x0[i], U[0], DT), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize(
    ("settings", "inputs"),
    [({}, "rotors"), ({"max_position_error_m": 0.4}, "rotors"), ({"yaw_scheduling": False}, "rotors"), ({}, "wrench")],
)
def test_batch_lqr_equals_closed_loop_runner(crazyflie, settings, inputs):
    """Each vehicle of the batch flies what run_closed_loop flies with its own LQRController:
    non-zero target yaws that differ per vehicle (some a wrap away from the start), a position
    cap that is active, a design at a non-zero yaw."""
    rng = np.random.default_rng(3)
    x0, _ = _inputs(crazyflie, rng)
    x0[:, 8] = rng.uniform(-3.0, 3.0, M)
    design = design_lqr(crazyflie, psi=0.3, inputs=inputs)
    ctrl = LQRController(design, **settings)
    targets = np.zeros((M, 12))
    targets[:, 0:3] = rng.uniform(-1.0, 1.0, (M, 3))
    targets[:, 8] = [0.0, 0.5, -1.0, 2.5, -3.0, 3.1]
    assert len(np.unique(targets[:, 8])) == M
    res = simulate_batch(crazyflie, x0, dt=DT, n_steps=N, controller=ctrl, x_ref=targets)
    assert res.U.shape == (M, N, 4) and not res.diverged.any()
    flipped = (vehicle_lost(res.X) == 2).any(axis=1)
    for i in range(M):
        one = run_closed_loop(crazyflie, LQRController(design, reference=targets[i], **settings), x0[i], N * DT, DT)
        assert one.diverged == flipped[i], one.message  # the runner stops where the batch vehicle flips
        k = len(one.U)
        np.testing.assert_allclose(res.U[i, :k], one.U, rtol=1e-11, atol=1e-9)
        np.testing.assert_allclose(res.X[i, : k + 1], one.X, rtol=1e-10, atol=1e-9)
    if settings.get("yaw_scheduling", True):  # the yaw goes to the target the short way
        assert not flipped.any()
        np.testing.assert_allclose(np.cos(res.X[:, -1, 8] - targets[:, 8]), 1.0, atol=0.05)
    else:  # a yaw error near pi swung the long way round flips vehicles over: a crash
        assert flipped.any() and not flipped.all()


def test_batch_rejects_bad_input(crazyflie):
    x0 = np.zeros((2, 12))
    with pytest.raises(ParameterError, match="u"):
        simulate_batch(crazyflie, x0, np.full((2, 5, 4), crazyflie.omega_max * 2), DT)
    with pytest.raises(ParameterError, match="x0"):
        simulate_batch(crazyflie, np.zeros((2, 11)), np.full((5, 4), crazyflie.omega_h), DT)
    U = np.full((2, 5, 4), crazyflie.omega_h)
    U[1, 2, 3] = np.nan
    with pytest.raises(ParameterError, match=r"u\[1\]"):
        simulate_batch(crazyflie, x0, U, DT)
    bad = x0.copy()
    bad[1, 7] = 1.6
    with pytest.raises(ParameterError, match=r"x0\[1\]"):
        simulate_batch(crazyflie, bad, np.full((5, 4), crazyflie.omega_h), DT)


def test_batch_flags_diverged_vehicles(crazyflie):
    x0 = np.zeros((3, 12))
    U = np.full((3, 400, 4), crazyflie.omega_h)
    U[1, :, [0, 1]] += 300.0  # front rotors faster: a hard pitch: this one reaches the Euler singularity
    res = simulate_batch(crazyflie, x0, U, DT)
    assert res.diverged.tolist() == [False, True, False]


def test_sim_batch_benchmark_quick():
    from quadx.bench import run_benchmarks

    (res,) = run_benchmarks(["sim/batch"], quick=True)["results"]
    assert res["name"] == "sim/batch" and res["vehicle_steps_per_s"] > 0
    assert set(res["baselines"]) >= {"one_thread_vehicle_steps_per_s", "lqr_closed_loop_vehicle_steps_per_s"}
    assert all(v > 0 for v in res["baselines"].values() if isinstance(v, float))


def test_batch_rollout_function_takes_the_law_or_a_plain_gain_tuple(crazyflie):
    """The legacy (K, u_h, omega_min, omega_max) tuple is the law with that gain at every yaw."""
    from quadx.campaign import batch_rollout_function
    from quadx.linearize import LQRLaw

    ctrl = LQRController(design_lqr(crazyflie), yaw_scheduling=False)
    law = ctrl.law
    assert law == LQRLaw.of(ctrl) and hash(law) == hash(LQRLaw.of(ctrl))
    plain = (ctrl.K, ctrl.u_h, crazyflie.omega_min, crazyflie.omega_max)
    rng = np.random.default_rng(5)
    x0, x_ref = rng.uniform(-0.3, 0.3, (12, 2)), np.zeros((12, 2))
    x_ref[8] = [0.4, -2.0]
    outs = [
        batch_rollout_function(crazyflie, DT, 10, 2, lqr=lqr, threads=1, compiled=False)(x0, x_ref)
        for lqr in (law, plain)
    ]
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
