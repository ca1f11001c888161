"""The seed's quadrotor model as CasADi Functions, built once, and its integrators.

Contract: :func:`build_model` is the only place the equations are assembled (EQ 3.0.1-5.2.2 of
"Simulating Quadrotor(X) Dynamics", with errata E1-E4 fixed; see ``docs/errata.md``). Everything
else calls or differentiates its Functions ``f(x, u, p) -> xdot`` and friends.

What the model ignores (the seed's assumptions, section 2.0): body drag, ground effect, rotor
inertia and gyroscopic torques, blade flapping, motor dynamics, sensor noise; inertia is diagonal.
Attitude is ZYX Euler angles, singular at theta = +-90 deg (simulation stops at 89 deg).
"""

from quadx.model._dynamics import (
    QuadModel,
    angular_acceleration,
    build_model,
    fold_params,
    symbols,
    translational_acceleration,
)
from quadx.model._frames import (
    body_rates_from_euler_rates,
    euler_rates_from_body_rates,
    rot_x,
    rot_y,
    rot_z,
    rotation_zyx,
)
from quadx.model._integrators import METHODS, Method, cvodes_step, euler_step, make_step, rk4_step, rollout
from quadx.model._rotors import hover_speed, lever_arms, mixer_matrix, rotor_drag_torque, rotor_thrust, yaw_signs
from quadx.model._simulate import THETA_LIMIT, check_inputs, check_state, rollout_function, simulate
from quadx.model._structure import DependencyStructure, dependency_structure

__all__ = [
    "METHODS",
    "THETA_LIMIT",
    "DependencyStructure",
    "Method",
    "QuadModel",
    "angular_acceleration",
    "body_rates_from_euler_rates",
    "build_model",
    "check_inputs",
    "check_state",
    "cvodes_step",
    "dependency_structure",
    "euler_rates_from_body_rates",
    "euler_step",
    "fold_params",
    "hover_speed",
    "lever_arms",
    "make_step",
    "mixer_matrix",
    "rk4_step",
    "rollout",
    "rollout_function",
    "rot_x",
    "rot_y",
    "rot_z",
    "rotation_zyx",
    "rotor_drag_torque",
    "rotor_thrust",
    "simulate",
    "symbols",
    "translational_acceleration",
    "yaw_signs",
]
