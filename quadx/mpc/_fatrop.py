"""FATROP on the NMPC's shooting NLP, through ``casadi.nlpsol`` with structure detection.

FATROP (an interior point method whose KKT systems are solved by a Riccati recursion over the
stages) detects the stage structure of the NLP itself (``structure_detection: auto``). It wants
every constraint flagged as an equality (``equality``) and the gap-closing rows written as
``xs_{k+1} - F(xs_k, v_k)``, so the NMPC's rows ``F - xs_{k+1}`` are negated here; the
multipliers of those rows change sign with them, in and out, so that the NMPC's warm start keeps
IPOPT's convention. Its derivatives are CasADi's, of the expanded (SX) NLP, evaluated in the
virtual machine: FATROP's ``nlpsol`` takes no derivative Functions of ours.

FATROP has no ``warm_start_init_point``: it starts from the given primal point and multipliers
with the barrier parameter ``mu_init`` (small for warm solves,
:attr:`NMPCSettings.fatrop_mu_init_warm`).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from quadx.mpc._ocp import ShootingNLP
from quadx.mpc._settings import NMPCSettings

__all__ = ["fatrop_options", "fatrop_signs", "fatrop_solver", "fatrop_status"]

#: FATROP's return flags that have an IPOPT name (the others are named by their number).
_STATUS = {0: "Solve_Succeeded", 1: "Maximum_Iterations_Exceeded"}


def fatrop_options(settings: NMPCSettings, *, warm: bool) -> dict[str, Any]:
    """The FATROP options of the cold or warm solver.

    Parameters
    ----------
    settings : NMPCSettings
        Tolerance, iteration limit, warm barrier parameter, extra options.
    warm : bool
        Options of the warm-started solver.
    """
    opts: dict[str, Any] = {"print_level": 0, "tol": settings.tol, "max_iter": settings.max_iter}
    if warm:
        opts["mu_init"] = settings.fatrop_mu_init_warm
    opts.update(settings.fatrop_options)
    return opts


def fatrop_signs(ocp: ShootingNLP) -> np.ndarray:
    """Signs (n_g,) that turn the NMPC's constraint rows (and multipliers) into FATROP's."""
    return np.r_[np.ones(ocp.nx), -np.ones(ocp.n_g - ocp.nx)]


def fatrop_solver(ocp: ShootingNLP, settings: NMPCSettings, *, warm: bool, name: str) -> ca.Function:
    """The ``nlpsol`` FATROP solver of the NMPC's NLP, rows negated as FATROP wants.

    Parameters
    ----------
    ocp : ShootingNLP
        The NMPC's NLP.
    settings : NMPCSettings
        Tolerance, iteration limit, FATROP options.
    warm : bool
        The warm-started solver's options.
    name : str
        The Function's name.
    """
    g = ocp.nlp["g"]
    nlp = {**ocp.nlp, "g": ca.vertcat(g[: ocp.nx], -g[ocp.nx :])}
    opts = {
        "structure_detection": "auto",
        "equality": [True] * ocp.n_g,
        "expand": True,
        "print_time": False,
        "error_on_fail": False,
        "fatrop": fatrop_options(settings, warm=warm),
    }
    return ca.nlpsol(name, "fatrop", nlp, opts)


def fatrop_status(flag) -> str:
    """IPOPT's name of FATROP's return flag ``flag`` (0, 1), else ``"fatrop return flag <flag>"``."""
    try:
        return _STATUS[int(flag)]
    except (KeyError, TypeError, ValueError):
        return f"fatrop return flag {flag}"
