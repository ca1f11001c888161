"""The one controller contract shared by LQR, NMPC, linear MPC, RTI and the C export."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Controller", "StatelessController", "StepRecord"]


@dataclass
class StepRecord:
    """What a controller reports about its last step.

    Attributes
    ----------
    status : str
        Solver status (``"ok"`` for controllers that do not solve).
    success : bool
        Whether the step's solve converged (True for closed-form laws).
    iterations : int
        Solver iterations (0 for closed-form laws).
    solve_s : float
        Wall time of the solver work (or of the whole law, for closed-form laws), s.
    fallback : str or None
        ``None``, or which fallback produced the command (e.g. ``"shifted-plan"``, ``"lqr"``).
    saturated : bool
        Whether the controller clipped its command: a rotor speed it computed lay outside
        [omega_min, omega_max] and was replaced by the limit.
    at_limit : bool
        Whether a rotor speed of the returned command is at omega_min or omega_max: clipped
        there (``saturated`` implies ``at_limit``), or put there by a solver whose input bounds
        are active (within 1e-6 omega_h).
    extra : dict
        Anything else worth logging.
    """

    status: str = "ok"
    success: bool = True
    iterations: int = 0
    solve_s: float = 0.0
    fallback: str | None = None
    saturated: bool = False
    at_limit: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.saturated:
            self.at_limit = True

    def copy(self) -> StepRecord:
        """A copy of the record, its ``extra`` dict shared.

        What ``dataclasses.replace(record)`` gives, without calling the constructor again.
        """
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        return new


@runtime_checkable
class Controller(Protocol):
    """``u = controller(t, x)``: rotor speeds for a state at a time.

    Rotor speeds (4,), rad/s, for the state ``x`` (12,) at time ``t`` (s).

    ``reset()`` clears internal state (warm starts, integrators) before a new run; ``last_step``
    is the :class:`StepRecord` of the most recent call.
    """

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """Rotor speeds (4,), rad/s, for the state at a time.

        Parameters
        ----------
        t : float
            Time, s.
        x : numpy.ndarray, shape (12,)
            State (order :data:`quadx.names.STATE_NAMES`; m, m/s, rad, rad/s).
        """

    def reset(self) -> None:
        """Clear internal state before a new run.

        Warm starts, integrators.
        """

    @property
    def last_step(self) -> StepRecord:
        """The :class:`StepRecord` of the most recent call."""


class StatelessController:
    """Base of a controller without memory between calls.

    Its :meth:`reset` clears only ``last_step`` (:class:`LQRController
    <quadx.linearize.LQRController>`, :class:`OpenLoop <quadx.sim.OpenLoop>`).
    """

    last_step: StepRecord

    def reset(self) -> None:
        """Nothing to clear but :attr:`last_step` (the law has no memory)."""
        self.last_step = StepRecord()
