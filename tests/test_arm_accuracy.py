"""Natural frequencies of the ``arm`` model against an independent exact reference.

The reference is the exact Euler-Bernoulli frequency equation of the straight chain,
written with a transfer-matrix method in :mod:`flexlink.models.arm_reference` (numpy and
scipy only, never the FE code; the report's "Two links" section uses the same): along each link the state
``s = [w, w', M, V]`` (``M = EI w''``, ``V = M'``) obeys ``s' = G(omega) s`` with
``G = [[0, 1, 0, 0], [0, 0, 1/EI, 0], [0, 0, 0, 1], [rhoA omega^2, 0, 0, 0]]``, so
``s(L) = expm(G L) s(0)`` (in closed form there). Point masses and inertias enter through Hamilton's principle:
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

from flexlink.models.arm_reference import chain_det, reference_frequencies
from flexlink.models.registry import load_model

__all__ = ["chain_det", "reference_frequencies", "flexible_frequencies"]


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
