"""The fast-MPC entries of ``quadx simulate``'s controller table (registered in :mod:`quadx.cli._simulate`).

``rti``: :class:`quadx.mpc.RTI` (one Gauss-Newton SQP step per sample, HPIPM) and
``linear-mpc``: :class:`quadx.mpc.LinearMPC` (the hover linearisation, its QP solved exactly by
the dual active set), both at the run's sample time ``--dt`` with ``--horizon`` intervals
(default 20) and the LQR Riccati terminal cost.
"""

from __future__ import annotations

import argparse

from quadx.mpc import RTI, LinearMPC, LinearMPCSettings, RTISettings
from quadx.params import QuadParams
from quadx.sim import Controller, Reference

__all__ = ["linear_mpc_controller", "rti_controller"]

#: Horizon without ``--horizon``, intervals.
DEFAULT_HORIZON = 20


def rti_controller(params: QuadParams, reference: Reference, args: argparse.Namespace) -> Controller:
    """The RTI NMPC for ``quadx simulate``: dt = ``--dt``, N = ``--horizon`` (default 20)."""
    horizon = getattr(args, "horizon", None) or DEFAULT_HORIZON
    return RTI(params, reference, settings=RTISettings(N=horizon, dt=args.dt))


def linear_mpc_controller(params: QuadParams, reference: Reference, args: argparse.Namespace) -> Controller:
    """The linear MPC for ``quadx simulate``: dt = ``--dt``, N = ``--horizon`` (default 20)."""
    horizon = getattr(args, "horizon", None) or DEFAULT_HORIZON
    return LinearMPC(params, reference, settings=LinearMPCSettings(N=horizon, dt=args.dt))
