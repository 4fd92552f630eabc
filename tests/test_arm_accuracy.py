"""Natural frequencies of the ``arm`` model against an independent exact reference.

The reference is the exact Euler-Bernoulli frequency equation of the straight chain,
written here with a transfer-matrix method (never the FE code): along each link the state
``s = [w, w', M, V]`` (``M = EI w''``, ``V = M'``) obeys ``s' = G(omega) s`` with
``G = [[0, 1, 0, 0], [0, 0, 1/EI, 0], [0, 0, 0, 1], [rhoA omega^2, 0, 0, 0]]``, so
``s(L) = expm(G L) s(0)`` (in closed form below). Point masses and inertias enter through Hamilton's principle:
a point mass ``m`` at a section gives ``V+ - V- = omega^2 m w``, a rigid inertia ``J``
turning with the slope gives ``M+ - M- = -omega^2 J w'``. A locked joint is a rigid
section carrying ``m_hub``, ``J_rotor + J_stator``; a free joint is a pin: ``w``
continuous, the slope jumps, ``M- = omega^2 J_stator w'-`` and ``M+ = -omega^2 J_rotor w'+``;
at the base ``w = 0`` (and ``w' = 0`` when locked); at the tip ``M = omega^2 J_p w'``,
``V = -omega^2 m_p w``. Linearised about the straight pose, the floating-frame arm moves
transversely only, so its frequencies are exactly these.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from flexlink.models.registry import load_model


def _field(omega: np.ndarray, EI: float, rhoA: float, L: float) -> np.ndarray:  # noqa: N803
    """``expm(G L)`` in closed form for an array of ``omega``: shape ``(n, 4, 4)``.

    With ``beta^4 = rhoA omega^2 / EI`` and ``x = beta L``, the state ``y`` of ``w`` and
    its first three derivatives is carried by ``c0 = (cosh x + cos x)/2``,
    ``c1 = (sinh x + sin x)/(2 beta)``, ``c2 = (cosh x - cos x)/(2 beta^2)``,
    ``c3 = (sinh x - sin x)/(2 beta^3)``; then ``M = EI w''`` and ``V = EI w'''``.
    """
    b = (rhoA * omega**2 / EI) ** 0.25
    x = b * L
    ch, sh, co, si = np.cosh(x), np.sinh(x), np.cos(x), np.sin(x)
    c0 = 0.5 * (ch + co)
    c1 = 0.5 * (sh + si) / b
    c2 = 0.5 * (ch - co) / b**2
    c3 = 0.5 * (sh - si) / b**3
    b4 = b**4
    rows = [
        [c0, c1, c2, c3],
        [b4 * c3, c0, c1, c2],
        [b4 * c2, b4 * c3, c0, c1],
        [b4 * c1, b4 * c2, b4 * c3, c0],
    ]
    T = np.empty(omega.shape + (4, 4))
    for i in range(4):
        for j in range(4):
            T[..., i, j] = rows[i][j]
    scale = np.array([1.0, 1.0, EI, EI])  # y -> [w, w', M, V]
    return T * scale[:, None] / scale[None, :]


def chain_det(omega, links: list[dict], joints: list[dict], payload: tuple) -> np.ndarray:
    """Frequency determinant of the straight chain (see module docstring), batched."""
    omega = np.atleast_1d(np.asarray(omega, float))
    w2 = (omega**2)[:, None]
    nw = omega.size
    j1 = joints[0]
    S = np.zeros((nw, 4, 2))
    if j1["joint"] == "locked":
        S[:, 2, 0] = 1.0
    else:
        S[:, 1, 0] = 1.0
        S[:, 2, 0] = -w2[:, 0] * j1["J_rotor"]
    S[:, 3, 1] = 1.0
    conds: list[np.ndarray] = []
    for k, lk in enumerate(links):
        S = _field(omega, lk["EI"], lk["rhoA"], lk["L"]) @ S
        if k == len(links) - 1:
            break
        jn = joints[k + 1]
        m, Js, Jr = jn["m_hub"], jn["J_stator"], jn["J_rotor"]
        if jn["joint"] == "locked":
            S = S.copy()
            S[:, 3] = S[:, 3] + w2 * m * S[:, 0]
            S[:, 2] = S[:, 2] - w2 * (Jr + Js) * S[:, 1]
        else:
            pad = np.zeros((nw, 1))
            conds = [np.concatenate([c, pad], axis=1) for c in conds]
            conds.append(np.concatenate([S[:, 2] - w2 * Js * S[:, 1], pad], axis=1))
            Sn = np.zeros((nw, 4, S.shape[2] + 1))
            Sn[:, 0, :-1] = S[:, 0]
            Sn[:, 3, :-1] = S[:, 3] + w2 * m * S[:, 0]
            Sn[:, 1, -1] = 1.0
            Sn[:, 2, -1] = -w2[:, 0] * Jr
            S = Sn
    mp, Jp = payload
    conds.append(S[:, 2] - w2 * Jp * S[:, 1])
    conds.append(S[:, 3] + w2 * mp * S[:, 0])
    C = np.stack(conds, axis=1)
    C = C / np.linalg.norm(C, axis=1, keepdims=True)  # positive column scaling keeps roots
    return np.linalg.det(C)


def reference_frequencies(links, joints, payload, n: int, w_max: float) -> np.ndarray:
    ws = np.linspace(0.05, w_max, 6000)
    vals = chain_det(ws, links, joints, payload)

    def f(w: float) -> float:
        return float(chain_det(w, links, joints, payload)[0])

    roots = [
        brentq(f, ws[i], ws[i + 1], xtol=1e-13)
        for i in np.nonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0][:n]
    ]
    assert len(roots) == n, f"only {len(roots)} roots below {w_max}"
    return np.array(roots)


def flexible_frequencies(lin, n: int) -> np.ndarray:
    ev = np.linalg.eigvals(np.asarray(lin.A))
    scale = np.max(np.abs(ev))
    ev = ev[ev.imag > 1e-7 * scale]
    return np.sort(np.abs(ev))[:n]


# De Luca & Siciliano's links and hubs; three links repeat the second joint and link
DELUCA_LINK = {"L": 0.5, "EI": 1.0, "rhoA": 0.2}


def _chain(n_links: int, kinds: list[str]) -> tuple[list, list, tuple, dict]:
    links = [dict(DELUCA_LINK) for _ in range(n_links)]
    joints = []
    for k in range(n_links):
        joints.append(
            {
                "joint": kinds[k],
                "J_rotor": 0.1,
                "m_hub": 0.0 if k == 0 else 1.0,
                "J_stator": 0.0,
            }
        )
    payload = (0.1, 5e-4)
    sets = {"params": "deluca", "n_links": n_links}
    for k, kind in enumerate(kinds, 1):
        sets[f"joint_{k}"] = kind
    return links, joints, payload, sets


CASES = [
    (2, ["locked", "locked"]),
    (2, ["free", "free"]),
    (2, ["free", "locked"]),
    (2, ["locked", "free"]),
    (3, ["locked", "locked", "locked"]),
    (3, ["free", "free", "free"]),
    (3, ["free", "locked", "free"]),
    (3, ["locked", "free", "locked"]),
]


@pytest.mark.parametrize("n_links,kinds", CASES)
def test_first_four_frequencies_match_the_exact_chain(n_links, kinds):
    links, joints, payload, sets = _chain(n_links, kinds)
    fe = flexible_frequencies(load_model("arm", sets).linearize(), 4)
    ref = reference_frequencies(links, joints, payload, 4, 1.3 * fe[-1])
    np.testing.assert_allclose(fe, ref, rtol=1e-4)


def test_stator_and_hub_mass_enter_the_reference_and_the_model():
    # a heavier elbow servo with a stator inertia: the same agreement, and a real change
    links, joints, payload, sets = _chain(2, ["free", "free"])
    joints[1].update(m_hub=2.5, J_stator=0.02, J_rotor=0.03)
    sets.update(m_hub_2=2.5, J_stator_2=0.02, J_rotor_2=0.03)
    fe = flexible_frequencies(load_model("arm", sets).linearize(), 4)
    ref = reference_frequencies(links, joints, payload, 4, 1.3 * fe[-1])
    np.testing.assert_allclose(fe, ref, rtol=1e-4)
    base = flexible_frequencies(load_model("arm", _chain(2, ["free", "free"])[3]).linearize(), 1)
    assert abs(fe[0] - base[0]) > 1e-2 * base[0]


def test_rigid_modes_of_free_joints_have_zero_frequency():
    from flexlink.cli.modes import mode_list

    lin = load_model("arm", {"joint": "free"}).linearize()
    modes = mode_list(np.linalg.eigvals(np.asarray(lin.A)))
    zeros = [m for m in modes if m["omega_n"] == 0.0]
    assert len(zeros) == 4  # two free joints, a double zero each
    lin = load_model("arm", {"joint": "locked"}).linearize()
    assert not [m for m in mode_list(np.linalg.eigvals(np.asarray(lin.A))) if m["omega_n"] == 0]
