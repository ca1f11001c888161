"""References: what the vehicle should track, as a function of time.

Contract (:class:`Reference`): ``reference(t) -> x_ref`` (12,) at a time t (s), ``sample(times)
-> (n, 12)`` along a whole horizon in one vectorised evaluation, and ``acceleration(times) ->
(n, 3)`` (m/s^2) for the thrust feasibility check :func:`check_reference`, both at once by
``evaluate(times)``. ``x_ref`` is ordered
as :data:`quadx.names.STATE_NAMES`: position (m), velocity (m/s), Euler angles (rad; roll and
pitch 0, yaw the heading), body rates (rad/s; 0). Set-points (hover, point, step), trajectories
(circle, helix, figure-eight) and user samples (:func:`reference_from_arrays`) implement it; any
other callable ``t -> x_ref`` is adapted once by :func:`as_reference`, so that consumers (the
closed loop, the LQR, the MPCs, the C export) never ask which kind they have.

Trajectories are written once as CasADi expressions of time, velocity and acceleration their
exact derivatives; :attr:`FigureEightReference.function` and its siblings are those expressions
as ``casadi.Function`` ``(t) -> (x_ref[12], a[3])``.

What it ignores: references are kinematic; whether the vehicle can follow one is checked only
for thrust (:func:`check_reference`), not for tilt, rate or rotor-speed limits.
"""

from quadx.errors import InfeasibleReferenceError
from quadx.reference._feasibility import ThrustCheck, check_reference, check_thrust
from quadx.reference._interpolated import InterpolatedReference, reference_from_arrays
from quadx.reference._protocol import CallableReference, Reference, SampledReference, as_reference, sample_reference
from quadx.reference._setpoints import (
    PointReference,
    StepReference,
    hover_reference,
    point_reference,
    step_reference,
)
from quadx.reference._trajectories import (
    CircleReference,
    FigureEightReference,
    HelixReference,
    circle_reference,
    figure8_reference,
    helix_reference,
)
from quadx.reference._window import FunctionWindow, GenericWindow, ReferenceWindow, reference_window

__all__ = [
    "CallableReference",
    "CircleReference",
    "FigureEightReference",
    "FunctionWindow",
    "GenericWindow",
    "HelixReference",
    "InfeasibleReferenceError",
    "InterpolatedReference",
    "PointReference",
    "Reference",
    "ReferenceWindow",
    "SampledReference",
    "StepReference",
    "ThrustCheck",
    "as_reference",
    "check_reference",
    "check_thrust",
    "circle_reference",
    "figure8_reference",
    "helix_reference",
    "hover_reference",
    "point_reference",
    "reference_from_arrays",
    "reference_window",
    "sample_reference",
    "step_reference",
]
