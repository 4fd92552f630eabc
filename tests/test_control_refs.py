"""Sanity checks of the shared references in conftest.py (the thesis's printed matrices)."""

from __future__ import annotations

import numpy as np


def test_references_are_consistent(appendix_i, refs):
    A, B = appendix_i
    # a rigid-body (zero) eigenvalue and a flexible pair near the link's 18.5 rad/s
    ev = np.linalg.eigvals(A)
    assert np.min(np.abs(ev)) < 1e-9
    assert np.any(np.abs(np.abs(ev) - 18.6) < 0.5)
    assert B.shape == (4, 1)
    assert refs.RAY_A.shape == (5, 5)
    assert refs.rayleigh_model().n_states == 5


def test_step_sim_reaches_the_reference_of_a_first_order_loop(refs):
    # dx/dt = -x + u, u = K (r - x), K = 1: x(t) = r/2 (1 - e^{-2t})
    t, x, u = refs.step_sim([[-1.0]], [[1.0]], [[1.0]], 0, 2.0, t_end=1.0, dt=1e-3)
    np.testing.assert_allclose(x[:, 0], 1.0 - np.exp(-2 * t), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(u, 2.0 - x[:, 0], rtol=1e-12)
