"""Finite-element beam matrices and the ``beam`` model against independent beam theory.

References are computed here, independently of flexlink: the exact transfer matrix
``expm(F(omega) L)`` of each beam theory's ODE (Euler-Bernoulli, Rayleigh, Timoshenko),
whose boundary-condition determinant vanishes at the natural frequencies.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq

from flexlink.models import fe
from flexlink.models.registry import load_model

BETA_CF = np.array([1.8751, 4.6941, 7.8548])  # clamped-free beta_n L (issue 3)
BETA_PF = np.array([3.9266, 7.0686, 10.2102])  # pinned-free: tan x = tanh x


def flexible_omegas(lin, k=3):
    ev = np.linalg.eigvals(lin.dense().A)
    scale = np.max(np.abs(ev))
    ev = ev[(ev.imag > 1e-7 * scale)]
    return np.sort(np.abs(ev))[:k]


def _roots(det, w_max, n, w_min=1e-3, steps=4000):
    ws = np.linspace(w_min, w_max, steps)
    vals = np.array([det(w) for w in ws])
    out = []
    for i in range(steps - 1):
        if np.sign(vals[i]) != np.sign(vals[i + 1]):
            out.append(brentq(det, ws[i], ws[i + 1], xtol=1e-12))
            if len(out) == n:
                break
    return np.array(out)


# --- independent references --------------------------------------------------
def eb_hub_det(w, *, EI, rhoA, L, J):
    """Euler-Bernoulli beam on a rigid hub of inertia J turning freely, free tip.

    y = [w, w', w'', w''']; root: w(0) = 0, EI w''(0) = -omega^2 J w'(0) (hub moment
    balance, from Hamilton's principle); tip: w''(L) = w'''(L) = 0.
    """
    b4 = rhoA * w**2 / EI
    F = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [b4, 0, 0, 0.0]])
    T = expm(F * L)
    y_a = np.array([0, 1, -(w**2) * J / EI, 0.0])
    y_b = np.array([0, 0, 0, 1.0])
    Mx = np.array([[T[2] @ y_a, T[2] @ y_b], [T[3] @ y_a, T[3] @ y_b]])
    return np.linalg.det(Mx) / (1 + np.abs(T).max() ** 2)


def rayleigh_cf_det(w, *, EI, rhoA, rhoI, L):
    """Rayleigh beam clamped-free: EI w'''' + rhoI w^2 w'' - rhoA w^2 w = 0;
    free end: w'' = 0, EI w''' + rhoI w^2 w' = 0."""
    F = np.array(
        [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [rhoA * w**2 / EI, 0, -rhoI * w**2 / EI, 0]]
    )
    T = expm(F * L)
    r1 = T[2]
    r2 = EI * T[3] + rhoI * w**2 * T[1]
    Mx = np.array([[r1[2], r1[3]], [r2[2], r2[3]]])
    return np.linalg.det(Mx) / (1 + np.abs(T).max() ** 2)


def timoshenko_cf_det(w, *, EI, rhoA, rhoI, kGA, L):
    """Timoshenko clamped-free: kGA (w'' - psi') + rhoA w^2 w = 0,
    EI psi'' + kGA (w' - psi) + rhoI w^2 psi = 0; y = [w, psi, w', psi'];
    clamped: w = psi = 0; free: psi' = 0, w' - psi = 0."""
    F = np.array(
        [
            [0, 0, 1, 0],
            [0, 0, 0, 1],
            [-rhoA * w**2 / kGA, 0, 0, 1],
            [0, (kGA - rhoI * w**2) / EI, -kGA / EI, 0],
        ]
    )
    T = expm(F * L)
    r1 = T[3]
    r2 = T[2] - T[1]
    Mx = np.array([[r1[2], r1[3]], [r2[2], r2[3]]])
    return np.linalg.det(Mx) / (1 + np.abs(T).max() ** 2)


def test_reference_determinants_reproduce_textbook_roots():
    EI, rhoA, L = 1.0, 1.0, 1.0
    w = _roots(lambda x: eb_hub_det(x, EI=EI, rhoA=rhoA, L=L, J=1e9), 70.0, 3)
    np.testing.assert_allclose(np.sqrt(w), BETA_CF, rtol=1e-4)
    w = _roots(lambda x: eb_hub_det(x, EI=EI, rhoA=rhoA, L=L, J=0.0), 110.0, 3)
    np.testing.assert_allclose(np.sqrt(w), BETA_PF, rtol=1e-4)


# --- element matrices --------------------------------------------------------
def test_element_matrices_symmetric_and_rigid_modes():
    for theory in fe.THEORIES:
        M, K = fe.element_matrices(theory, l=0.3, EI=2.0, rhoA=1.5, rhoI=1e-3, kGA=50.0)
        np.testing.assert_allclose(M, M.T, atol=1e-15)
        np.testing.assert_allclose(K, K.T, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        # translation and rotation (w = x, psi = 1) are stress-free
        for u in (np.array([1, 0, 1, 0.0]), np.array([0, 1, 0.3, 1.0])):
            np.testing.assert_allclose(K @ u, 0, atol=1e-12)
        # total mass: u = translation gives rhoA * l
        t = np.array([1, 0, 1, 0.0])
        assert t @ M @ t == pytest.approx(1.5 * 0.3, rel=1e-12)


def test_timoshenko_reduces_to_rayleigh_for_rigid_shear():
    Mr, Kr = fe.element_matrices("rayleigh", l=0.2, EI=3.0, rhoA=2.0, rhoI=0.01)
    Mt, Kt = fe.element_matrices("timoshenko", l=0.2, EI=3.0, rhoA=2.0, rhoI=0.01, kGA=1e12)
    np.testing.assert_allclose(Mt, Mr, rtol=1e-6, atol=1e-14)
    np.testing.assert_allclose(Kt, Kr, rtol=1e-6)


def test_timoshenko_static_tip_deflection_exact():
    # one element, clamped at node 0, tip force P: delta = P L^3/(3EI) + P L/kGA
    L, EI, kGA, P = 0.7, 2.5, 40.0, 1.3
    _, K = fe.element_matrices("timoshenko", l=L, EI=EI, rhoA=1.0, rhoI=0.0, kGA=kGA)
    u = np.linalg.solve(K[2:, 2:], [P, 0.0])
    assert u[0] == pytest.approx(P * L**3 / (3 * EI) + P * L / kGA, rel=1e-12)


def test_assemble_sizes_and_band():
    M, K = fe.element_matrices("euler-bernoulli", l=0.1, EI=1.0, rhoA=1.0)
    Mg, Kg = fe.assemble(5, M, K)
    assert Mg.shape == (12, 12)
    coo = Mg.tocoo()
    assert np.max(np.abs(coo.row - coo.col)) == 3
    with pytest.raises(ValueError):
        fe.assemble(0, M, K)


def test_clamped_free_betas():
    np.testing.assert_allclose(fe.clamped_free_betas(3), BETA_CF, atol=1e-4)


# --- beam model: clamped-free convergence ------------------------------------
GEOMETRIES = [
    # thesis link: 0.42 m x 20 mm x 1 mm, E = 180 GPa, m = 0.065 kg
    {"L": 0.42, "width": 0.02, "thickness": 0.001, "E": 180e9, "m": 0.065},
    # aluminium bar 0.8 m x 30 mm x 3 mm, E = 70 GPa, rho = 2700
    {"L": 0.8, "width": 0.03, "thickness": 0.003, "E": 70e9, "rho": 2700.0},
]


@pytest.mark.parametrize("geom", GEOMETRIES)
@pytest.mark.parametrize(("N", "tol"), [(10, 5e-3), (40, 5e-4)])
def test_clamped_free_convergence(geom, N, tol):
    lin = load_model("beam", {**geom, "N": N, "hub": "clamped"}).linearize()
    I = geom["width"] * geom["thickness"] ** 3 / 12  # noqa: E741
    rhoA = geom["m"] / geom["L"] if "m" in geom else geom["rho"] * geom["width"] * geom["thickness"]
    exact = BETA_CF**2 * np.sqrt(geom["E"] * I / (rhoA * geom["L"] ** 4))
    w = flexible_omegas(lin)
    # BETA_CF is rounded to 5 digits (relative 3e-5), far below tol
    np.testing.assert_allclose(w, exact, rtol=tol)
    assert np.all(w >= exact * (1 - 1e-4))  # consistent mass: upper bounds


def test_thesis_link_first_mode_27_75():
    w = flexible_omegas(load_model("beam", {"N": 40, "hub": "clamped"}).linearize(), 1)[0]
    hand = 1.8751**2 * np.sqrt(180e9 * 0.02 * 0.001**3 / 12 / (0.065 / 0.42 * 0.42**4))
    assert hand == pytest.approx(27.75, abs=0.01)
    assert w == pytest.approx(hand, rel=1e-4)


# --- beam on a free hub ----------------------------------------------------
@pytest.mark.parametrize("J_ratio", [0.0, 0.05, 0.5, 5.0, 1e6])
def test_free_hub_matches_characteristic_equation(J_ratio):
    g = GEOMETRIES[0]
    EI = g["E"] * g["width"] * g["thickness"] ** 3 / 12
    rhoA = g["m"] / g["L"]
    J = J_ratio * g["m"] * g["L"] ** 2 / 3
    lin = load_model("beam", {"N": 40, "hub": "free", "J_hub": J}).linearize()
    w = flexible_omegas(lin)
    ref = _roots(lambda x: eb_hub_det(x, EI=EI, rhoA=rhoA, L=g["L"], J=J), 1.2 * w[-1], 3)
    np.testing.assert_allclose(w, ref, rtol=5e-4)
    # the rigid-body mode stays at zero (a Jordan pair: both eigenvalues ~ 0)
    ev = np.linalg.eigvals(lin.A)
    assert np.sum(np.abs(ev) < 1e-6 * np.abs(ev).max()) == 2


def test_free_hub_limits():
    g = GEOMETRIES[0]
    EI = g["E"] * g["width"] * g["thickness"] ** 3 / 12
    scale = np.sqrt(EI / (g["m"] / g["L"] * g["L"] ** 4))
    w_inf = flexible_omegas(load_model("beam", {"N": 40, "hub": "free", "J_hub": 1e3}).linearize())
    np.testing.assert_allclose(w_inf, BETA_CF**2 * scale, rtol=5e-4)
    w_0 = flexible_omegas(load_model("beam", {"N": 40, "hub": "free", "J_hub": 0.0}).linearize())
    np.testing.assert_allclose(w_0, BETA_PF**2 * scale, rtol=5e-4)


# --- thick beams: Rayleigh and Timoshenko --------------------------------------
THICK = {"L": 1.0, "width": 0.05, "thickness": 0.1, "E": 210e9, "rho": 7850.0}


def _thick_refs():
    b, h, L = THICK["width"], THICK["thickness"], THICK["L"]
    A, I = b * h, b * h**3 / 12  # noqa: E741
    EI, rhoA, rhoI = THICK["E"] * I, THICK["rho"] * A, THICK["rho"] * I
    G = THICK["E"] / (2 * 1.3)
    kGA = 5 / 6 * G * A
    eb = BETA_CF**2 * np.sqrt(EI / (rhoA * L**4))
    ray = _roots(lambda x: rayleigh_cf_det(x, EI=EI, rhoA=rhoA, rhoI=rhoI, L=L), 1.1 * eb[2], 3)
    tim = _roots(
        lambda x: timoshenko_cf_det(x, EI=EI, rhoA=rhoA, rhoI=rhoI, kGA=kGA, L=L), 1.1 * eb[2], 3
    )
    return eb, ray, tim, G


def test_thick_beam_rayleigh_and_timoshenko():
    eb, ray, tim, G = _thick_refs()
    # the theories lower the frequencies, increasingly with mode number
    assert np.all(ray < eb) and np.all(tim < ray)
    assert 0.97 < tim[0] / eb[0] < 0.995 and tim[2] / eb[2] < 0.9
    common = {**THICK, "N": 40, "hub": "clamped", "G": G, "shear_factor": 5 / 6}
    w_r = flexible_omegas(load_model("beam", {**common, "theory": "rayleigh"}).linearize())
    w_t = flexible_omegas(load_model("beam", {**common, "theory": "timoshenko"}).linearize())
    w_e = flexible_omegas(load_model("beam", common).linearize())
    np.testing.assert_allclose(w_e, eb, rtol=5e-4)
    np.testing.assert_allclose(w_r, ray, rtol=5e-4)
    np.testing.assert_allclose(w_t, tim, rtol=5e-4)
