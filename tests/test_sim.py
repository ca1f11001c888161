"""The closed-loop runner on the nonlinear model: consistency with the open-loop rollout, metrics,
limits, divergence, references, and the LQR flying it back to hover."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadx.errors import ParameterError
from quadx.linearize import LQRController, design_lqr
from quadx.model import simulate
from quadx.sim import (
    LOST_REASONS,
    ClosedLoopResult,
    Controller,
    OpenLoop,
    StepRecord,
    hover_reference,
    point_reference,
    run_closed_loop,
    step_reference,
    tilt_deg,
    vehicle_lost,
)


def hover_state(**values) -> np.ndarray:
    from quadx.names import STATE_INDEX

    x = np.zeros(12)
    for k, v in values.items():
        x[STATE_INDEX[k]] = v
    return x


def test_open_loop_matches_the_model_rollout(crazyflie):
    """The runner's plant is the model's RK4 step: same states as quadx.model.simulate."""
    u = np.full(4, crazyflie.omega_h)
    u[[0, 2]] += 3.0  # a slow climb spinning up in yaw
    x0 = hover_state(x=0.3, dz=0.1, phi=0.05)
    res = run_closed_loop(crazyflie, OpenLoop(crazyflie, u), x0, 1.0, 0.01)
    X = simulate(crazyflie, x0, np.tile(u, (100, 1)), 0.01, "rk4", compiled=False)
    np.testing.assert_allclose(res.X, X, rtol=1e-13, atol=1e-13)
    assert res.t.shape == (101,) and res.U.shape == (100, 4) and len(res.records) == 100


def test_open_loop_hover_stays(crazyflie):
    res = run_closed_loop(crazyflie, OpenLoop(crazyflie), hover_state(z=2.0), 2.0, 0.02)
    assert np.abs(res.X - res.X[0]).max() < 1e-12
    m = res.metrics
    assert m["rmse_m"] < 1e-12 and m["settling_time_s"] == 0.0 and m["saturation_fraction"] == 0.0
    assert m["final_state"]["z"] == pytest.approx(2.0)


def test_lqr_is_a_controller(lqr_design):
    assert isinstance(LQRController(lqr_design), Controller)
    assert isinstance(OpenLoop(lqr_design.params), Controller)


@pytest.mark.parametrize(
    "x0",
    [hover_state(x=1.0), hover_state(y=-1.0), hover_state(z=1.0), hover_state(x=1.0, y=1.0, z=1.0) / math.sqrt(3)],
    ids=["x+1m", "y-1m", "z+1m", "xyz-1m"],
)
def test_lqr_returns_to_hover_from_a_1m_offset(crazyflie, lqr_design, x0):
    res = run_closed_loop(crazyflie, LQRController(lqr_design), x0, 5.0, 0.01)
    assert not res.diverged and res.converged(1e-3)
    assert res.metrics["final_position_error_m"] < 1e-3
    assert np.abs(res.X[-1, 6:]).max() < 1e-3  # level and at rest
    assert res.metrics["settling_time_s"] < 3.0


@pytest.mark.parametrize(
    "x0",
    [hover_state(phi=math.radians(20)), hover_state(theta=math.radians(-20)),
     hover_state(phi=math.radians(14.2), theta=math.radians(14.2))],
    ids=["roll20", "pitch-20", "diag20"],
)  # fmt: skip
def test_lqr_recovers_from_a_20deg_tilt(crazyflie, lqr_design, x0):
    assert tilt_deg(x0)[0] == pytest.approx(20.0, abs=0.1)
    res = run_closed_loop(crazyflie, LQRController(lqr_design), x0, 5.0, 0.01)
    assert res.converged(1e-3)
    assert tilt_deg(res.X[-1])[0] < 0.01
    assert res.metrics["max_tilt_deg"] < 30.0


def test_point_step_settles(crazyflie, lqr_design):
    ref = point_reference((1.0, 1.0, 1.0))
    res = run_closed_loop(crazyflie, LQRController(lqr_design, reference=ref), np.zeros(12), 5.0, 0.01)
    m = res.metrics
    assert m["settling_time_s"] is not None and m["settling_time_s"] < 3.0
    assert m["final_position_error_m"] < 1e-3
    np.testing.assert_allclose(res.X_ref[:, :3], np.ones((res.t.size, 3)))


def test_step_reference_settles_after_the_step(crazyflie, lqr_design):
    ref = step_reference((0.0, 1.0, 0.5), t_step=1.0)
    res = run_closed_loop(crazyflie, LQRController(lqr_design, reference=ref), np.zeros(12), 4.0, 0.01)
    assert np.abs(res.X[res.t < 1.0]).max() < 1e-12  # nothing moves before the step
    st = res.metrics["settling_time_s"]
    assert st is not None and 1.0 < st < 3.5


def test_saturation_never_exceeds_the_rotor_limits(crazyflie, lqr_design):
    """Falling 2 m/s, 2 m low, yawed 3 rad: the LQR hits its limits; clipped, never exceeded."""
    x0 = hover_state(x=1.0, z=-2.0, dz=-2.0, psi=3.0, r=3.0)
    res = run_closed_loop(crazyflie, LQRController(lqr_design), x0, 6.0, 0.01)
    assert res.U.min() >= crazyflie.omega_min and res.U.max() <= crazyflie.omega_max
    assert res.metrics["saturation_fraction"] > 0.0
    assert any(r.saturated for r in res.records)
    unsat = np.array([r.extra["u_unsaturated"] for r in res.records])
    assert unsat.max() > crazyflie.omega_max or unsat.min() < crazyflie.omega_min
    # saturated means clipped: exactly the steps whose law asked for a speed beyond a limit.
    clipped = (unsat > crazyflie.omega_max).any(axis=1) | (unsat < crazyflie.omega_min).any(axis=1)
    np.testing.assert_array_equal([r.saturated for r in res.records], clipped)
    assert all(r.at_limit for r in res.records if r.saturated)  # clipped implies at a limit
    assert res.converged(1e-2)


def test_discrete_lqr_flies(crazyflie):
    design = design_lqr(crazyflie, dt=0.02)
    res = run_closed_loop(crazyflie, LQRController(design), hover_state(x=1.0), 5.0, 0.02)
    assert res.converged(1e-3)


def test_lqr_at_any_yaw_and_position(crazyflie, lqr_design):
    """Yaw scheduling: hover at yaw 2.5 rad and z = 3 m is held like hover at yaw 0."""
    ref = hover_reference((0.0, 0.0, 3.0), psi=2.5)
    x0 = ref(0.0) + hover_state(x=1.0)
    res = run_closed_loop(crazyflie, LQRController(lqr_design, reference=ref), x0, 5.0, 0.01)
    c, s = math.cos(2.5), math.sin(2.5)  # the same offset seen in the yawed frame: Rz(2.5)^T [1, 0]
    base = run_closed_loop(crazyflie, LQRController(lqr_design), hover_state(x=c, y=-s), 5.0, 0.01)
    assert res.converged(1e-3)
    assert res.metrics["rmse_m"] == pytest.approx(base.metrics["rmse_m"], rel=1e-6)


class _Bad:
    def __init__(self, u):
        self.u = np.asarray(u, dtype=float)
        self.last_step = StepRecord()

    def reset(self):
        pass

    def __call__(self, t, x):
        return self.u


def test_runner_rejects_bad_commands(crazyflie):
    with pytest.raises(ParameterError, match="omega_2"):
        run_closed_loop(crazyflie, _Bad([1000.0, 3000.0, 1000.0, 1000.0]), np.zeros(12), 1.0, 0.01)
    with pytest.raises(ParameterError, match="4 finite"):
        run_closed_loop(crazyflie, _Bad([1000.0, 1000.0]), np.zeros(12), 1.0, 0.01)
    with pytest.raises(ParameterError, match="4 finite"):
        run_closed_loop(crazyflie, _Bad([np.nan] * 4), np.zeros(12), 1.0, 0.01)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"x0": np.full(12, np.nan)}, "non-finite"),
        ({"x0": np.zeros(11)}, "shape"),
        ({"dt": 0.0}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"duration": -1.0}, "duration"),
        ({"duration": 0.001}, "at least one"),
        ({"plant_method": "rk5"}, "plant_method"),
        ({"reference": np.zeros(3)}, "reference"),
    ],
)
def test_runner_rejects_bad_arguments(crazyflie, kwargs, match):
    args = {"x0": np.zeros(12), "duration": 1.0, "dt": 0.01}
    args.update(kwargs)
    with pytest.raises(ParameterError, match=match):
        run_closed_loop(crazyflie, OpenLoop(crazyflie), args.pop("x0"), args.pop("duration"), args.pop("dt"), **args)


def test_runner_rejects_a_non_controller(crazyflie):
    with pytest.raises(ParameterError, match="Controller"):
        run_closed_loop(crazyflie, object(), np.zeros(12), 1.0, 0.01)


def test_divergence_ends_the_run_without_crashing(crazyflie):
    """Rotors 1, 2 (front) fast, 3, 4 slow: the vehicle pitches over until the Euler singularity."""
    u = [2500.0, 2500.0, 500.0, 500.0]
    res = run_closed_loop(crazyflie, OpenLoop(crazyflie, u), np.zeros(12), 5.0, 0.01)
    assert (res.diverged and "Euler" in res.message) or "non-finite" in res.message
    assert res.t[-1] < 5.0 and res.X.shape[0] == res.t.size == res.U.shape[0] + 1
    assert np.isfinite(res.X).all() and not res.converged()
    assert res.metrics["settling_time_s"] is None


def test_metrics_and_save(tmp_path, crazyflie, lqr_design):
    res = run_closed_loop(crazyflie, LQRController(lqr_design), hover_state(x=0.5), 2.0, 0.01)
    m = res.metrics
    from quadx.sim import SUMMARY_METRICS

    assert set(SUMMARY_METRICS) | {"final_state"} <= set(m)  # what the demo and the campaigns report
    assert set(m["solve_ms"]) == {"median", "p90", "max"}
    assert 0 < m["solve_ms"]["median"] <= m["solve_ms"]["p90"] <= m["solve_ms"]["max"]
    assert m["rmse_m"] == pytest.approx(np.sqrt(np.mean(res.position_error**2)))
    assert m["max_tilt_deg"] == pytest.approx(tilt_deg(res.X).max())
    path = res.save(tmp_path / "run.npz")
    data = np.load(path)
    np.testing.assert_array_equal(data["X"], res.X)
    assert data["solve_s"].shape == (200,)
    assert isinstance(res, ClosedLoopResult)


def test_references():
    r = step_reference((1.0, 2.0, 3.0), start=(0.0, 0.0, 1.0), t_step=0.5, psi=0.3)
    assert r(0.49)[:3].tolist() == [0.0, 0.0, 1.0] and r(0.5)[:3].tolist() == [1.0, 2.0, 3.0]
    assert r(1.0)[8] == 0.3 and r(0.0)[8] == 0.0
    h = hover_reference((1.0, 0.0, 2.0), psi=1.0)
    assert h(10.0).shape == (12,) and h(10.0)[8] == 1.0
    with pytest.raises(ParameterError, match="target"):
        point_reference((1.0, 2.0))
    with pytest.raises(ParameterError, match="position"):
        hover_reference((np.nan, 0.0, 0.0))
    with pytest.raises(ParameterError, match="t_step"):
        step_reference(t_step=-1.0)


def test_step_record_saturated_implies_at_limit():
    assert StepRecord(saturated=True).at_limit
    assert not StepRecord().at_limit and not StepRecord().saturated
    near = StepRecord(at_limit=True)  # a solver's bound active, nothing clipped
    assert near.at_limit and not near.saturated


def test_lqr_flies_a_circle_without_the_mpc_package(tmp_path):
    """References live below sim: an LQR on a circle loads neither quadx.mpc nor osqp."""
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from quadx.params import QuadParams\n"
        "from quadx.reference import circle_reference\n"
        "from quadx.linearize import LQRController, design_lqr\n"
        "from quadx.sim import run_closed_loop\n"
        "p = QuadParams.preset('crazyflie')\n"
        "ref = circle_reference(0.5, 8.0)\n"
        "x0 = ref(0.0)\n"
        "res = run_closed_loop(p, LQRController(design_lqr(p), reference=ref), x0, 4.0, 0.01, reference=ref)\n"
        "assert res.metrics['rmse_m'] < 0.1, res.metrics['rmse_m']\n"
        "print(sorted(m for m in sys.modules if m == 'osqp' or m.startswith('quadx.mpc')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_open_loop_rejects_out_of_limit_speeds(crazyflie):
    with pytest.raises(ParameterError, match="outside"):
        OpenLoop(crazyflie, [3000.0] * 4)
    with pytest.raises(ParameterError, match="4 finite"):
        OpenLoop(crazyflie, [1.0, 2.0])


# ------------------------------------------------------------------ experiments and figures
def test_tilted_state_has_the_asked_tilt_and_pushes_away():
    from quadx.model import build_model
    from quadx.sim import tilted_state

    for az in (0.0, 45.0, 90.0, 200.0):
        x = tilted_state(2.0, 30.0, az)
        assert tilt_deg(x)[0] == pytest.approx(30.0)
        assert np.hypot(x[0], x[1]) == pytest.approx(2.0)
        model = build_model()
        acc = np.asarray(model.f(x, [model.params.omega_h] * 4, model.p)).ravel()[3:5]
        assert acc @ x[0:2] > 0  # thrust pushes further from the origin


def test_region_of_attraction_small_grid(crazyflie, lqr_design, small_roa):
    from quadx.sim import region_of_attraction

    roa = small_roa
    assert roa.converged.shape == (2, 2, 1)
    assert roa.converged[:, 0, 0].all()  # 1 m, up to 20 deg: back to hover
    assert not roa.converged[:, 1, 0].any()  # 20 m away: the plain LQR tumbles
    assert roa.fraction == 0.5 and roa.to_dict()["n_runs"] == 4
    clipped = region_of_attraction(
        crazyflie,
        lambda ref: LQRController(lqr_design, reference=ref, max_position_error_m=2.0),
        tilts_deg=(20.0,),
        offsets_m=(20.0,),
        azimuths_deg=(45.0,),
        duration=25.0,
        dt=0.02,
    )
    assert clipped.fraction == 1.0  # clipping the position error brings it home
    with pytest.raises(ParameterError, match="tilts_deg"):
        region_of_attraction(crazyflie, lambda ref: OpenLoop(crazyflie), tilts_deg=(95.0,))


def test_step_responses_and_figures(tmp_path, crazyflie, lqr_design):
    from quadx.sim import step_responses
    from quadx.viz import pole_map_figure, roa_figure, save_figure, step_response_figure, trajectory_figure

    steps = step_responses(crazyflie, lambda ref: LQRController(lqr_design, reference=ref), duration=3.0, dt=0.02)
    assert set(steps) == {"x", "y", "z", "psi"}
    for axis, res in steps.items():
        assert res.converged(0.05)
        i = "xyz".index(axis) if axis != "psi" else 8
        assert res.X[-1, i] == pytest.approx(res.X_ref[-1, i], abs=0.02)
    figs = {
        "steps": step_response_figure(steps),
        "poles": pole_map_figure({"open": lqr_design.open_loop_poles, "closed": lqr_design.poles}),
        "dpoles": pole_map_figure({"closed": design_lqr(crazyflie, dt=0.02).poles}, discrete=True),
        "traj": trajectory_figure(steps["x"]),
    }
    from quadx.sim import region_of_attraction

    roa = region_of_attraction(
        crazyflie, lambda ref: OpenLoop(crazyflie), tilts_deg=(0.0,), offsets_m=(0.0, 1.0), azimuths_deg=(0.0,),
        duration=0.5, dt=0.05,
    )  # fmt: skip
    figs["roa"] = roa_figure(roa)
    assert roa.converged[0, 0, 0] and not roa.converged[0, 1, 0]
    for name, fig in figs.items():
        for ax in fig.axes:
            if ax.get_label() == "<colorbar>":
                continue
            assert "[" in ax.get_xlabel() and "[" in ax.get_ylabel(), (name, ax.get_xlabel(), ax.get_ylabel())
        path = save_figure(fig, tmp_path / f"{name}.png")
        assert path.stat().st_size > 1000


def test_runner_rejects_a_bad_reference_and_copies_records(crazyflie, lqr_design):
    with pytest.raises(ParameterError, match="reference"):
        run_closed_loop(crazyflie, OpenLoop(crazyflie), np.zeros(12), 0.1, 0.01, reference=lambda t: 0.0)

    class Reusing(OpenLoop):
        """Mutates one StepRecord in place: the runner must still log each step."""

        def __call__(self, t, x):
            self.last_step.iterations = round(t * 100)
            return super().__call__(t, x)

    res = run_closed_loop(crazyflie, Reusing(crazyflie), np.zeros(12), 0.05, 0.01, reset=False)
    assert [r.iterations for r in res.records] == [0, 1, 2, 3, 4]
    assert res.metrics["mean_iterations"] == 2.0


@pytest.mark.parametrize(("method", "tol"), [("cvodes", 1e-6), ("euler", 5e-2)])
def test_plant_integrators_agree(crazyflie, lqr_design, method, tol):
    x0 = hover_state(x=0.5, phi=0.1)
    ref = run_closed_loop(crazyflie, LQRController(lqr_design), x0, 1.0, 0.01, substeps=4)
    other = run_closed_loop(crazyflie, LQRController(lqr_design), x0, 1.0, 0.01, plant_method=method)
    assert np.abs(other.X[:, :3] - ref.X[:, :3]).max() < tol


def test_vehicle_lost_names_each_reason():
    """Hover flies; NaN, pitch at the singularity and a roll past 90 deg are lost, in that order."""
    X = np.zeros((5, 16))
    X[1, 3] = np.nan
    X[2, 7] = math.radians(89.5)
    X[3, 6] = math.radians(91.0)
    X[4, 6] = math.radians(89.0)
    assert vehicle_lost(X).tolist() == [-1, 0, 1, 2, -1]
    assert LOST_REASONS[int(vehicle_lost(X[3]))].startswith("flipped over")


def test_a_roll_flip_ends_the_run(crazyflie):
    """Right rotors fast, left slow: the vehicle rolls over (theta stays 0) and the run is lost."""
    res = run_closed_loop(crazyflie, OpenLoop(crazyflie, [2500.0, 500.0, 500.0, 2500.0]), np.zeros(12), 5.0, 0.01)
    assert res.diverged and "flipped over" in res.message, res.message
    assert abs(res.X[-1, 7]) < 1e-9 and 80.0 < abs(math.degrees(res.X[-1, 6])) < 90.0
    assert (vehicle_lost(res.X) == -1).all()  # the log ends at the last state before


def test_vehicle_lost_one_state_equals_the_batched_rule():
    """The runner's per-step call (one state) and the campaign's (a trajectory) give one verdict."""
    rng = np.random.default_rng(0)
    X = rng.uniform(-3.2, 3.2, (4000, 12))
    X[::97, 3] = np.nan
    X[::89, 7] = math.radians(89.2)
    rows = np.array([int(vehicle_lost(x)) for x in X])
    np.testing.assert_array_equal(rows, vehicle_lost(X))
    assert set(rows.tolist()) == {-1, 0, 1, 2}
