"""``beam`` and ``assumed-modes``: structure, signs, outputs, parameter sets, damping."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.errors import ParameterError
from flexlink.models.registry import load_model

L, B_, H, E, M_ = 0.42, 0.02, 0.001, 180e9, 0.065
EI = E * B_ * H**3 / 12


def tf(lin, out, s):
    A, B, C = lin.A, lin.B, lin.C
    i = lin.output_index(out)
    return (C[i] @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B))[0]


def flex(lin, k=2):
    ev = np.linalg.eigvals(lin.A)
    ev = ev[ev.imag > 1e-7 * np.abs(ev).max()]
    return np.sort(np.abs(ev))[:k]


def test_states_inputs_outputs_roles():
    lin = load_model("beam", {"N": 3, "assembly": "direct"}).linearize()
    assert lin.states[:3] == ["hub.theta", "node1.w", "node1.psi"]
    assert lin.states[7:9] == ["hub.theta_dot", "node1.w_dot"]
    assert lin.n_states == 14 and lin.inputs == ["V"]
    assert lin.outputs == ["theta", "alpha", "tip_displacement", "root_strain"]
    assert lin.roles["hub_angle"] == "hub.theta"
    assert lin.state_index("hub_angle") == 0
    lin = load_model("beam", {"N": 3, "La": 1.8e-4, "assembly": "direct"}).linearize()
    assert lin.states[-1] == "motor.i" and lin.n_states == 15
    assert load_model("beam", {"N": 3, "hub": "free", "assembly": "direct"}).linearize().inputs == [
        "tau"
    ]
    clamped = load_model("beam", {"N": 3, "hub": "clamped", "assembly": "direct"}).linearize()
    assert clamped.inputs == ["F_tip"] and clamped.n_states == 12


@pytest.mark.parametrize("model", ["beam", "assumed-modes"])
def test_rigid_body_mode_kept(model):
    lin = load_model(model).linearize()
    ev = np.linalg.eigvals(lin.A)
    assert np.sum(np.abs(ev) < 1e-6) == 1  # motor hub: one zero eigenvalue (theta)
    assert np.all(ev.real < 1e-9)


def test_tip_deflection_sign_matches_lumped():
    # Low frequency: the accelerating hub drags the link, which lags: alpha/theta ~ -c s^2
    # with c > 0. Lumped: c = Js/Ks. Beam (Euler-Bernoulli): inertial load -rhoA x theta''
    # on a cantilever gives a tip deflection 11 q0 L^4 / (120 EI), so c = 11 m L^3/(120 EI).
    s = 0.05
    lum = load_model("lumped").linearize()
    c_l = -(tf(lum, "alpha", s) / tf(lum, "theta", s)) / s**2
    assert c_l == pytest.approx(0.0038274 / 1.3, rel=1e-3)
    for model in ("beam", "assumed-modes"):
        lin = load_model(model, {"N": 20} if model == "beam" else {}).linearize()
        c_b = -(tf(lin, "alpha", s) / tf(lin, "theta", s)) / s**2
        assert c_b == pytest.approx(11 * M_ * L**3 / (120 * EI), rel=2e-3)
    # and a positive voltage turns the hub positively (theta grows)
    lin = load_model("beam", {"N": 5}).linearize()
    assert tf(lin, "theta", s) > 0


def test_static_tip_force_outputs():
    lin = load_model("beam", {"N": 8, "hub": "clamped"}).linearize()
    G = -lin.C @ np.linalg.solve(lin.A, lin.B)  # A is regular (no rigid mode), badly scaled
    g = dict(zip(lin.outputs, G[:, 0], strict=True))
    assert g["theta"] == 0
    assert g["tip_displacement"] == pytest.approx(L**3 / (3 * EI), rel=1e-9)
    assert g["alpha"] == pytest.approx(L**2 / (3 * EI), rel=1e-9)
    assert g["root_strain"] == pytest.approx(H / 2 * L / EI, rel=1e-9)  # kappa(0) = F L / EI


def test_consistent_parameter_set():
    m = load_model("beam", {"params": "consistent", "N": 40, "hub": "clamped"})
    v = m.values
    assert v["J_hub"] == 2.08e-3 and v["m"] == 0.065 and v["L"] == 0.42
    ei = v["E"] * B_ * H**3 / 12
    assert ei == pytest.approx(0.1333, abs=5e-4)
    # EI that gives 18.5 rad/s, by hand: (18.5 / 1.8751^2)^2 rhoA L^4
    assert ei == pytest.approx((18.5 / 1.8751**2) ** 2 * (0.065 / 0.42) * 0.42**4, rel=1e-4)
    assert flex(m.linearize(), 1)[0] == pytest.approx(18.5, rel=5e-4)
    assert not [d for d in m.flags() if d.code == "link-frequency-mismatch"]
    # explicit values win over the set
    m2 = load_model("beam", {"params": "consistent", "J_hub": "1e-3"})
    assert m2.values["J_hub"] == 1e-3
    assert not [d for d in load_model("beam", {"params": "consistent"}).flags()]


def test_mass_density_rule():
    v = load_model("beam").values
    assert v["rho"] == pytest.approx(0.065 / (0.42 * 0.02 * 0.001))
    v = load_model("beam", {"rho": "7850"}).values
    assert v["m"] == pytest.approx(7850 * 0.42 * 0.02 * 0.001)
    v = load_model("beam", {"m": "0.1"}).values
    assert v["rho"] == pytest.approx(0.1 / (0.42 * 0.02 * 0.001))
    with pytest.raises(ParameterError, match="either"):
        load_model("beam", {"m": "0.1", "rho": "7000"})
    for bad in ({"N": "-3"}, {"theory": "bernoulli"}, {"hub": "x"}, {"zeta": "inf"}):
        with pytest.raises(ParameterError):
            load_model("beam", bad)


def test_modal_damping_ratio_on_flexible_modes():
    for hub in ("clamped", "free"):
        lin = load_model("beam", {"N": 6, "zeta": 0.03, "hub": hub}).linearize()
        ev = np.linalg.eigvals(lin.A)
        big = np.abs(ev) > 1e-3
        np.testing.assert_allclose(-ev[big].real / np.abs(ev[big]), 0.03, rtol=1e-6)
        assert np.sum(~big) == (0 if hub == "clamped" else 2)


def test_gear_ratio_is_speed_ratio_and_losses_reduce_torque():
    # La > 0: the back-emf row reads km * Kg * theta_dot (speed ratio 70, not 70 * eta)
    lin = load_model("beam", {"N": 2, "La": 1e-3, "assembly": "direct"}).linearize()
    i = lin.states.index("motor.i")
    j = lin.states.index("hub.theta_dot")
    assert lin.A[i, j] == pytest.approx(-0.0077 * 70 / 1e-3)
    # with a tiny inductance the model tends to La = 0
    s = 2.0
    a = tf(load_model("beam", {"N": 4, "La": 1e-9}).linearize(), "theta", s)
    b = tf(load_model("beam", {"N": 4}).linearize(), "theta", s)
    assert a == pytest.approx(b, rel=1e-6)


def test_rigid_link_limit_matches_motor_inertia():
    # a very stiff link: theta(s)/V(s) = k/(s (J s + c)) with J = J_hub + m L^2/3
    lin = load_model("beam", {"N": 4, "E": 1e15}).linearize()
    k = 0.9 * 0.69 * 70 * 0.0077 / 2.6
    c = 0.015 + k * 70 * 0.0077
    J = 9.76e-5 + 0.065 * 0.42**2 / 3
    s = 3.0
    assert tf(lin, "theta", s) == pytest.approx(k / (s * (J * s + c)), rel=1e-6)


def test_payload_lowers_frequency():
    w0 = flex(load_model("beam", {"N": 10, "hub": "clamped"}).linearize(), 1)[0]
    w1 = flex(load_model("beam", {"N": 10, "hub": "clamped", "payload_mass": 0.02}).linearize(), 1)
    # Rayleigh estimate with the static shape: w^2 = 3EI/L^3 / (0.2427 m + m_p)
    est = np.sqrt(3 * EI / L**3 / (0.2427 * M_ + 0.02))
    assert w1[0] < w0 and w1[0] == pytest.approx(est, rel=0.01)


def test_beam_flags_hand_values():
    f = {d.code: d for d in load_model("beam").flags()}
    d = f["link-frequency-mismatch"].data
    assert d["omega_clamped"] == pytest.approx(27.75, abs=0.01)
    assert d["thickness_for_table"] == pytest.approx(0.001 * (18.5 / d["omega_clamped"]) ** (2 / 3))
    assert d["thickness_for_table"] == pytest.approx(0.763e-3, abs=1e-6)
    assert f["hub-inertia-inconsistent"].data["J_implied"] == pytest.approx(2.0786e-3, rel=1e-4)


def test_assumed_modes_agree_with_beam():
    for over in ({}, {"params": "consistent"}, {"hub": "free"}, {"hub": "clamped"}):
        wb = flex(load_model("beam", {"N": 40, **over}).linearize())
        wa = flex(load_model("assumed-modes", over).linearize())
        np.testing.assert_allclose(wa, wb, rtol=0.01)


def test_assumed_modes_clamped_exact():
    lin = load_model("assumed-modes", {"n_modes": 3, "hub": "clamped"}).linearize()
    scale = np.sqrt(EI / (M_ / L * L**4))
    np.testing.assert_allclose(
        flex(lin, 3), np.array([1.8751, 4.6941, 7.8548]) ** 2 * scale, rtol=1e-4
    )
