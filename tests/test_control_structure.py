"""Reference structure, feed-forward, integral action, gain mapping, shaping, observers."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from flexlink.control.controller import (
    StateFeedback,
    controller_from_dict,
    lqr_integral,
    with_feedforward,
)
from flexlink.control.lqr import lqr
from flexlink.control.mapping import map_controller, map_gains, thesis_mapping_spec
from flexlink.control.observers import FilteredDifferentiator, kalman, luenberger
from flexlink.control.shaping import ei, residual_vibration, zv, zvd
from flexlink.core.linear import LinearModel
from flexlink.errors import DesignError

QV = "diag(1,1,1,2.5,0.001)"  # Appendix V


def _ray_controller(refs):
    lin = refs.rayleigh_model()
    return lin, StateFeedback(lqr(lin, Q=QV).K, lin.states, lin.roles["hub_angle"])


def test_reference_found_by_role_whatever_the_order(refs):
    lin = refs.rayleigh_model()
    perm = [4, 0, 3, 1, 2]  # hub rotation first
    P = np.eye(5)[perm]
    lin2 = LinearModel(
        P @ refs.RAY_A @ P.T,
        P @ refs.RAY_B,
        np.eye(5),
        np.zeros((5, 1)),
        states=[refs.RAY_STATES[i] for i in perm],
        roles=lin.roles,
    )
    K = lqr(lin, Q=QV).K
    c1 = StateFeedback(K, lin.states, "beam.1.C.q[1]")
    c2 = StateFeedback(K @ P.T, lin2.states, lin2.roles["hub_angle"])
    assert c2.ref_index == 0
    assert c1.dc_gain(lin) == pytest.approx(c2.dc_gain(lin2), rel=1e-10)


def test_steady_state_error_of_thesis_structure_matches_simulation(refs):
    lin, c = _ray_controller(refs)
    r = np.deg2rad(80)
    _, x, _ = refs.step_sim(refs.RAY_A, refs.RAY_B, c.K, 4, r, t_end=40.0, dt=1e-3)
    sse_sim = abs(r - x[-1, 4]) / r * 100
    # the plant does not integrate (spurious ground stiffness): a large error remains
    assert c.steady_state_error_pct(lin) == pytest.approx(sse_sim, rel=1e-3)
    assert sse_sim > 3.0


def test_feedforward_and_integral_remove_the_error(refs):
    lin, c = _ray_controller(refs)
    ff = with_feedforward(c, lin)
    r = np.deg2rad(80)
    _, x, _ = refs.step_sim(refs.RAY_A, refs.RAY_B, ff.K, 4, r * ff.Nbar, t_end=40.0)
    assert x[-1, 4] == pytest.approx(r, rel=1e-6)
    ci = lqr_integral(lin, QV, 1.0, q_integral=100.0)
    assert ci.Ki.shape == (1, 1) and ci.K.shape == (1, 5)
    assert ci.steady_state_error_pct(lin) == pytest.approx(0.0, abs=1e-8)
    # integral closed loop: eigenvalues equal the augmented LQR's
    Aa = np.zeros((6, 6))
    Aa[:5, :5] = refs.RAY_A
    Aa[5, 4] = -1.0
    Ba = np.vstack([refs.RAY_B, [[0.0]]])
    Qa = np.diag([1, 1, 1, 2.5, 0.001, 100.0])
    Ka = Ba.T @ sla.solve_continuous_are(Aa, Ba, Qa, np.eye(1))
    ev_ref = np.sort_complex(np.linalg.eigvals(Aa - Ba @ Ka))
    assert np.allclose(np.sort_complex(ci.closed_loop_eigenvalues(lin)), ev_ref, rtol=1e-6)


def test_closed_loop_voltage_output_includes_the_kick(refs):
    lin = refs.lumped_model()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)").K, lin.states, "theta")
    cl = c.closed_loop(lin)
    assert cl.outputs[-1] == "V_cmd"
    r = np.deg2rad(80)
    # u(0) = K e r = sqrt(150) * 1.396 = 17.1 V
    assert (cl.D[-1, 0] * r) == pytest.approx(np.sqrt(150) * r, rel=1e-9)
    assert (cl.D[-1, 0] * r) == pytest.approx(17.1, abs=0.05)


def test_controller_json_round_trip_and_errors(refs):
    lin, c = _ray_controller(refs)
    c2 = controller_from_dict(c.to_dict(), lin)
    assert np.array_equal(c2.K, c.K) and c2.ref_state == c.ref_state
    with pytest.raises(DesignError, match="lacks"):
        controller_from_dict({"K": [[1.0]]}, lin)
    with pytest.raises(DesignError, match="map the gains"):
        controller_from_dict(c.to_dict(), refs.lumped_model())


def test_mapping_single_to_seven_elements_thesis_rule(refs):
    src = refs.RAY_STATES
    tgt = (
        [f"beam.{i}.J2.p" for i in range(7, 0, -1)]
        + ["motor.La.p", "hub.J.p"]
        + [f"beam.{i}.C.q[2]" for i in range(7, 0, -1)]
        + ["beam.1.C.q[1]"]
    )
    roles = {"hub_angle": "beam.1.C.q[1]"}
    spec = thesis_mapping_spec(src, tgt, source_roles=roles, target_roles=roles)
    assert spec["beam.1.C.q[1]"] == ["beam.1.C.q[1]"]
    assert sorted(spec["beam.1.C.q[2]"]) == sorted(f"beam.{i}.C.q[2]" for i in range(1, 8))
    assert len(spec["beam.1.J2.p"]) == 7
    K = np.array([[1.0, 2.0, 3.0, 4.0, 5.0]])
    gm = map_gains(K, src, tgt, spec)
    assert gm.unmapped == []
    assert gm.K.shape == (1, 17)
    assert gm.K[0, tgt.index("hub.J.p")] == 3.0
    assert gm.K[0, tgt.index("beam.1.C.q[1]")] == 5.0
    assert all(gm.K[0, tgt.index(f"beam.{i}.C.q[2]")] == 4.0 for i in range(1, 8))
    with pytest.raises(DesignError, match="both"):
        map_gains(K, src, tgt, {"hub.J.p": ["hub.J.p"], "motor.La.p": ["hub.J.p"]})
    with pytest.raises(DesignError, match="not among"):
        map_gains(K, src, tgt, {"nope": ["hub.J.p"]})


def test_map_controller_on_bundled_seven_element_model():
    from flexlink.models.registry import load_model

    m1 = load_model("thesis-rayleigh", {"N": 1}).linearize().dense()
    m7 = load_model("thesis-rayleigh", {"N": 7}).linearize().dense()
    c = StateFeedback(lqr(m1, Q=QV).K, m1.states, m1.states[m1.state_index("hub_angle")])
    c7 = map_controller(c, m7)
    assert c7.K.shape == (1, m7.n_states)
    assert c7.info["unmapped"] == []
    ev = np.linalg.eigvals(m7.A - m7.B @ c7.K)  # independent of the controller class
    assert np.max(ev.real) < 0


def _shaped_undamped(shaper, w, t):
    # hand superposition of 1 - cos(w (t - ti)) (unit-DC-gain undamped oscillator)
    y = np.zeros_like(t)
    for a, ti in zip(shaper.amplitudes, shaper.times, strict=True):
        y += a * np.where(t >= ti, 1 - np.cos(w * (t - ti)), 0.0)
    return y


@pytest.mark.parametrize("w", [5.0, 18.5, 60.0])
def test_zv_leaves_no_residual_vibration_on_undamped_oscillator(w):
    s = zv(w, 0.0)
    assert s.amplitudes.sum() == pytest.approx(1.0)
    t = np.linspace(s.duration, s.duration + 10, 2001)
    y = _shaped_undamped(s, w, t)
    assert np.max(np.abs(y - 1.0)) < 1e-12
    # unshaped: vibration of amplitude 1
    assert np.max(np.abs((1 - np.cos(w * t)) - 1.0)) > 0.99


def test_zv_against_simulated_oscillator():
    w, z = 18.5, 0.05
    s = zv(w, z)
    A = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    B = np.array([[0.0], [w * w]])
    dt = 1e-4
    Phi = sla.expm(A * dt)
    G = np.linalg.solve(A, (Phi - np.eye(2)) @ B)
    t = np.arange(0, 3.0, dt)
    r = s.step(1.0, t)
    x = np.zeros(2)
    ys = []
    for k in range(t.size):
        ys.append(x[0])
        x = Phi @ x + (G * r[k]).ravel()
    ys = np.array(ys)
    after = t > s.duration + 1e-3
    # shaping impulses fall between grid points: residual ~ w dt, far below the unshaped 1
    assert np.max(np.abs(ys[after] - 1.0)) < 0.01


def test_zvd_and_ei_properties():
    w = 10.0
    s = zvd(w, 0.0)
    assert residual_vibration(s, w) == pytest.approx(0.0, abs=1e-12)
    # derivative wrt frequency is zero too: +-2 % frequency error leaves < 0.1 % vibration
    assert residual_vibration(s, 1.02 * w) < 1e-3
    e = ei(w, 0.0, V=0.05)
    assert residual_vibration(e, w) == pytest.approx(0.05, abs=1e-12)
    assert residual_vibration(e, 0.9 * w) < residual_vibration(zv(w), 0.9 * w)
    with pytest.raises(DesignError):
        zv(-1.0)
    with pytest.raises(DesignError):
        zvd(1.0, 1.2)


def test_filtered_differentiator_matches_transfer_function():
    d = FilteredDifferentiator(omega_c=100.0)
    lm = d.linear_model(1)
    import control

    tf = control.ss2tf(lm.to_control()[1, 0])
    s_ref = control.tf([100.0, 0.0], [1.0, 100.0])
    w = np.logspace(0, 3, 7)
    assert np.allclose(tf(1j * w), s_ref(1j * w), rtol=1e-10)


def test_luenberger_kalman_and_lqg_closed_loop(refs):
    lin = refs.lumped_model()
    obs = luenberger(lin, "-100,-120,-140,-160")
    assert obs.outputs == ["theta", "alpha"]
    assert np.allclose(
        np.sort(np.linalg.eigvals(lin.A - obs.L @ obs.C).real), [-160, -140, -120, -100], rtol=1e-6
    )
    kf = kalman(lin, process_noise=1.0, measurement_noise=1e-6)
    assert np.max(kf.eigenvalues.real) < 0
    # filter Riccati against scipy
    P = sla.solve_continuous_are(lin.A.T, obs.C.T, lin.B @ lin.B.T, 1e-6 * np.eye(2))
    assert np.allclose(kf.L, P @ obs.C.T / 1e-6, rtol=1e-5)
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)").K, lin.states, "theta")
    cl = c.closed_loop(lin, observer=obs)  # the design's one controller object, with observer
    ev = np.sort_complex(np.linalg.eigvals(cl.A))
    # separation principle: controller poles and observer poles
    ref = np.sort_complex(
        np.concatenate(
            [np.linalg.eigvals(lin.A - lin.B @ c.K), np.linalg.eigvals(lin.A - obs.L @ obs.C)]
        )
    )
    assert np.allclose(ev, ref, rtol=1e-6, atol=1e-6)
    # same DC gain as the state-feedback loop
    x = -np.linalg.solve(cl.A, cl.B)[:, 0]
    assert x[0] == pytest.approx(1.0, rel=1e-9)
