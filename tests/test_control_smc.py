"""Sliding mode: reaches the boundary layer in the hand-predicted time, stays in it, the
linear law inside the layer, S B = 1, too thin a layer rejected."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink.control._sampled import run_sampled
from flexlink.control.smc import sliding_mode
from flexlink.errors import DesignError
from flexlink.models.registry import load_model


@pytest.fixture(scope="module")
def lin():
    return load_model("lumped").linearize().dense()


@pytest.mark.parametrize("eta,width_deg", [(None, 5.0), (10.0, 2.0), (3.0, 8.0)])
def test_reaches_boundary_layer_in_predicted_time_constant_rate(lin, eta, width_deg):
    r = math.radians(80.0)
    c = sliding_mode(lin, eta=eta, boundary_layer_deg=width_deg, q=0.0)
    eta_v = 3.5 * r if eta is None else eta
    phi = math.radians(width_deg)
    # from rest σ(0) = −r (σ is the surface as a hub-angle error): t_r = (r − φ)/η
    t_pred = (r - phi) / eta_v
    run_sampled(lin, c, r, t_end=t_pred + 1.0)
    s = np.abs(np.asarray(c.s_history))
    k_in = int(np.argmax(s <= phi + 1e-12))
    T = c.dt
    assert abs(k_in * T - t_pred) <= T + 1e-12
    assert np.all(s[k_in:] <= phi + 1e-9)  # stays in the layer (on the model)
    # outside the layer σ falls by T η per sample; inside it decays by (1 − T η/φ)
    sig = np.asarray(c.s_history)
    np.testing.assert_allclose(np.diff(sig[: k_in - 1]), T * eta_v, rtol=1e-8)
    ratio = 1 - T * eta_v / phi
    np.testing.assert_allclose(
        sig[k_in + 1 : k_in + 50], ratio * sig[k_in : k_in + 49], rtol=1e-7, atol=1e-13
    )


@pytest.mark.parametrize("q,width_deg", [(None, 5.0), (50.0, 2.0), (300.0, 8.0)])
def test_reaches_boundary_layer_in_predicted_time_exponential(lin, q, width_deg):
    # hand derivation: outside the layer σ⁺ = (1 − qT) σ + T η (σ < 0), so
    # σ_k + η/q = (1 − qT)^k (σ_0 + η/q); the layer |σ| ≤ φ is reached at the first k with
    # (1 − qT)^k (r − η/q)... written for |σ|: |σ_k| + η/q = (1 − qT)^k (r + η/q)
    r = math.radians(80.0)
    c = sliding_mode(lin, q=q, boundary_layer_deg=width_deg)
    qv, eta, phi, T = c.q, 3.5 * r, math.radians(width_deg), 1e-3
    assert qv > 0
    k_pred = math.ceil(math.log((phi + eta / qv) / (r + eta / qv)) / math.log(1 - qv * T))
    run_sampled(lin, c, r, t_end=k_pred * T + 0.5)
    sig = np.asarray(c.s_history)
    k_in = int(np.argmax(np.abs(sig) <= phi + 1e-12))
    assert k_in == k_pred
    assert c.reaching_time(np.zeros(4), r) == pytest.approx(k_pred * T, abs=1e-12)
    k = np.arange(k_in)
    np.testing.assert_allclose(
        np.abs(sig[:k_in]) + eta / qv, (1 - qv * T) ** k * (r + eta / qv), rtol=1e-8
    )
    assert np.all(np.abs(sig[k_in:]) <= phi + 1e-9)  # stays in the layer (on the model)


def test_stable_over_the_bench_perturbations(lin):
    """Stiffness ±30 %, payload 0–50 g (and both at once): the sampled loop, inside and
    outside the layer, has every eigenvalue inside the unit circle (loop built here from
    S and scipy's ZOH, independently of the controller), and the step settles."""
    import scipy.signal

    r = math.radians(80.0)
    c = sliding_mode(lin)
    assert c.design["robust_stable"]
    for ov in ({"Ks": 0.7 * 1.3}, {"Ks": 1.3 * 1.3}, {"payload_mass": 0.05},
               {"Ks": 0.7 * 1.3, "payload_mass": 0.05}):  # fmt: skip
        p = load_model("lumped", ov).linearize().dense()
        A, B = np.asarray(p.A, float), np.asarray(p.B, float)
        Phi, G, *_ = scipy.signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), 1e-3)
        Phi0, G0, *_ = scipy.signal.cont2discrete(
            (np.asarray(lin.A, float), np.asarray(lin.B, float), np.eye(4), np.zeros((4, 1))),
            1e-3,
        )
        S = c.S
        for gain in (c.q, c.q + c.eta / c.phi):  # outside, inside the layer
            K = (S - S @ Phi0 - 1e-3 * gain * S) / float(S @ G0[:, 0])
            assert np.max(np.abs(np.linalg.eigvals(Phi + np.outer(G[:, 0], K)))) < 1.0, ov
        res = run_sampled(p, c, r, t_end=4.0, vmax=10.0)
        th = res.output("theta")
        assert abs(th[-1] - r) < 0.03 * r, ov  # settles near the target
        assert np.max(np.abs(res.output("alpha"))) < math.radians(20.0), ov


def test_constant_rate_law_is_not_robust(lin):
    # the earlier design (q = 0) diverges with the stiffness 30 % low: why q exists
    p = load_model("lumped", {"Ks": 0.7 * 1.3}).linearize().dense()
    c = sliding_mode(lin, q=0.0)
    res = run_sampled(p, c, math.radians(80.0), t_end=3.0, vmax=10.0)
    assert np.max(np.abs(res.output("alpha"))) > math.radians(60.0)


def test_surface_normalisation_and_continuous_command(lin):
    c = sliding_mode(lin)
    B = np.asarray(lin.B, float)[:, 0]
    assert float(c.S @ B) == pytest.approx(1.0, rel=1e-12)
    res = run_sampled(lin, c, math.radians(80.0), t_end=2.0)
    du = np.abs(np.diff(res.u[:, 0]))
    # no switching: after the first sample the command moves by far less than 2 η-terms
    assert du[1:].max() < 0.1 * np.abs(res.u[:, 0]).max()


def test_too_thin_layer_rejected(lin):
    with pytest.raises(DesignError, match="boundary layer"):
        sliding_mode(lin, eta=100.0, boundary_layer_deg=0.1)
