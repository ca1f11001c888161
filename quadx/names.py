"""The one place where the names and order of states, inputs and parameters are defined.

The names are the seed's simulation names (its nomenclature table, section 1.0), so every array
index in the package can be traced back to a symbol of the document.
"""

from __future__ import annotations

__all__ = [
    "ANGLES",
    "BODY_VELOCITY_NAMES",
    "INPUT_INDEX",
    "INPUT_NAMES",
    "INPUT_UNITS",
    "NP",
    "NU",
    "NX",
    "PARAM_INDEX",
    "PARAM_NAMES",
    "POSITION",
    "RATES",
    "STATE_INDEX",
    "STATE_NAMES",
    "STATE_UNITS",
    "VELOCITY",
    "WRENCH_NAMES",
    "WRENCH_UNITS",
]

#: State x = [x y z dx dy dz phi theta psi p q r] (seed section 0.0): inertial position (m) and
#: velocity (m/s) with z up, ZYX Euler angles (rad), body angular rates (rad/s).
STATE_NAMES: tuple[str, ...] = (
    "x", "y", "z", "dx", "dy", "dz", "phi", "theta", "psi", "p", "q", "r",
)  # fmt: skip
STATE_UNITS: tuple[str, ...] = (
    "m", "m", "m", "m/s", "m/s", "m/s", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s",
)  # fmt: skip

#: Input u = rotor speeds omega_1..omega_4, rad/s. Rotor 1 front-right, 2 front-left,
#: 3 rear-left, 4 rear-right (body x forward, y left, z up).
INPUT_NAMES: tuple[str, ...] = ("omega_1", "omega_2", "omega_3", "omega_4")
INPUT_UNITS: tuple[str, ...] = ("rad/s",) * 4

#: The numeric parameter vector ``p`` of the symbolic model, in this order (see QuadParams).
PARAM_NAMES: tuple[str, ...] = ("m", "I_x", "I_y", "I_z", "l_x", "l_y", "c_T", "c_RD", "g")

#: Total thrust (N) and body moments (N m), the rows of the mixer EQ 4.2.6.
WRENCH_NAMES: tuple[str, ...] = ("F_T", "M_x", "M_y", "M_z")
WRENCH_UNITS: tuple[str, ...] = ("N", "N*m", "N*m", "N*m")

#: Body-frame linear velocity (m/s), seed nomenclature u, v, w.
BODY_VELOCITY_NAMES: tuple[str, ...] = ("u", "v", "w")

NX = len(STATE_NAMES)
NU = len(INPUT_NAMES)
NP = len(PARAM_NAMES)

STATE_INDEX: dict[str, int] = {name: i for i, name in enumerate(STATE_NAMES)}
INPUT_INDEX: dict[str, int] = {name: i for i, name in enumerate(INPUT_NAMES)}
PARAM_INDEX: dict[str, int] = {name: i for i, name in enumerate(PARAM_NAMES)}

POSITION = slice(0, 3)
VELOCITY = slice(3, 6)
ANGLES = slice(6, 9)
RATES = slice(9, 12)
