"""The continuous Riccati solver behind ``lqr``/``lqe``: SLICOT's Schur method (SB02MD)
with scipy's pencil method as the fallback.

References: scipy's ``solve_continuous_are`` (QZ on the extended pencil, an independent
algorithm), the Riccati residual written out, and closed-form solutions.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import scipy.linalg

from flexlink.control.lqr import lqe, lqr
from flexlink.errors import DesignError


def _random_plant(n: int, m: int, seed: int):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    Q = np.diag(rng.uniform(0.5, 5.0, n))
    R = np.diag(rng.uniform(0.5, 2.0, m))
    return A, B, Q, R


@pytest.mark.parametrize("n, m, seed", [(2, 1, 0), (4, 1, 1), (9, 2, 2), (30, 3, 3)])
def test_schur_solution_equals_scipy_pencil(n, m, seed):
    A, B, Q, R = _random_plant(n, m, seed)
    res = lqr(A, B, Q, R)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    assert np.allclose(res.P, P, rtol=1e-8, atol=1e-10 * np.abs(P).max())
    assert np.allclose(res.K, np.linalg.solve(R, B.T @ P), rtol=1e-8, atol=1e-10)
    resid = A.T @ res.P + res.P @ A - res.P @ B @ np.linalg.solve(R, B.T) @ res.P + Q
    assert np.abs(resid).max() < 1e-9 * np.abs(A.T @ res.P).max()
    assert np.all(res.E.real < 0)


def test_double_integrator_closed_form():
    # x'' = u, Q = diag(q, 0), R = 1: K = [sqrt(q), sqrt(2 sqrt(q))]
    q = 9.0
    K = lqr([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.diag([q, 0.0]), 1.0).K
    assert np.allclose(K, [[np.sqrt(q), np.sqrt(2 * np.sqrt(q))]], rtol=1e-12)


def test_poorly_conditioned_schur_basis_falls_back_to_scipy(monkeypatch):
    # a threshold no basis meets: every design goes through scipy's pencil method
    A, B, Q, R = _random_plant(6, 2, 5)
    fast = lqr(A, B, Q, R)
    monkeypatch.setattr(importlib.import_module("flexlink.control.lqr"), "_SCHUR_RCOND", 2.0)
    slow = lqr(A, B, Q, R)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    assert np.array_equal(slow.P, 0.5 * (P + P.T))
    assert np.allclose(fast.K, slow.K, rtol=1e-9, atol=1e-12)


def test_schur_failure_falls_back_and_reports_no_stabilising_solution():
    # an unstable mode that B cannot reach: SB02MD does not give a stabilising solution,
    # scipy neither; the design is refused
    A = np.diag([1.0, -2.0])
    B = np.array([[0.0], [1.0]])
    with pytest.raises(DesignError, match="stabilising"):
        lqr(A, B, np.eye(2), 1.0)


def test_lqe_is_the_dual_of_lqr():
    # L of (A, G, C) is K^T of (A^T, C^T) with Q = G QN G^T (scipy as the reference)
    A, G, _, _ = _random_plant(5, 2, 7)
    C = np.random.default_rng(8).normal(size=(2, 5))
    QN, RN = np.diag([1.0, 3.0]), np.diag([0.5, 2.0])
    L = lqe(A, G, C, QN, RN).L
    P = scipy.linalg.solve_continuous_are(A.T, C.T, G @ QN @ G.T, RN)
    assert np.allclose(L, P @ C.T @ np.linalg.inv(RN), rtol=1e-8, atol=1e-10)
