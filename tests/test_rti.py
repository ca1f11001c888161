"""The real-time-iteration NMPC with real HPIPM: the IPOPT NMPC as oracle, tracking, failures."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from quadx.errors import ParameterError
from quadx.mpc import (
    DEFAULT_Q,
    NMPC,
    RTI,
    LinearMPCSettings,
    NMPCSettings,
    RTISettings,
    figure8_reference,
    point_reference,
)
from quadx.sim import run_closed_loop

DT = 0.05
Q = np.diag(DEFAULT_Q)
#: Benchmark task B's problem, for the RTI and (converged tightly) for the IPOPT NMPC oracle.
SETTINGS = RTISettings(Q=Q, R=1e-6, Q_e=10 * Q)
NMPC_SETTINGS = NMPCSettings(Q=Q, R=1e-6, Q_e=10 * Q, tol=1e-10)
#: Task B's RMSE (m) of the RTI on HPIPM at qp_tol 1e-4 (quadx bench, rti-hpipm/task-b; rti/task-b
#: before the default QP solver became the exact Riccati active set), unchanged by the shared step.
TASK_B_HPIPM_RMSE_M = 0.07145355017832716
#: The same with the QPs solved exactly (rti/task-b, the default "auto": the Riccati active set).
TASK_B_EXACT_RMSE_M = 0.07145122164401307


def _state() -> np.ndarray:
    x = np.zeros(12)
    x[[0, 1, 2, 3, 6, 7, 10]] = [0.1, -0.05, 1.05, 0.2, 0.05, -0.08, 0.3]
    return x


@pytest.fixture(scope="module")
def rti(crazyflie) -> RTI:
    return RTI(crazyflie, figure8_reference(), settings=SETTINGS, fallback=None)


def test_iterated_to_convergence_it_is_the_ipopt_solution(crazyflie, rti):
    """Gauss-Newton SQP on a fixed state converges to the NLP's KKT point: IPOPT's solution."""
    ref = figure8_reference()
    nmpc = NMPC(crazyflie, ref, settings=NMPC_SETTINGS, fallback=None)
    t, x = 0.7, _state()
    nmpc(t, x)
    assert nmpc.last_step.success
    rti.reset()
    plan = rti.solve_sqp(t, x, max_iter=60, tol=1e-10)
    np.testing.assert_allclose(plan.U, nmpc.prediction.U, rtol=1e-6, atol=1e-2)  # rad/s, the QP tolerance
    np.testing.assert_allclose(plan.X, nmpc.prediction.X, atol=1e-5)


def test_near_a_rotor_limit_a_tight_qp_tolerance_reaches_the_ipopt_solution(crazyflie):
    """The NMPC plans a rotor 35 rad/s below omega_max here; the barrier of a loose QP stays off it."""
    ref = figure8_reference()
    x = np.zeros(12)
    x[[2, 6]] = [1.02, 0.05]
    nmpc = NMPC(crazyflie, ref, settings=NMPC_SETTINGS, fallback=None)
    nmpc(0.3, x)
    assert nmpc.prediction.U.max() > crazyflie.omega_max - 50
    hpipm = replace(SETTINGS, qp_solver="hpipm-direct")
    tight = RTI(crazyflie, ref, settings=replace(hpipm, qp_tol=1e-8), fallback=None)
    np.testing.assert_allclose(tight.solve_sqp(0.3, x).U, nmpc.prediction.U, atol=1e-3)
    loose = RTI(crazyflie, ref, settings=hpipm, fallback=None).solve_sqp(0.3, x)
    assert 1.0 < np.abs(loose.U - nmpc.prediction.U).max() < 50.0
    # the default's QPs are exact (the Riccati active set): IPOPT's plan without a barrier's offset
    exact = RTI(crazyflie, ref, settings=SETTINGS, fallback=None)
    assert exact.settings.qp_solver == "riccati"
    np.testing.assert_allclose(exact.solve_sqp(0.3, x).U, nmpc.prediction.U, atol=1e-5)  # measured 1.3e-7


@pytest.mark.parametrize("qp_solver", ["riccati", "hpipm-direct", "hpipm"])
def test_figure_eight_is_tracked_as_well_as_the_nmpc(crazyflie, rti, qp_solver, fly_task_b):
    """Task B: RMSE within 10 % of the converged IPOPT NMPC's 0.0691 m, no fallbacks."""
    if qp_solver != rti.settings.qp_solver:
        rti = RTI(crazyflie, figure8_reference(), settings=replace(SETTINGS, qp_solver=qp_solver))
    res, rmse = fly_task_b(rti)
    assert rmse < 1.1 * 0.0691
    assert rti.n_fallbacks == 0 and res.metrics["fallbacks"] == 0
    assert all(r.success and 1 <= r.iterations <= 10 for r in res.records)
    assert all(r.solve_s == r.extra["prepare_s"] + r.extra["feedback_s"] for r in res.records)
    assert all(r.extra["call_s"] >= r.solve_s for r in res.records)
    if qp_solver == "hpipm-direct":  # the split of the feedback phase
        assert all(r.extra["qp_copy_s"] + r.extra["qp_solve_s"] <= r.extra["feedback_s"] for r in res.records)
        assert rmse == pytest.approx(TASK_B_HPIPM_RMSE_M, abs=1e-6)  # the shared step changed nothing
    if qp_solver == "riccati":  # the default; task B never reaches a rotor bound: one pass per QP
        assert rti.settings.qp_solver == "riccati"
        assert all(r.extra["qp_solve_s"] <= r.extra["feedback_s"] for r in res.records)
        assert all(r.iterations == 1 and r.extra["qp_active"] == 0 == r.extra["qp_capped"] for r in res.records)
        assert rmse == pytest.approx(TASK_B_EXACT_RMSE_M, abs=1e-9)


def test_preparation_before_the_state_gives_the_same_step(crazyflie, rti):
    x = _state()
    rti.reset()
    rti(0.0, x)
    twin = RTI(crazyflie, figure8_reference(), settings=SETTINGS, fallback=None)
    twin(0.0, x)
    rti.prepare(DT)  # before the state of t = dt is known
    np.testing.assert_allclose(rti(DT, x), twin(DT, x), rtol=1e-12)


def test_step_function_for_codegen_matches_the_controller(crazyflie, rti):
    x = _state()
    rti.reset()
    u = rti(0.3, x)
    step = rti.functions.step_function(rti.ocp)
    w_cold = np.zeros(rti.ocp.n_w)
    for k in range(SETTINGS.N + 1):
        w_cold[k * 16 : k * 16 + 12] = x
    ref = figure8_reference().sample(0.3 + DT * np.arange(SETTINGS.N + 1)).ravel()
    u0, w_next, _ = step(w_cold, ref, x, 0)
    # The generated form solves the QP with CasADi's hpipm plugin (to qp_tol 1e-4), the
    # controller exactly: equal to the plugin's tolerance.
    np.testing.assert_allclose(np.asarray(u0).ravel(), u, atol=1e-2)
    np.testing.assert_allclose(np.asarray(w_next).ravel(), rti._buf.w, atol=1e-4)


def test_forced_qp_failure_is_survived_and_counted(crazyflie):
    ref = figure8_reference()
    rti = RTI(crazyflie, ref, settings=replace(SETTINGS, qp_solver="hpipm-direct", qp_max_iter=1))
    x0 = np.zeros(12)
    x0[2] = 1.0
    res = run_closed_loop(crazyflie, rti, x0, 20 * DT, DT, reference=ref)
    assert len(res.records) == 20 and not res.diverged
    assert all(not r.success and r.fallback == "lqr" and r.status.startswith("QP failed") for r in res.records)
    assert rti.n_failures == rti.n_fallbacks == 20 == res.metrics["fallbacks"]


def test_bad_arguments_are_named(crazyflie):
    with pytest.raises(ParameterError, match=r"RTISettings\.qp_solver"):
        RTISettings(qp_solver="qpoases")
    with pytest.raises(ParameterError, match=r"RTISettings\.hpipm_mode"):
        RTISettings(hpipm_mode="fast")
    with pytest.raises(ParameterError, match="settings must be an RTISettings, got LinearMPCSettings"):
        RTI(crazyflie, settings=LinearMPCSettings())
    with pytest.raises(ParameterError, match=r"RTISettings\.qp_warm_start must be True or False"):
        RTISettings(qp_warm_start=1)
    with pytest.raises(ParameterError, match=r"RTISettings\.dt must be a positive finite number"):
        RTISettings(dt="0.05")
    with pytest.raises(ParameterError, match=r"RTISettings\.qp_max_iter"):
        RTISettings(qp_max_iter=-1)


def test_an_nmpc_problem_is_deprecated_and_accepted_only_without_ipopt_fields(crazyflie):
    """The RTI uses an NMPCSettings' problem (with a warning naming RTISettings); a set IPOPT
    field would be ignored, so it is an error."""
    problem = NMPCSettings(N=8, Q=Q, R=1e-6, Q_e=10 * Q)
    with pytest.warns(DeprecationWarning, match=r"pass settings=RTISettings\(\.\.\.\)") as caught:
        rti = RTI(crazyflie, figure8_reference(), settings=problem, rti=RTISettings(qp_tol=1e-6), fallback=None)
    assert caught[0].filename == __file__  # attributed to the caller
    converted = RTISettings.from_nmpc(problem, RTISettings(qp_tol=1e-6))  # the replacement, silent
    assert converted.N == 8 and converted.qp_tol == 1e-6
    assert isinstance(rti.settings, RTISettings) and rti.settings.N == 8 and rti.settings.qp_tol == 1e-6
    np.testing.assert_array_equal(rti.settings.Q_e, problem.Q_e)
    twin = RTI(crazyflie, figure8_reference(), settings=RTISettings(N=8, Q=Q, R=1e-6, Q_e=10 * Q, qp_tol=1e-6))
    np.testing.assert_array_equal(rti(0.1, _state()), twin(0.1, _state()))
    with (
        pytest.warns(DeprecationWarning),
        pytest.raises(ParameterError, match=r"does not use NMPCSettings\.tol, NMPCSettings\.max_iter"),
    ):
        RTI(crazyflie, settings=NMPCSettings(tol=1e-8, max_iter=5))
    with pytest.raises(ParameterError, match="rti= goes with an NMPCSettings"):
        RTI(crazyflie, settings=RTISettings(), rti=RTISettings())


def test_tilt_limit_holds_in_closed_loop(crazyflie):
    """The tilt box is a state bound of the QP; one SQP step per sample keeps it to a few 0.1 deg."""
    from quadx.sim import tilt_deg

    ref = point_reference((1.0, 1.0, 1.0))
    rti = RTI(crazyflie, ref, settings=RTISettings(Q_e=10 * Q, tilt_max_deg=10.0))
    res = run_closed_loop(crazyflie, rti, np.zeros(12), 40 * DT, DT, reference=ref)
    assert rti.n_fallbacks == 0
    assert tilt_deg(res.X).max() <= 10.5
