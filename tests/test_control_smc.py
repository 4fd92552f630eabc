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
def test_reaches_boundary_layer_in_predicted_time(lin, eta, width_deg):
    r = math.radians(80.0)
    c = sliding_mode(lin, eta=eta, boundary_layer_deg=width_deg)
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
