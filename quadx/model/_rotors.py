"""Rotor thrust and drag, hover speed, lever arms and the X mixer (seed section 4, EQ 4.1-4.2).

Functions accept CasADi symbols or numbers (see :mod:`quadx.model._frames`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca

from quadx.errors import ParameterError

__all__ = [
    "hover_speed",
    "lever_arms",
    "mixer_matrix",
    "rotor_drag_torque",
    "rotor_thrust",
    "yaw_signs",
]


def rotor_thrust(c_T, omega):
    """Thrust of one rotor, N: T_i = c_T omega_i^2 (EQ 4.1.2); ``omega`` in rad/s."""
    return c_T * omega**2


def rotor_drag_torque(c_RD, omega):
    """Drag torque magnitude of one rotor, N m: tau_i = c_RD omega_i^2 (EQ 4.1.6)."""
    return c_RD * omega**2


def hover_speed(m, g, c_T):
    """Rotor speed at hover, rad/s: omega_h = sqrt(m g / (4 c_T)) (EQ 4.1.4)."""
    return ca.sqrt(m * g / (4 * c_T))


def lever_arms(
    l: float,  # noqa: E741 - the seed's name
    angle_motor1_2: float,
    angle_motor2_3: float | None = None,
) -> tuple[float, float]:
    """Effective lever arms (l_x, l_y), m, from arm length and inter-arm angles (EQ 4.2.1-4.2.2).

    Erratum E3: the seed prints ``l_x = l sin(angle_motor1_2)`` and ``l_y = l sin(angle_motor2_3)``,
    which are equal for every frame since sin(a) = sin(180 deg - a), and give l instead of l/sqrt(2)
    on a square X. With the arms symmetric about body x, rotor 1 sits at
    (l cos(a12/2), -l sin(a12/2)), so the roll arm is ``l_y = l sin(angle_motor1_2 / 2)`` and the
    pitch arm is ``l_x = l sin(angle_motor2_3 / 2)`` = ``l cos(angle_motor1_2 / 2)``.

    Parameters
    ----------
    l : float
        Arm length, m (> 0).
    angle_motor1_2 : float
        Angle between the front arms, deg, in (0, 180).
    angle_motor2_3 : float, optional
        Angle between the left arms, deg; must equal 180 - angle_motor1_2 (the default).

    Returns
    -------
    (l_x, l_y) : tuple of float
        Pitch arm (used in M_y) and roll arm (used in M_x), m.
    """
    if not (math.isfinite(l) and l > 0):
        raise ParameterError(f"arm length l must be positive and finite, got {l!r}")
    if not (math.isfinite(angle_motor1_2) and 0.0 < angle_motor1_2 < 180.0):
        raise ParameterError(f"angle_motor1_2 must be in (0, 180) deg, got {angle_motor1_2!r}")
    if angle_motor2_3 is None:
        angle_motor2_3 = 180.0 - angle_motor1_2
    elif not math.isclose(angle_motor1_2 + angle_motor2_3, 180.0, abs_tol=1e-9):
        raise ParameterError(
            "angle_motor1_2 + angle_motor2_3 must be 180 deg on an X symmetric about both body axes, "
            f"got {angle_motor1_2!r} + {angle_motor2_3!r}"
        )
    l_y = l * math.sin(math.radians(angle_motor1_2) / 2)
    l_x = l * math.sin(math.radians(angle_motor2_3) / 2)
    return l_x, l_y


def yaw_signs(spin: Sequence[int]) -> tuple[int, ...]:
    """Sign of each rotor's yaw moment, ``-spin_i`` (erratum E4: reaction opposes the spin)."""
    return tuple(-int(s) for s in spin)


def mixer_matrix(l_x, l_y, c_T, c_RD, spin: Sequence[int]):
    """The X mixer M with [F_T, M_x, M_y, M_z] = M [omega_1^2 .. omega_4^2] (EQ 4.2.6).

    Rows: total thrust (EQ 4.1.3), roll moment (EQ 4.2.3, arm l_y), pitch moment (EQ 4.2.4, arm
    l_x), yaw moment (EQ 4.2.5 with the spin convention of erratum E4). Rotor 1 front-right,
    2 front-left, 3 rear-left, 4 rear-right. Units: N or N m per (rad/s)^2.

    Its inverse is the control allocation (wrench -> squared rotor speeds).
    """
    sz = yaw_signs(spin)
    return ca.vertcat(
        ca.horzcat(c_T, c_T, c_T, c_T),
        ca.horzcat(-l_y * c_T, l_y * c_T, l_y * c_T, -l_y * c_T),
        ca.horzcat(-l_x * c_T, -l_x * c_T, l_x * c_T, l_x * c_T),
        ca.horzcat(*[s * c_RD for s in sz]),
    )
