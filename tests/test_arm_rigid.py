"""``rigid_k = true``: rigid links, against a hand-derived mass matrix, the bond-graph arm of
``models/data/rigid_two_link.toml`` and the ``EI -> infinity`` limit of flexible links.

Hand derivation (Lagrange; De Luca's values: links L = 0.5 m, uniform rods of
m_l = rhoA L = 0.1 kg, rotors J_r = 0.1 kg m^2 turning with each link, elbow servo
m_h = 1 kg at link 1's tip, payload m_p = 0.1 kg, J_p = 5e-4 kg m^2 at link 2's tip):

    M22 = J_r + J_p + m_l L^2/3 + m_p L^2
    M12 = M22 + c,   c = (m_l L/2 + m_p L) L cos(theta_2)
    M11 = J_r + m_l L^2/3 + (m_h + m_l + m_p) L^2 + M22 + 2 c
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexlink.bondgraph.nonlinear import NonlinearSystem
from flexlink.errors import ParameterError
from flexlink.models.arm_sim import integrate
from flexlink.models.filemodel import bundled_file, load_file_model
from flexlink.models.registry import load_model

L, ML, MH, MP, JP, JR = 0.5, 0.1, 1.0, 0.1, 5e-4, 0.1
Q0 = (0.2, 0.5)
BREAKS = [0.0, 0.5, 1.0, 2.0]
# the TOML's parameters set to De Luca's arm (J2: rotor 2 plus the payload's inertia, which
# turns with link 2; no elbow spring)
TOML = {
    "L1": L,
    "L2": L,
    "rhoA1": ML / L,
    "rhoA2": ML / L,
    "m1": MH,
    "m2": MP,
    "J1": JR,
    "J2": JR + JP,
    "k2": 0.0,
    "q1_0": Q0[0],
    "q2_0": Q0[1],
}


def torques(t: float) -> np.ndarray:
    """Torque pulses: +-0.5 N m on joint 1, +-0.2 N m on joint 2 over the first second."""
    if t < 0.5:
        return np.array([0.5, 0.2])
    if t < 1.0:
        return np.array([-0.5, -0.2])
    return np.zeros(2)


def _piecewise(f, y0, t_eval):
    """DOP853 (rtol = atol = 1e-12) across the torque steps, one smooth piece at a time."""
    out = []
    y = np.asarray(y0, float)
    for a, b in zip(BREAKS[:-1], BREAKS[1:], strict=True):
        u = torques(0.5 * (a + b))
        sel = t_eval[(t_eval >= a) & ((t_eval < b) | (b == BREAKS[-1]))]
        sol = solve_ivp(
            lambda t, x, u=u: f(t, x, u),
            (a, b),
            y,
            t_eval=sel,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
            dense_output=True,
        )
        assert sol.success
        out.append(sol.y.T)
        y = sol.sol(b)
    return np.concatenate(out)


def test_rigid_mass_matrix_equals_hand_lagrange():
    s = load_model("arm", {"params": "deluca", "rigid": "true", "q_2": "0.7"}).system
    assert s.nx == 4 and s.state_names() == ["theta_1", "theta_2", "dtheta_1", "dtheta_2"]
    M22 = JR + JP + ML * L**2 / 3 + MP * L**2
    c = (ML * L / 2 + MP * L) * L * np.cos(0.7)
    M11 = JR + ML * L**2 / 3 + (MH + ML + MP) * L**2 + M22 + 2 * c
    hand = np.array([[M11, M22 + c], [M22 + c, M22]])
    np.testing.assert_allclose(s.mass_matrix(s.initial_state()), hand, rtol=1e-13)


def test_rigid_arm_equals_the_bond_graph_arm_over_a_torque_pulse():
    arm = load_model("arm", {"params": "deluca", "rigid": "true", "q_1": Q0[0], "q_2": Q0[1]})
    s = arm.system
    nl = NonlinearSystem(load_file_model(bundled_file("rigid_two_link"), TOML).graph)
    assert nl.states == ["J1.p", "J2.p", "q1.q", "q2.q"]
    t = np.linspace(0.0, 2.0, 201)
    xa = _piecewise(s.rhs, s.initial_state(), t)
    xb = _piecewise(nl.rhs, nl.x0, t)
    J1 = JR + ML * L**2 / 3  # the bond graph's hub inertias (rods folded in)
    J2 = JR + JP - ML * L**2 / 6
    w1 = xb[:, 0] / J1
    assert np.max(np.abs(xa[:, 0] - xb[:, 2])) < 1e-8  # theta_1
    assert np.max(np.abs(xa[:, 1] - xb[:, 3])) < 1e-8  # theta_2
    assert np.max(np.abs(xa[:, 2] - w1)) < 1e-8
    assert np.max(np.abs(xa[:, 3] - (xb[:, 1] / J2 - w1))) < 1e-8
    ya = np.array([s.outputs(x) for x in xa])
    yb = np.array([nl.output(0.0, x, [0.0, 0.0]) for x in xb])
    names = s.output_names()
    for k in ("x_tip", "y_tip"):
        assert np.max(np.abs(ya[:, names.index(k)] - yb[:, nl.outputs.index(k)])) < 1e-8
    assert np.ptp(xa[:, 0]) > 0.1 and np.ptp(xa[:, 1]) > 0.1  # both joints really swing
    # the arm's own integrator (implicit midpoint, h = 1 ms: second order) on the same run
    U = np.array([torques(ti) for ti in t])
    res = integrate(s, t, U, s.initial_state())
    assert res.message is None
    assert np.max(np.abs(res.x[:, :2] - xa[:, :2])) < 1e-6  # measured 2.4e-8


def test_stiff_links_tend_to_the_rigid_arm():
    # EI -> infinity: the flexible arm's joint-angle transfer functions approach the rigid
    # arm's, the difference falling as 1/EI (the elastic compliance)
    rigid = load_model("arm", {"params": "deluca", "rigid": "true", "q_2": "0.5"}).linearize()

    def g(lin):
        A, B, C = (np.asarray(getattr(lin, k)) for k in "ABC")
        rows = [lin.outputs.index("theta_1"), lin.outputs.index("theta_2")]
        s = 2j  # well below every flexible mode
        return C[rows] @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B)

    gr = g(rigid)
    errs = []
    for EI in (1e2, 1e4):
        flex = load_model("arm", {"params": "deluca", "N": 4, "EI": EI, "q_2": "0.5"}).linearize()
        errs.append(np.max(np.abs(g(flex) - gr)) / np.max(np.abs(gr)))
    assert errs[1] < 1e-4
    assert 50 < errs[0] / errs[1] < 200  # ~1/EI
    # and the nonlinear runs: 0.3 s of the pulse with EI = 1e4 against rigid links
    t = np.arange(0.0, 0.3 + 1e-12, 1e-3)
    U = np.array([torques(ti) for ti in t])
    sr = load_model("arm", {"params": "deluca", "rigid": "true"}).system
    sf = load_model("arm", {"params": "deluca", "N": 2, "EI": 1e4, "zeta": 0.05}).system
    xr = integrate(sr, t, U, sr.initial_state()).x
    xf = integrate(sf, t, U, sf.initial_state()).x
    for k in range(2):
        d = np.max(np.abs(xf[:, sf.i_theta[k]] - xr[:, k]))
        assert d < 1e-3 * np.ptp(xr[:, k]), (k, d)


def test_rigid_mixed_with_flexible_and_bad_value():
    lin = load_model("arm", {"rigid_1": "true", "N": 3}).linearize()
    assert not any(s.startswith("link1.") for s in lin.states)
    assert any(s.startswith("link2.") for s in lin.states)
    cfg = load_model("arm", {"rigid": True}).cfg
    assert all(lk.rigid for lk in cfg.links)
    with pytest.raises(ParameterError, match="rigid_2"):
        load_model("arm", {"rigid_2": "yes"})
