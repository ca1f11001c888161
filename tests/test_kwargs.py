"""Unknown keywords raise TypeError, also where a function forwards ``**kwargs``."""

from __future__ import annotations

import pytest

from quadx import QuadParams
from quadx.model import simulate
from quadx.viz import new_figure


def test_forwarding_functions_reject_unknown_keywords(crazyflie):
    with pytest.raises(TypeError, match="mass"):
        QuadParams.from_arm(0.1, 90.0, mass=1.0, I_x=1.0, I_y=1.0, I_z=1.0, c_T=1.0, c_RD=1.0)
    with pytest.raises(TypeError, match="mass"):
        crazyflie.with_(mass=1.0)
    with pytest.raises(TypeError, match="bogus"):
        new_figure(1, 1, bogus=True)
    with pytest.raises(TypeError, match="substep"):
        simulate(crazyflie, [0.0] * 12, [[0.0] * 4], 0.01, substep=2)
