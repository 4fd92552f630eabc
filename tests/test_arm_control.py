"""MIMO LQR and decentralised joint PD on the nonlinear ``arm`` (Python API)."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.control.arm import ArmJointPD, ArmLQR, arm_closed_loop
from flexlink.errors import DesignError

# De Luca's arm with 2 elements per link, 2 % modal damping and a stator inertia at the
# elbow (with J_stator = 0 the elbow torque's reaction drives link 1's bare FE tip
# rotation, whose stiff modes a 1 kHz sampled loop destabilises; docs/arm.md)
SETS = {"N": 2, "zeta": 0.02, "J_stator_2": 0.01}
TARGETS = {"theta_1": np.deg2rad(30.0), "theta_2": np.deg2rad(-20.0)}


@pytest.fixture(scope="module")
def lqr_run():
    c = ArmLQR(SETS, TARGETS)
    return c, arm_closed_loop(c, t_end=4.0, dt=1e-3)


def test_lqr_tracks_both_joints_on_the_nonlinear_arm(lqr_run):
    c, r = lqr_run
    # the discrete closed loop of the linearisation is stable
    assert np.max(np.abs(c.closed_loop_poles)) < 1.0
    assert r.message is None
    for name, target in TARGETS.items():
        assert abs(r.outputs[name][-1] - target) < 0.01 * abs(target)
        m = r.metrics[name]
        assert np.isfinite(m.settling_time) and m.settling_time < 4.0
    # the straight arm is 1 m long; at the target pose the tip is where the angles put it
    q1, q2 = TARGETS["theta_1"], TARGETS["theta_2"]
    x = 0.5 * np.cos(q1) + 0.5 * np.cos(q1 + q2)
    assert abs(r.outputs["x_tip"][-1] - x) < 5e-3


def test_joint_pd_baseline_runs_and_is_slower_than_lqr(lqr_run):
    pd = ArmJointPD(SETS, TARGETS)
    r = arm_closed_loop(pd, t_end=4.0, dt=1e-3)
    assert r.message is None
    e0 = abs(TARGETS["theta_1"])
    assert abs(r.outputs["theta_1"][-1] - TARGETS["theta_1"]) < 0.2 * e0  # moving there
    lqr = lqr_run[1]
    err_pd = abs(r.outputs["theta_2"][-1] - TARGETS["theta_2"])
    err_lqr = abs(lqr.outputs["theta_2"][-1] - TARGETS["theta_2"])
    assert err_lqr < err_pd


@pytest.mark.parametrize(
    "targets,sets,word",
    [
        ({"theta_3": 0.1}, {}, "theta_3"),
        ({"theta_2": 0.1}, {"joint_2": "free"}, "free"),
        ({"theta_1": 0.1}, {"joint_2": "free"}, "free joint"),
    ],
)
def test_bad_targets(targets, sets, word):
    with pytest.raises(DesignError, match=word):
        ArmLQR({**SETS, **sets}, targets)
