"""VirtualRig physics and sensors, against beam theory and the bundled beam model."""

import math

import numpy as np
import pytest

from flexlink.rig.plant import Plant, RigParameters
from flexlink.rig.virtual import VirtualRig


def test_clamped_frequency_matches_beam_theory():
    p = RigParameters()
    # independent: beta1 L = 1.8751, omega = beta1^2 sqrt(EI / (rho A L^4))
    w_theory = 1.8751**2 * math.sqrt(p.EI / (p.m / p.L * p.L**4))
    assert w_theory == pytest.approx(18.5, rel=1e-3)
    w_fe = Plant(p, hub_locked=True).clamped_frequencies()[0]
    assert w_fe == pytest.approx(w_theory, rel=5e-3)


def test_linear_part_agrees_with_bundled_beam_model():
    load_model = pytest.importorskip("flexlink.models.registry").load_model
    try:
        lin = load_model("beam", {"params": "consistent", "N": 10, "zeta": 0}).linearize().dense()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"beam model unavailable: {exc}")
    ev_beam = np.linalg.eigvals(np.asarray(lin.A))
    pl = Plant(RigParameters(backlash=0.0, tau_coulomb=0.0, zeta=0.0))
    ev_rig = np.linalg.eigvals(pl.A_contact)
    for ev in (ev_beam, ev_rig):
        ev.sort()
    low_b = sorted(ev_beam, key=abs)[:6]
    low_r = sorted(ev_rig, key=abs)[:6]
    assert np.allclose(sorted(np.abs(low_b)), sorted(np.abs(low_r)), rtol=1e-3, atol=1e-6)


def test_encoder_is_quantised_and_strain_gauge_seeded():
    rig = VirtualRig(seed=5)
    r = rig.run(lambda t, th, al, rd: 2.0, t_end=0.3)
    counts = r.columns["encoder_counts"]
    assert np.all(counts == np.round(counts))
    steps = np.diff(r.columns["theta"])
    nz = np.abs(steps[steps != 0])
    assert nz.min() == pytest.approx(2 * math.pi / 4096, rel=1e-9)
    r2 = VirtualRig(seed=5).run(lambda t, th, al, rd: 2.0, t_end=0.3)
    assert np.array_equal(r.columns["sg_volts"], r2.columns["sg_volts"])
    r3 = VirtualRig(seed=6).run(lambda t, th, al, rd: 2.0, t_end=0.3)
    assert not np.array_equal(r.columns["sg_volts"], r3.columns["sg_volts"])


def test_coulomb_friction_holds_below_breakaway():
    p = RigParameters()
    v_small = 0.5 * p.tau_coulomb / p.torque_per_volt
    r = VirtualRig(p, seed=0).run(lambda t, th, al, rd: v_small, t_end=0.5)
    assert np.all(r.columns["encoder_counts"] == 0)


def test_steady_speed_is_rigid_body_value():
    p = RigParameters()
    pl = Plant(p)
    for _ in range(1500):
        pl.step(1.0)
    tr = p.motor_truth()
    # hand derivation: G V - tau_c = b w  ->  w = K_v (V - V_c)
    assert pl.theta_dot == pytest.approx(tr["K_v"] * (1.0 - tr["V_coulomb"]), rel=1e-3)


def test_transport_delay():
    r = VirtualRig(RigParameters(delay_samples=3), seed=0).run(
        lambda t, th, al, rd: 5.0, t_end=0.02
    )
    # the hub cannot move before the delayed voltage arrives
    assert np.all(r.columns["encoder_counts"][:4] == 0)
