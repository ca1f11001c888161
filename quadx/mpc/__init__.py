"""Model predictive control: tracking references and a nonlinear MPC solved with IPOPT.

Contract: references map time (s) to 12-state references and sample whole horizons at once; the
NMPC (:class:`NMPC`) is a :class:`quadx.sim.Controller` whose NLP (direct multiple shooting over
the model's own RK4 step) is built once and only solved at each step, warm-started from the
shifted previous solution; a failed solve falls back (shifted plan, then a fallback controller)
and is counted, never raised.

What it ignores: the plant is assumed to be the model (no state estimation, no disturbance
model, no integral action); rotor limits are the only input constraints; the tilt limit is
enforced as a box on roll and pitch (see :class:`NMPCSettings`).
"""

from quadx.mpc._linear_mpc import LinearMPC, LinearMPCQP, LinearMPCSettings, build_linear_mpc_qp
from quadx.mpc._nmpc import NMPC, NMPCPrediction, ipopt_options, lqr_terminal_cost
from quadx.mpc._ocp import ShootingNLP, build_shooting_nlp
from quadx.mpc._references import (
    CircleReference,
    FigureEightReference,
    HelixReference,
    InfeasibleReferenceError,
    InterpolatedReference,
    check_reference,
    circle_reference,
    figure8_reference,
    helix_reference,
    hover_reference,
    point_reference,
    reference_from_arrays,
    sample_reference,
    step_reference,
)
from quadx.mpc._rti import RTI, RTIFunctions, RTISettings, build_rti_functions
from quadx.mpc._settings import DEFAULT_Q, DEFAULT_R, NMPCSettings, weight_matrix

__all__ = [
    "DEFAULT_Q",
    "DEFAULT_R",
    "NMPC",
    "RTI",
    "CircleReference",
    "FigureEightReference",
    "HelixReference",
    "InfeasibleReferenceError",
    "InterpolatedReference",
    "LinearMPC",
    "LinearMPCQP",
    "LinearMPCSettings",
    "NMPCPrediction",
    "NMPCSettings",
    "RTIFunctions",
    "RTISettings",
    "ShootingNLP",
    "build_linear_mpc_qp",
    "build_rti_functions",
    "build_shooting_nlp",
    "check_reference",
    "circle_reference",
    "figure8_reference",
    "helix_reference",
    "hover_reference",
    "ipopt_options",
    "lqr_terminal_cost",
    "point_reference",
    "reference_from_arrays",
    "sample_reference",
    "step_reference",
    "weight_matrix",
]
