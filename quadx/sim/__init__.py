"""Closed-loop simulation: any controller (one protocol), the nonlinear plant, logs.

Contract: a controller is any object with ``u = controller(t, x)``, ``reset()`` and
``last_step`` (:class:`Controller`); the runner flies it on the nonlinear model's integrator.
"""

from quadx.sim._protocol import Controller, StepRecord

__all__ = ["Controller", "StepRecord"]
