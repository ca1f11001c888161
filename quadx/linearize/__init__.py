"""Hover trim, exact linearisation, python-control state-space models and LQR.

Contract: A = df/dx and B = df/du are CasADi Jacobians of the model's one ``f(x, u, p)``
(:mod:`quadx.model`), never a hand-derived copy; with ``inputs="wrench"`` B is taken through the
model's control allocation (inverse mixer, EQ 4.2.6). Models go to python-control as labelled
``StateSpace`` objects (states :data:`quadx.names.STATE_NAMES`); discrete models come from
``control.c2d`` (zero-order hold); gains from ``control.lqr``/``control.dlqr``.

What it ignores: the linearisation is about hover (valid for small tilt and rate); the LQR law
does not know the rotor limits except through the clip of :class:`LQRLaw` (the one law that
:class:`LQRController`, the C export and the batch rollout evaluate), and it has no
integral action (a constant disturbance leaves a steady-state offset).
"""

from quadx.linearize._analysis import Controllability, controllability, controllable_dimension, poles_as_pairs
from quadx.linearize._controller import LQRController, wrap_angle, yaw_rotation
from quadx.linearize._law import LQRLaw, lqr_law, wrap_expression
from quadx.linearize._linear import InputKind, Linearization, discretize, jacobian_functions, linearize
from quadx.linearize._lqr import (
    DEFAULT_STATE_DEVIATION,
    INPUT_HEADROOM_FRACTION,
    LQRResult,
    bryson_weights,
    default_input_deviation,
    design_lqr,
)
from quadx.linearize._trim import EQUILIBRIUM_TOL, Trim, hover_trim

__all__ = [
    "DEFAULT_STATE_DEVIATION",
    "EQUILIBRIUM_TOL",
    "INPUT_HEADROOM_FRACTION",
    "Controllability",
    "InputKind",
    "LQRController",
    "LQRLaw",
    "LQRResult",
    "Linearization",
    "Trim",
    "bryson_weights",
    "controllability",
    "controllable_dimension",
    "default_input_deviation",
    "design_lqr",
    "discretize",
    "hover_trim",
    "jacobian_functions",
    "linearize",
    "lqr_law",
    "poles_as_pairs",
    "wrap_angle",
    "wrap_expression",
    "yaw_rotation",
]
