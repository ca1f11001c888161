"""Exact linearisation of the model: A = df/dx, B = df/du from CasADi's Jacobians of ``model.f``.

Nothing here restates an equation: the Jacobians differentiate the model's one ``f(x, u, p)``
Function; the virtual-input form composes it with the model's control allocation (the inverse
mixer, EQ 4.2.6), so B is d xdot / d [F_T, M_x, M_y, M_z].

For a vehicle with motor states (``params.has_motor_states``: physical terms on, ``tau_m > 0``)
the model's state is the seed's 12 followed by the 4 actual rotor speeds and ``u`` is the
commanded rotor speed, so the same Jacobians are 16 x 16 and 16 x 4: the motor lag
dOmega_i/dt = (u_i - Omega_i) / tau_m enters A and B through the model's ``f``, not a copy.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Literal

import casadi as ca
import numpy as np

from quadx.errors import ParameterError
from quadx.linearize._trim import hover_trim
from quadx.model import build_model, check_state
from quadx.names import (
    INPUT_NAMES,
    INPUT_UNITS,
    NU,
    ROTOR_STATE_UNITS,
    STATE_NAMES,
    STATE_UNITS,
    WRENCH_NAMES,
    WRENCH_UNITS,
)
from quadx.params import QuadParams

if TYPE_CHECKING:  # python-control takes about a second to import: it is imported where used
    import control

__all__ = ["InputKind", "Linearization", "discretize", "jacobian_functions", "linearize"]

#: ``"rotors"``: u = [omega_1..omega_4] (rad/s); ``"wrench"``: u = [F_T, M_x, M_y, M_z] (N, N m).
InputKind = Literal["rotors", "wrench"]
_KINDS: tuple[str, ...] = ("rotors", "wrench")


@lru_cache(maxsize=32)
def jacobian_functions(f: ca.Function, allocation: ca.Function) -> tuple[ca.Function, ca.Function]:
    """``(jac_rotors, jac_wrench)``: ``(x, u, p) -> (A, B)`` for rotor or virtual inputs.

    ``jac_rotors`` differentiates ``f(x, omega, p)``; ``jac_wrench`` differentiates
    ``f(x, allocation(wrench, p), p)`` with respect to ``wrench``. Both are exact (CasADi
    algorithmic differentiation of the model's Function), cached per Function; the state is as
    long as ``f``'s first input (12, or 16 with motor states).
    """
    x = ca.SX.sym("x", f.sparsity_in(0).numel())
    u = ca.SX.sym("u", NU)
    p = ca.SX.sym("p", f.sparsity_in(2))
    xdot = f(x, u, p)
    jac_rotors = ca.Function(
        "jac_rotors", [x, u, p], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)], ["x", "u", "p"], ["A", "B"]
    )
    w = ca.SX.sym("wrench", NU)
    omega = allocation(w, p)[0]
    xdot_w = f(x, omega, p)
    jac_wrench = ca.Function(
        "jac_wrench", [x, w, p], [ca.jacobian(xdot_w, x), ca.jacobian(xdot_w, w)], ["x", "wrench", "p"], ["A", "B"]
    )
    return jac_rotors, jac_wrench


@dataclass(frozen=True)
class Linearization:
    """The model linearised at an operating point.

    d(x - x0)/dt = A (x - x0) + B (u - u0) + xdot0.

    Attributes
    ----------
    A : numpy.ndarray, shape (n, n)
        State Jacobian df/dx (units of xdot per unit of x); n = 12, or 16 with motor states.
    B : numpy.ndarray, shape (n, 4)
        Input Jacobian df/du: per rad/s of (commanded) rotor speed, or per N / N m of the
        virtual inputs.
    x0 : numpy.ndarray, shape (n,)
        Operating state.
    u0 : numpy.ndarray, shape (4,)
        Operating input, in the units of ``inputs`` (rad/s, or N and N m).
    xdot0 : numpy.ndarray, shape (n,)
        f(x0, u0): zero at an equilibrium.
    inputs : {"rotors", "wrench"}
        Which inputs ``B`` refers to.
    state_names : tuple of str
        Names of the states: :data:`quadx.names.STATE_NAMES`, followed by
        :data:`quadx.names.ROTOR_STATE_NAMES` with motor states.
    """

    A: np.ndarray
    B: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    xdot0: np.ndarray
    inputs: InputKind
    state_names: tuple[str, ...] = STATE_NAMES

    @property
    def input_names(self) -> tuple[str, ...]:
        """The input names, as the inputs are rotors or the wrench.

        ``INPUT_NAMES`` (rotor speeds) or ``WRENCH_NAMES`` (virtual inputs).
        """
        return INPUT_NAMES if self.inputs == "rotors" else WRENCH_NAMES

    @property
    def input_units(self) -> tuple[str, ...]:
        """Units of the inputs, as :attr:`input_names`."""
        return INPUT_UNITS if self.inputs == "rotors" else WRENCH_UNITS

    @property
    def state_units(self) -> tuple[str, ...]:
        """Units of the states, as :attr:`state_names`.

        :data:`quadx.names.STATE_UNITS`, then rad/s per actual rotor speed.
        """
        return STATE_UNITS + ROTOR_STATE_UNITS[: len(self.state_names) - len(STATE_UNITS)]

    def state_space(self, dt: float | None = None) -> control.StateSpace:
        """The deviation model as a labelled ``control.StateSpace``.

        Outputs are the states: C = I, D = 0.

        Parameters
        ----------
        dt : float, optional
            Sample time, s: if given, the zero-order-hold discretisation (:func:`discretize`).
        """
        n = len(self.state_names)
        import control

        sys = control.ss(
            self.A,
            self.B,
            np.eye(n),
            np.zeros((n, NU)),
            states=list(self.state_names),
            inputs=list(self.input_names),
            outputs=list(self.state_names),
            name=f"quadx_{self.inputs}",
        )
        return sys if dt is None else discretize(sys, dt)


def _vector(value, n: int, name: str, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ParameterError(f"{name} must have shape ({n},) ({what}), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ParameterError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def linearize(params: QuadParams, x0=None, u0=None, *, inputs: InputKind = "rotors") -> Linearization:
    """Linearise the nonlinear model exactly at ``(x0, u0)``.

    A and B are CasADi Jacobians of ``model.f``.

    Parameters
    ----------
    params : QuadParams
        Vehicle parameters.
    x0 : array_like, shape (12,) or (16,), optional
        Operating state (m, m/s, rad, rad/s; + the 4 actual rotor speeds, rad/s, when
        ``params.has_motor_states``); default hover at the origin, yaw 0 (rotors at omega_h).
    u0 : array_like, shape (4,), optional
        Operating input: (commanded) rotor speeds (rad/s) for ``inputs="rotors"``, or [F_T, M_x, M_y, M_z]
        (N, N m) for ``inputs="wrench"``; default the hover input (omega_h on every rotor, or
        [m g, 0, 0, 0]).
    inputs : {"rotors", "wrench"}
        Differentiate with respect to the rotor speeds, or to the virtual inputs through the
        control allocation (the inverse mixer of EQ 4.2.6).

    Returns
    -------
    Linearization

    Raises
    ------
    ParameterError
        Bad shapes or values; for ``inputs="wrench"``, a wrench needing a rotor speed <= 0 (where
        the allocation's square root has no derivative).

    Examples
    --------
    >>> p = QuadParams.preset("crazyflie")
    >>> lin = linearize(p)
    >>> round(float(lin.A[3, 7]), 2)  # d(ddx)/d(theta) = g at hover, psi = 0
    9.81
    >>> linearize(p.full()).A.shape  # the Crazyflie's 72 ms motors: 4 rotor-speed states
    (16, 16)
    """
    if not isinstance(params, QuadParams):
        raise ParameterError(f"params must be a QuadParams, got {type(params).__name__}")
    if inputs not in _KINDS:
        raise ParameterError(f"inputs must be one of {_KINDS}, got {inputs!r}")
    model = build_model(params)
    trim = hover_trim(params) if x0 is None or u0 is None else None
    x0 = trim.x if x0 is None else check_state(x0, name="x0", model=model if model.has_motor_states else None)
    jac_rotors, jac_wrench = jacobian_functions(model.f, model.allocation)
    if inputs == "rotors":
        u0 = trim.u if u0 is None else _vector(u0, NU, "u0", "rotor speeds, rad/s")
        omega = u0
        A, B = jac_rotors(x0, u0, model.p)
    else:
        u0 = trim.wrench if u0 is None else _vector(u0, NU, "u0", "[F_T, M_x, M_y, M_z], N and N m")
        omega_sq = np.asarray(model.allocation(u0, model.p)[1], dtype=float).ravel()
        if (omega_sq <= 0).any():
            bad = [INPUT_NAMES[i] for i in np.flatnonzero(omega_sq <= 0)]
            raise ParameterError(
                f"u0 = {u0.tolist()} needs non-positive squared rotor speeds for {bad}: the allocation "
                "(inverse mixer) has no derivative there"
            )
        omega = np.sqrt(omega_sq)
        A, B = jac_wrench(x0, u0, model.p)
    xdot0 = np.asarray(model.f(x0, omega, model.p), dtype=float).ravel()
    return Linearization(
        A=np.asarray(A, dtype=float),
        B=np.asarray(B, dtype=float),
        x0=np.array(x0, dtype=float),
        u0=np.array(u0, dtype=float),
        xdot0=xdot0,
        inputs=inputs,
        state_names=tuple(model.state_names),
    )


def discretize(sys: control.StateSpace | Linearization, dt: float) -> control.StateSpace:
    """Zero-order-hold discretisation at sample time ``dt`` (s).

    Through ``control.c2d``.

    Parameters
    ----------
    sys : control.StateSpace or Linearization
        Continuous-time model (a :class:`Linearization` is converted with its labels).
    dt : float
        Sample time, s (> 0).

    Returns
    -------
    control.StateSpace
        Discrete-time, same state and input labels.
    """
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a positive finite sample time in s, got {dt!r}")
    if isinstance(sys, Linearization):
        sys = sys.state_space()
    import control

    if not isinstance(sys, control.StateSpace) or not sys.isctime(strict=True):
        raise ParameterError("sys must be a continuous-time control.StateSpace or a Linearization")
    return control.c2d(sys, dt, method="zoh")
