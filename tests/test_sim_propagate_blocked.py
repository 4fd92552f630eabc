"""The blocked recursion of ``sim.linear.propagate`` (small systems, ``min(256 // n, 64)``
steps per product) against scipy.signal.dlsim, an independent implementation."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from flexlink.sim.linear import propagate


def _dlsim(Phi, W, x0):
    """x[k+1] = Phi x[k] + W[k] by scipy: an identity input matrix, the states as output."""
    n = Phi.shape[0]
    sys = (Phi, np.eye(n), np.eye(n), np.zeros((n, n)), 1.0)
    U = np.vstack([W, np.zeros((1, n))])  # dlsim's last input does not reach the states
    _, _, X = scipy.signal.dlsim(sys, U, x0=x0)
    return X


@pytest.mark.parametrize("n", [1, 3, 5, 17, 40])
@pytest.mark.parametrize("T", [5, 1001, 5001])
def test_blocked_recursion_equals_dlsim(n, T):
    rng = np.random.default_rng(n * 7919 + T)
    A = rng.standard_normal((n, n))
    Phi = A / (1.01 * np.max(np.abs(np.linalg.eigvals(A))))  # stable, slowly decaying
    W = rng.standard_normal((T - 1, n))
    x0 = rng.standard_normal(n)
    X = propagate(Phi, W, x0)
    ref = _dlsim(Phi, W, x0)
    assert X.shape == (T, n)
    assert np.max(np.abs(X - ref)) <= 1e-11 * np.max(np.abs(ref))


def test_blocked_recursion_keeps_an_integrator_and_an_undamped_oscillator():
    # a hub angle integrating a constant rate and an undamped mode: no decay to hide errors
    dt, w = 1e-3, 2 * np.pi * 5.0
    c, s = np.cos(w * dt), np.sin(w * dt)
    Phi = np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])
    T = 5000
    W = np.zeros((T - 1, 3))
    W[:, 0] = 1e-3  # +1 mrad per step
    X = propagate(Phi, W, np.array([0.0, 1.0, 0.0]))
    k = np.arange(T)
    assert np.allclose(X[:, 0], 1e-3 * k, rtol=0, atol=1e-12)
    assert np.allclose(X[:, 1], np.cos(w * dt * k), rtol=0, atol=1e-10)
    assert np.allclose(X[:, 2], -np.sin(w * dt * k), rtol=0, atol=1e-10)
