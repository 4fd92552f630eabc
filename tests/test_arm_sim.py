"""The arm's integrator: every step satisfies the implicit midpoint equations.

The integrator never forms the mass matrix (Woodbury solves of ``M_c + Y^T G Y``); the
reference here is the right-hand side ``x' = f(x, u)`` of :meth:`ArmSystem.rhs`, which
solves the dense mass matrix with LAPACK: the midpoint rule requires
``(x_1 - x_0) / h = f((x_0 + x_1) / 2, u)`` for the positions and velocities.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.models.arm_sim import integrate
from flexlink.models.registry import load_model


@pytest.mark.parametrize(
    "sets",
    [
        {"params": "deluca", "N": 4, "q_2": "0.6"},
        {"params": "deluca", "N": 3, "joint_2": "locked", "q_2": "0.4", "zeta": "0.02"},
        {"n_links": 3, "N": 2, "plane": "vertical", "EI": 50, "rigid_2": "true"},
    ],
)
def test_steps_satisfy_the_midpoint_equations(sets):
    s = load_model("arm", sets).system
    h = 1e-3
    t = np.arange(0.0, 0.2 + 1e-12, h)
    u = np.zeros((t.size, len(s.inputs)))
    u[:100] = 0.3  # a torque step on every driven joint, then free motion
    res = integrate(s, t, u, s.initial_state({"dtheta_1": 0.5}), h_max=h)
    assert res.message is None
    nq = s.nq
    worst = 0.0
    for i in range(0, t.size - 1, 7):
        x0, x1 = res.x[i], res.x[i + 1]
        f = s.rhs(0.0, 0.5 * (x0 + x1), u[i])
        d = (x1 - x0) / h - f
        # velocities to the Newton tolerance, relative to the accelerations' scale
        worst = max(worst, np.max(np.abs(d[nq:])) / (1.0 + np.max(np.abs(f[nq:]))))
        np.testing.assert_allclose(d[:nq], 0.0, atol=1e-9)
    assert worst < 1e-8  # measured 5.5e-10; G off by 1 % in the residual gives 3.2e-5
