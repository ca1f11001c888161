"""quadx: the seed's X-quadrotor model as a CasADi control-design toolkit.

The equations of "Simulating Quadrotor(X) Dynamics" (with its errata fixed) are built once as
CasADi Functions (:mod:`quadx.model`); integrators, linearisation, LQR, MPC and C code derive
from them.
"""

from quadx.errors import CompileError, InfeasibleReferenceError, ParameterError, QuadxError, SingularityError
from quadx.params import DEFAULT_SPIN, QuadParams, list_presets

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_SPIN",
    "CompileError",
    "InfeasibleReferenceError",
    "ParameterError",
    "QuadParams",
    "QuadxError",
    "SingularityError",
    "__version__",
    "list_presets",
]
