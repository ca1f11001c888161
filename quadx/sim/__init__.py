"""Closed-loop simulation: any controller (one protocol), the nonlinear plant, logs.

Contract: a controller is any object with ``u = controller(t, x)``, ``reset()`` and
``last_step`` (:class:`Controller`); :func:`run_closed_loop` flies it on the nonlinear model's
integrator (RK4 with the parameters folded in, by default) and returns a
:class:`ClosedLoopResult` with trajectories, per-step :class:`StepRecord` logs and metrics.
A reference is a :class:`quadx.reference.Reference` (or any callable ``reference(t) -> x_ref``
(12,), adapted by :func:`quadx.reference.as_reference`); the set-points are re-exported here.
Experiments built on the runner take a factory ``make_controller(reference) -> Controller``:
:func:`step_responses` (one set-point step per axis) and :func:`region_of_attraction` (initial
tilt x position offset, fraction brought back to hover).

Signature for other controllers (MPC, generated C)::

    result = run_closed_loop(params, controller, x0, duration, dt, reference=ref)
    result.t, result.X, result.U, result.X_ref, result.records, result.metrics

What it ignores: sensor noise and delay (the controller sees the true state at each sample),
actuator dynamics (commands are held exactly over each sample).
"""

from quadx.reference import (
    PointReference,
    Reference,
    StepReference,
    as_reference,
    hover_reference,
    point_reference,
    step_reference,
)
from quadx.sim._experiments import (
    ControllerFactory,
    RegionOfAttraction,
    region_of_attraction,
    step_responses,
    tilted_state,
)
from quadx.sim._open_loop import OpenLoop
from quadx.sim._protocol import Controller, StatelessController, StepRecord
from quadx.sim._runner import (
    LOST_REASONS,
    SETTLE_TOL_M,
    SUMMARY_METRICS,
    ClosedLoopResult,
    closed_loop_metrics,
    plant_step,
    run_closed_loop,
    tilt_deg,
    vehicle_lost,
)

__all__ = [
    "LOST_REASONS",
    "SETTLE_TOL_M",
    "SUMMARY_METRICS",
    "ClosedLoopResult",
    "Controller",
    "ControllerFactory",
    "OpenLoop",
    "PointReference",
    "Reference",
    "RegionOfAttraction",
    "StatelessController",
    "StepRecord",
    "StepReference",
    "as_reference",
    "closed_loop_metrics",
    "hover_reference",
    "plant_step",
    "point_reference",
    "region_of_attraction",
    "run_closed_loop",
    "step_reference",
    "step_responses",
    "tilt_deg",
    "tilted_state",
    "vehicle_lost",
]
