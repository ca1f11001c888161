"""The LQR control law as one CasADi Function, for C export: gain, trim and saturation baked in.

``quadx_cg_lqr(x, x_ref) -> u`` computes what :class:`quadx.linearize.LQRController` computes
for a rotor-speed design: the yaw error wrapped to (-pi, pi] (as ``numpy.mod`` does it), the
position error optionally capped, the gain rotated with the reference yaw (yaw scheduling), then
u = u_h - K(psi_ref) e clipped to [omega_min, omega_max]. The numbers come from the controller
object, so the C law is the Python law with its constants folded in.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from quadx.errors import ParameterError
from quadx.linearize import LQRController
from quadx.names import NX, STATE_INDEX

__all__ = ["lqr_function"]

_IPSI = STATE_INDEX["psi"]


def _wrap(angle: ca.SX) -> ca.SX:
    """pi - mod(pi - angle, 2 pi) with numpy's floor-mod, as :func:`quadx.linearize.wrap_angle`."""
    two_pi = 2 * math.pi
    a = math.pi - angle
    m = ca.fmod(a, two_pi)
    m = ca.if_else(m < 0, m + two_pi, m)
    return math.pi - m


def _scheduled_gain(ctrl: LQRController, psi_ref: ca.SX) -> ca.SX:
    """K T(psi_ref - psi_design) (see :func:`quadx.linearize.yaw_rotation`), symbolic in psi_ref."""
    K = ca.DM(ctrl.K)
    if not ctrl.yaw_scheduling:
        return K
    d = psi_ref - ctrl.psi_design
    c, s = ca.cos(d), ca.sin(d)
    T = ca.SX.eye(NX)
    for i in (0, 3):
        T[i, i], T[i, i + 1], T[i + 1, i], T[i + 1, i + 1] = c, s, -s, c
    return K @ T


def lqr_function(ctrl: LQRController, *, name: str = "quadx_cg_lqr") -> ca.Function:
    """The law of ``ctrl`` as ``lqr(x, x_ref) -> u`` (rad/s), constants folded in.

    Parameters
    ----------
    ctrl : LQRController
        A rotor-speed design (``result.inputs == "rotors"``); its gain, trim, limits, yaw
        scheduling and position-error cap are baked into the Function.
    name : str
        The Function's (and the generated C entry point's) name.

    Returns
    -------
    casadi.Function
        ``(x (12), x_ref (12)) -> u (4)``, an SX Function with dense output.

    Raises
    ------
    ParameterError
        A wrench design (its allocation with a signed square root is not exported).
    """
    if ctrl.result.inputs != "rotors":
        raise ParameterError("only rotor-speed LQR designs are exported to C (result.inputs == 'rotors')")
    x, x_ref = ca.SX.sym("x", NX), ca.SX.sym("x_ref", NX)
    e = x - x_ref
    e[_IPSI] = _wrap(e[_IPSI])
    if ctrl.max_position_error_m is not None:
        cap = ctrl.max_position_error_m
        dist = ca.norm_2(e[0:3])
        e[0:3] = ca.if_else(dist > cap, e[0:3] * (cap / dist), e[0:3])
    v = ca.DM(np.asarray(ctrl.u_h, dtype=float)) - _scheduled_gain(ctrl, x_ref[_IPSI]) @ e
    u = ca.fmin(ca.fmax(v, ctrl.omega_min), ctrl.omega_max)
    return ca.Function(name, [x, x_ref], [ca.densify(u)], ["x", "x_ref"], ["u"])
