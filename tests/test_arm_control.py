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


def test_joint_pd_loop_poles_equal_the_hand_derived_double_integrator():
    """One rigid link is ``J theta'' = tau``: with ZOH at ``T`` and ``tau = -Kp theta -
    Kd omega`` (the simulated rate, no filter) the loop's characteristic polynomial is
    ``z^2 - (2 - (Kp T^2/2 + Kd T)/J) z + 1 - (Kd T - Kp T^2/2)/J``; ``J`` from De Luca's
    parameters: rotor 0.1 + rhoA L^3/3 (0.2 kg/m, 0.5 m) + payload 0.1 kg at L + 5e-4."""
    J = 0.1 + 0.2 * 0.5**3 / 3 + 0.1 * 0.5**2 + 5e-4
    T, Kp, Kd = 0.01, 40.0, 3.0
    pd = ArmJointPD({"n_links": 1, "rigid": True}, {"theta_1": 0.3}, Kp=[Kp], Kd=[Kd], dt=T,
                    derivative_filter_hz=None)  # fmt: skip
    ref = np.roots([1.0, -(2.0 - (Kp * T**2 / 2 + Kd * T) / J), 1.0 - (Kd * T - Kp * T**2 / 2) / J])
    got = pd.full_loop_poles()
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(ref), rtol=0, atol=1e-12)


def test_joint_pd_loop_poles_follow_the_controllers_own_steps():
    """The loop matrix behind ``full_loop_poles`` (plant, last joint angles, filtered
    rate) propagates a deviation exactly as the controller's ``step`` on the ZOH plant
    does; its eigenvalues are those of that matrix (checked on the flexible arm)."""
    from flexlink.sim.linear import discretize

    pd = ArmJointPD(SETS, TARGETS)
    lin = pd._at_target.linearize()
    Phi, G = (np.asarray(M) for M in discretize(np.asarray(lin.A), np.asarray(lin.B), pd.dt)[:2])
    x_star = np.asarray(lin.meta["operating_point"]["x0"], float)
    rng = np.random.default_rng(3)
    dx = 1e-3 * rng.standard_normal(Phi.shape[0])
    pd.reset(x_star + dx, np.zeros(2))
    u = pd.step(0.0, x_star + dx, np.zeros(2)) - pd.u_star  # first sample: no rate yet
    th_prev, rate = dx[pd.joint_cols], np.zeros(2)
    dx = Phi @ dx + G @ u
    # the same loop by matrix powers: eigen-decomposition of the loop matrix
    z, V = np.linalg.eig(_pd_loop_matrix(pd, Phi, G))
    np.testing.assert_allclose(np.sort_complex(z), np.sort_complex(pd.full_loop_poles()), atol=1e-9)
    c = np.linalg.solve(V, np.concatenate([dx, th_prev, rate]))
    for k in range(1, 40):
        u = pd.step(k * pd.dt, x_star + dx, np.zeros(2)) - pd.u_star
        dx = Phi @ dx + G @ u
        want = (V @ (z**k * c)).real[: Phi.shape[0]]
        np.testing.assert_allclose(dx, want, rtol=0, atol=1e-9 * max(1.0, np.abs(want).max()))


def _pd_loop_matrix(pd, Phi, G):  # noqa: N803
    """The PD loop written out from the controller's law (see ``ArmJointPD.step``)."""
    n, m = Phi.shape[0], len(pd.joint_cols)
    a = np.exp(-2 * np.pi * pd.derivative_filter_hz * pd.dt)
    b = (1 - a) / pd.dt
    A = np.zeros((n + 2 * m, n + 2 * m))
    for i, col in enumerate(pd.joint_cols):
        kp, kd = pd.Kp[i] / pd.gain[i], pd.Kd[i] / pd.gain[i]
        # u_i = -kp theta_i - kd (a r_i + b (theta_i - p_i))
        A[:n, col] -= G[:, i] * (kp + kd * b)
        A[:n, n + i] += G[:, i] * kd * b
        A[:n, n + m + i] -= G[:, i] * kd * a
        A[n + i, col] = 1.0  # p' = theta
        A[n + m + i, col] = b  # r' = a r + b (theta - p)
        A[n + m + i, n + i] = -b
        A[n + m + i, n + m + i] = a
    A[:n, :n] += Phi
    return A


def test_joint_pd_instability_on_the_published_arm_is_predicted():
    """De Luca's arm as published (no elbow stator inertia): the sampled PD destabilises
    link 1's stiff tip rotation; the full-linearisation check says so before the
    nonlinear run blows up, and a stator inertia of 0.01 kg m^2 cures both."""
    for sets, unstable in (({}, True), ({"J_stator_2": 0.01}, False)):
        pd = ArmJointPD(sets, TARGETS)
        assert bool(np.max(np.abs(pd.full_loop_poles())) > 1.0 + 1e-6) is unstable
        r = arm_closed_loop(pd, t_end=0.2, dt=1e-3)
        assert bool(r.message is not None and "blew up" in r.message) is unstable
