"""The one controller object: MIMO references by name, any Controller subclass runs in the
simulator and on the rig, and a LinearController's step() is its discrete equations.

References: hand derivations (decoupled double integrators under PD), python-control's
c2d closed loop, and the exact (matrix) path of the simulator.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from flexlink.core.linear import LinearModel
from flexlink.errors import FlexlinkError
from flexlink.rig import VirtualRig
from flexlink.sim import Controller, Step, StepOptions, simulate_loop, state_feedback


def two_joints() -> LinearModel:
    """Two decoupled double integrators (joint angles theta_1, theta_2)."""
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    B = np.zeros((4, 2))
    B[2, 0] = B[3, 1] = 1.0
    C = np.eye(4)[:2]
    return LinearModel(A, B, C, np.zeros((2, 2)), states=["q1", "q2", "w1", "w2"],
                       inputs=["tau_1", "tau_2"], outputs=["theta_1", "theta_2"])  # fmt: skip


def test_mimo_references_named_per_output():
    p = two_joints()
    K = np.array([[4.0, 0, 3.0, 0], [0, 9.0, 0, 5.0]])  # PD per joint
    ctrl = state_feedback(p, K, ref_states=["q1", "q2"])
    assert ctrl.references == ("theta_1", "theta_2")
    assert ctrl.outputs == ("tau_1", "tau_2")
    ref = {"theta_1": Step(0.5), "theta_2": Step(-0.3)}
    r = simulate_loop(p, ctrl, ref, options=StepOptions(t_end=20.0))
    # hand derivation: q'' = k_p (r - q) - k_d q' has DC gain 1 for each joint
    assert r.output("theta_1")[-1] == pytest.approx(0.5, abs=1e-6)
    assert r.output("theta_2")[-1] == pytest.approx(-0.3, abs=1e-6)
    # the initial command is K M r: 4 * 0.5 and 9 * (-0.3)
    assert np.allclose(r.u[0], [2.0, -2.7], atol=1e-12)
    with pytest.raises(FlexlinkError, match="not among"):
        simulate_loop(p, ctrl, {"theta_3": 1.0})


def test_discrete_controller_step_equals_python_control_c2d_loop():
    p = two_joints()
    K = np.array([[4.0, 0, 3.0, 0], [0, 9.0, 0, 5.0]])
    ctrl = state_feedback(p, K, ref_states=["q1", "q2"]).discretize(0.01)
    r = simulate_loop(p, ctrl, [Step(1.0), Step(2.0)], options=StepOptions(t_end=2.0, dt=0.01))
    assert r.meta["method"] == "stepped"
    d = control.c2d(control.ss(p.A, p.B, p.C, p.D), 0.01)
    Ad = d.A - d.B @ K
    Bd = d.B @ K[:, :2]  # K M with M = [I; 0]
    cl = control.ss(Ad, Bd, p.C, 0, 0.01)
    _, Y = control.forced_response(
        cl, T=r.t, U=np.vstack([np.ones_like(r.t), 2 * np.ones_like(r.t)])
    )
    assert np.allclose(r.y, Y.T, atol=1e-12)


class BangPD(Controller):
    """A saturated PD written only as step() (not linear): the contract others build on."""

    inputs = ("theta", "alpha")
    references = ("theta",)
    outputs = ("V",)
    kind = "bang-pd"

    def __init__(self, dt: float):
        self.dt = dt

    def reset(self, y0, r0):
        self.prev = float(y0[0])

    def step(self, t, y, r):
        rate = (float(y[0]) - self.prev) / self.dt
        self.prev = float(y[0])
        return np.array([np.clip(8.0 * (r[0] - y[0]) - 0.4 * rate, -6.0, 6.0)])


def test_any_controller_runs_in_the_simulator_and_on_the_rig():
    from flexlink.rig.design import design_model

    lin = design_model("lumped")
    c = BangPD(1e-3)
    res = simulate_loop(lin, c, options=StepOptions.from_deg(30.0, t_end=3.0))
    assert res.meta["method"] == "stepped"
    assert np.abs(res.u).max() <= 6.0 + 1e-12
    assert res.output("theta")[-1] == pytest.approx(math.radians(30.0), abs=math.radians(1.0))
    rig = VirtualRig(seed=0)
    rr = rig.run(BangPD(rig.dt), 3.0, reference=lambda t: math.radians(30.0))
    assert rr.trip is None
    assert rr.columns["theta"][-1] == pytest.approx(math.radians(30.0), abs=math.radians(2.0))


def test_rig_differentiator_is_the_one_filtered_differentiator():
    # the rig's estimator (an Observer in the rig controller) gives the same rates as
    # FilteredDifferentiator.update, whose exactness on a ramp is checked in its doctest
    from flexlink.control.observers import FilteredDifferentiator, differentiator_observer
    from flexlink.rig.design import design_model

    lin = design_model("lumped")
    dt = 1e-3
    obs = differentiator_observer(
        lin, dt, ["theta", "alpha", "theta_dot", "alpha_dot"], outputs=["theta", "alpha"]
    )
    fd = FilteredDifferentiator(200.0, dt)
    rng = np.random.default_rng(0)
    ys = np.cumsum(rng.normal(size=(50, 2)) * 1e-3, axis=0)
    xo = obs.x0_y @ ys[0]
    for y in ys:
        est = obs.C_est @ xo + obs.D_est @ y
        assert np.allclose(est, fd.update(y), rtol=1e-12, atol=1e-15)
        xo = obs.A @ xo + obs.B @ np.r_[0.0, y]
