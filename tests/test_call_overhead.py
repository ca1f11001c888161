"""The MPC step's fast path equals its general path bit for bit.

The step samples a trajectory through its compiled window (:func:`quadx.reference.reference_window`)
and checks the state in plain floats; a reference without a window of its own takes the general
path, ``reference.evaluate(t + offsets)`` on every call. Both must give the same commands,
states, records and plans to the last bit. How fast either is, is measured by ``quadx bench``
(``call_minus_solve_median_ms``), not here.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quadx.errors import InfeasibleReferenceError, ParameterError
from quadx.model import check_state
from quadx.mpc import NMPC, RTI, LinearMPC
from quadx.names import NX, STATE_INDEX
from quadx.reference import (
    FunctionWindow,
    GenericWindow,
    ThrustCheck,
    check_thrust,
    circle_reference,
    figure8_reference,
    helix_reference,
    hover_reference,
    reference_window,
)
from quadx.sim import run_closed_loop
from quadx.tasks import TASK_B

TRAJECTORIES = {
    "figure8": figure8_reference(),
    "figure8-fast": figure8_reference(0.3, 0.2, 2.5, center=(1.0, -2.0, 3.0), psi=0.7),
    "circle": circle_reference(0.7, 3.0, psi=-2.0),
    "helix": helix_reference(0.5, 4.0, -0.3),
}


class _General:
    """A reference with the protocol's methods only (no ``window``): the step's general path."""

    def __init__(self, reference) -> None:
        self._reference = reference
        self.evaluations = 0

    def __call__(self, t):
        return self._reference(t)

    def sample(self, times):
        return self._reference.sample(times)

    def acceleration(self, times):
        return self._reference.acceleration(times)

    def evaluate(self, times):
        self.evaluations += 1
        return self._reference.evaluate(times)


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
@pytest.mark.parametrize("compiled", [False, "auto"])
def test_a_trajectory_window_is_its_evaluation_bit_for_bit(name, compiled):
    ref = TRAJECTORIES[name]
    rng = np.random.default_rng(7)
    for dt, N in ((0.05, 20), (0.02, 7), (0.1, 1)):
        offsets = dt * np.arange(N + 1)
        window = reference_window(ref, offsets, compiled=compiled)
        assert isinstance(window, FunctionWindow)
        for t in [0.0, 0.05, 1.25, *rng.uniform(-50.0, 500.0, 40), *(k * 0.05 for k in range(0, 400, 37))]:
            times, X, A = window(float(t))
            X_ref, A_ref = ref.evaluate(t + offsets)
            np.testing.assert_array_equal(times, t + offsets)
            np.testing.assert_array_equal(X, X_ref)
            np.testing.assert_array_equal(A, A_ref)


def test_a_held_window_is_not_overwritten():
    ref = figure8_reference()
    window = reference_window(ref, 0.05 * np.arange(11))
    times, X, A = window(1.0)
    again = window(2.0)
    assert again[1] is X  # not held: the next call writes the same arrays
    np.testing.assert_array_equal(X, ref.sample(2.0 + 0.05 * np.arange(11)))
    window.hold()
    for t in (3.0, 4.0, 5.0):  # however many calls follow
        later = window(t)
        assert later[1] is not X
    np.testing.assert_array_equal(X, ref.sample(2.0 + 0.05 * np.arange(11)))
    np.testing.assert_array_equal(times, 2.0 + 0.05 * np.arange(11))
    np.testing.assert_array_equal(later[1], ref.sample(5.0 + 0.05 * np.arange(11)))
    times, X, A = window(6.0, acceleration=False)
    assert A is None


def test_other_references_take_the_general_window():
    ref = hover_reference((0.0, 1.0, 2.0), psi=0.5)
    window = reference_window(ref, [0.0, 0.1, 0.2])
    assert isinstance(window, GenericWindow)
    times, X, A = window(3.0)
    np.testing.assert_array_equal(X, ref.sample(times))
    np.testing.assert_array_equal(A, np.zeros((3, 3)))
    general = _General(figure8_reference())
    times, X, A = reference_window(general, [0.0, 0.1])(1.0, acceleration=False)
    assert A is None and general.evaluations == 0  # sample only: no acceleration asked for
    with pytest.raises(ParameterError, match="offsets must be a finite, non-decreasing"):
        reference_window(ref, [0.0, -0.1])


def test_the_thrust_check_of_new_rows_is_check_thrust(crazyflie):
    check = ThrustCheck(crazyflie)
    times = np.arange(12) * 0.1
    a = np.zeros((12, 3))
    a[9, 2] = 100.0  # far beyond the rotors
    for start in (0, 5, 9):
        with pytest.raises(InfeasibleReferenceError) as fast:
            check.rows(times, a, start)
        with pytest.raises(InfeasibleReferenceError) as plain:
            check_thrust(crazyflie, times[start:], a[start:])
        assert str(fast.value) == str(plain.value) and "at t = 0.9 s" in str(fast.value)
    check.rows(times, a, 10)  # the bad row is before the new ones
    a[:] = 0.0
    a[7:, 0] = 60.0  # sideways, from t = 0.7 s on
    for start in (0, 6):  # the numpy branch (more than a few rows) and the float one
        with pytest.raises(InfeasibleReferenceError, match=r"at t = 0\.7 s") as fast:
            check.rows(times, a, start)
        with pytest.raises(InfeasibleReferenceError) as plain:
            check_thrust(crazyflie, times[start:], a[start:])
        assert str(fast.value) == str(plain.value)


def _controllers():
    task = TASK_B
    return {
        "rti": lambda p, r: RTI(p, r, settings=task.rti_settings(), fallback="lqr"),
        "linear-mpc-osqp": lambda p, r: LinearMPC(
            p, r, settings=dataclasses.replace(task.linear_mpc_settings(), qp_solver="osqp"), fallback="lqr"
        ),
        "linear-mpc-das": lambda p, r: LinearMPC(p, r, settings=task.linear_mpc_settings(), fallback="lqr"),
        "nmpc": lambda p, r: NMPC(p, r, settings=task.nmpc_settings(), fallback="lqr"),
    }


#: Record fields that are not wall times; the timing keys of ``extra`` are compared by name only.
_RECORD_FIELDS = ("status", "success", "iterations", "fallback", "saturated", "at_limit")


@pytest.mark.parametrize(
    "name, model",
    [("rti", "seed"), ("linear-mpc-osqp", "seed"), ("linear-mpc-das", "seed"), ("nmpc", "seed"), ("rti", "full"),
     ("linear-mpc-osqp", "full"), ("linear-mpc-das", "full")],
)  # fmt: skip
def test_the_fast_path_flies_the_general_path_bit_for_bit(name, model):
    """Task B's figure-eight (80 steps; 40 for the NMPC and the 16-state model): commands, states, records, plan."""
    params, x0 = TASK_B.params(), TASK_B.x0()
    if model == "full":  # motor states: the MPCs predict with 16 states and check them with check_state
        params = params.full()
    steps = 40 if name == "nmpc" or model == "full" else 80
    runs = {}
    for path, reference in (("fast", TASK_B.reference()), ("general", _General(TASK_B.reference()))):
        mpc = _controllers()[name](params, reference)
        res = run_closed_loop(params, mpc, x0, steps * TASK_B.dt, TASK_B.dt, reference=TASK_B.reference())
        runs[path] = (mpc, res)
    (fast, a), (general, b) = runs["fast"], runs["general"]
    assert isinstance(fast._window_of[1], FunctionWindow) and isinstance(general._window_of[1], GenericWindow)
    assert general.reference.evaluations >= 1  # the general path did evaluate its reference
    np.testing.assert_array_equal(a.U, b.U)
    np.testing.assert_array_equal(a.X, b.X)
    assert a.metrics["rmse_m"] == b.metrics["rmse_m"]
    assert len(a.records) == len(b.records) == steps
    for ra, rb in zip(a.records, b.records, strict=True):
        assert [getattr(ra, f) for f in _RECORD_FIELDS] == [getattr(rb, f) for f in _RECORD_FIELDS]
        assert set(ra.extra) == set(rb.extra) and {"call_s", "window_s", "checks_s"} <= set(ra.extra)
        assert ra.extra.get("active_bounds") == rb.extra.get("active_bounds")
        assert 0.0 < ra.extra["checks_s"] < ra.extra["window_s"]
        assert ra.solve_s + ra.extra["window_s"] <= ra.extra["call_s"]
    pa, pb = fast.prediction, general.prediction
    for field in ("t", "X", "U", "X_ref"):
        np.testing.assert_array_equal(getattr(pa, field), getattr(pb, field))


def test_a_prediction_outlives_later_steps():
    """The plan's window is held, and a prediction read out is a copy the later steps leave alone."""
    params, ref = TASK_B.params(), TASK_B.reference()
    mpc = _controllers()["linear-mpc-das"](params, ref)
    x = TASK_B.x0()
    mpc(0.0, x)
    first = mpc.prediction
    expected = ref.sample(0.05 * np.arange(21))
    np.testing.assert_array_equal(first.X_ref, expected)
    for k in range(1, 5):
        mpc(k * 0.05, x)
    np.testing.assert_array_equal(first.X_ref, expected)
    np.testing.assert_array_equal(mpc.prediction.X_ref, ref.sample(0.2 + 0.05 * np.arange(21)))


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.full(NX, np.nan), "non-finite"),
        (np.r_[np.zeros(NX - 1), np.inf], "non-finite"),
        (np.zeros(NX + 1), "shape"),
        (np.zeros((1, NX)), "shape"),
        (
            np.r_[np.zeros(STATE_INDEX["theta"]), math.radians(89.5), np.zeros(NX - STATE_INDEX["theta"] - 1)],
            "singularity",
        ),
    ],
)
def test_the_state_check_in_floats_raises_as_check_state(crazyflie, bad, match):
    mpc = _controllers()["linear-mpc-das"](crazyflie, hover_reference((0.0, 0.0, 1.0)))
    with pytest.raises(ParameterError, match=match) as fast:
        mpc(0.0, bad)
    with pytest.raises(ParameterError) as plain:
        check_state(bad, name="x")
    assert str(fast.value) == str(plain.value)


def test_the_state_check_in_floats_returns_what_check_state_returns(crazyflie):
    mpc = _controllers()["linear-mpc-das"](crazyflie, hover_reference((0.0, 0.0, 1.0)))
    x = np.arange(NX) * 0.01
    assert mpc._checked_state(x) is x and check_state(x, name="x") is x
    huge = np.full(NX, 1e308)  # finite entries whose sum overflows: looked at closer, and passed
    huge[STATE_INDEX["theta"]] = 0.0
    np.testing.assert_array_equal(mpc._checked_state(huge), check_state(huge, name="x"))
    strided = np.arange(2 * NX, dtype=float)[::2] * 0.01
    as_list = (np.arange(NX) * 0.01).tolist()
    for y in (strided, as_list, x.astype(np.float32), x.astype(">f8"), x.reshape(1, NX)[0]):
        fast, plain = mpc._checked_state(y), check_state(y, name="x")
        np.testing.assert_array_equal(fast, plain)
        assert fast.dtype == plain.dtype and fast.flags.c_contiguous


@pytest.mark.parametrize("compiled", [False, "auto"])
def test_the_shooting_read_out_is_numpys_bit_for_bit(compiled):
    from quadx.mpc._step import ShootingReadout, shooting_inputs

    rti = _controllers()["rti"](TASK_B.params(), TASK_B.reference())
    N, ocp = rti.settings.N, rti.ocp
    w = np.zeros(ocp.n_w)
    readout = ShootingReadout(ocp, N, w, compiled=compiled)
    rng = np.random.default_rng(3)
    w[:] = rng.normal(size=w.size)
    finite, U, copy = readout()
    assert finite and copy is not w
    np.testing.assert_array_equal(U, shooting_inputs(ocp, N, w.copy()))
    np.testing.assert_array_equal(copy, w)
    readout.keep()  # the next read-out writes the other arrays
    kept = (U.copy(), copy.copy())
    w[:] = rng.normal(size=w.size)
    finite, U2, copy2 = readout()
    assert U2 is not U and copy2 is not copy
    np.testing.assert_array_equal(U, kept[0])
    np.testing.assert_array_equal(copy, kept[1])
    np.testing.assert_array_equal(U2, shooting_inputs(ocp, N, w.copy()))
    w[5] = np.nan
    assert not readout()[0]
    w[5] = 1e200  # w . w overflows, yet every entry is finite
    assert readout()[0]


def test_a_record_copy_is_the_record():
    """The closed loop keeps each step's record by :meth:`StepRecord.copy`, as dataclasses.replace would."""
    from quadx.sim import StepRecord

    rec = StepRecord("ok", True, 3, 1e-4, "lqr", True, False, {"call_s": 2e-4})
    copy = rec.copy()
    assert copy is not rec and copy == rec == dataclasses.replace(rec)
    assert copy.at_limit and copy.extra is rec.extra  # the constructor's rule was applied once; extra shared
    copy.status = "changed"
    assert rec.status == "ok"
