"""``lumped`` against Appendix I (the printed formulas, typed once in conftest.py: ``refs``)."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from flexlink.errors import ParameterError
from flexlink.models.lumped import lumped_equations
from flexlink.models.registry import load_model


def test_reproduces_appendix_I(refs):
    lin = load_model("lumped").linearize()
    A, B = refs.lumped_AB()
    np.testing.assert_allclose(lin.A, A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lin.B, B, rtol=1e-12)
    np.testing.assert_array_equal(lin.C, [[1, 0, 0, 0], [0, 1, 0, 0]])
    np.testing.assert_array_equal(lin.D, np.zeros((2, 1)))
    ev = np.sort_complex(np.linalg.eigvals(lin.A))
    np.testing.assert_allclose(ev, np.sort_complex(np.linalg.eigvals(A)), rtol=1e-10, atol=1e-9)
    assert lin.states == ["theta", "alpha", "theta_dot", "alpha_dot"]
    assert lin.inputs == ["V"] and lin.outputs == ["theta", "alpha"]
    assert lin.roles["hub_angle"] == "theta" and lin.roles["tip_deflection_output"] == "alpha"


def test_friction_sign_is_physical():
    # Eq. 3.25 prints +Req/Jeq; the derivation gives -Req/Jeq (Appendix I)
    eq = lumped_equations()
    s = eq["symbols"]
    a33 = eq["A"][2, 2]
    assert sp.simplify(sp.diff(a33, s["Req"]) + 1 / s["Jeq"]) == 0
    a43 = eq["A"][3, 2]
    assert sp.simplify(sp.diff(a43, s["Req"]) - 1 / s["Jeq"]) == 0


def test_symbolic_matches_hand_derivation():
    eq = lumped_equations()
    s = eq["symbols"]
    A = eq["A"]
    assert sp.simplify(A[2, 1] - s["Ks"] / s["Jeq"]) == 0
    assert sp.simplify(A[3, 1] + s["Ks"] * (s["Jeq"] + s["Js"]) / (s["Jeq"] * s["Js"])) == 0


def test_payload_adds_inertia_not_stiffness(refs):
    mp, L = 0.02, 0.42
    Ks, Js = refs.TABLE31["Ks"], refs.TABLE31["Js"]
    lin = load_model("lumped", {"payload_mass": mp}).linearize()
    A, B = refs.lumped_AB(Js=Js + mp * L**2)
    np.testing.assert_allclose(lin.A, A, rtol=1e-12, atol=1e-12)
    # held-hub frequency sqrt(Ks / Js_eff) drops
    m = load_model("lumped", {"payload_mass": mp})
    f = {d.code: d for d in m.flags()}
    assert f["link-frequency-mismatch"].data["omega_model"] == pytest.approx(
        np.sqrt(Ks / (Js + mp * L**2))
    )


def test_flags_hand_values():
    f = {d.code: d for d in load_model("lumped").flags()}
    hub = f["hub-inertia-inconsistent"].data
    assert hub["J_implied"] == pytest.approx(0.9 * 70**2 * 4.6e-7 + 5.0e-5, rel=1e-12)
    assert hub["J_implied"] == pytest.approx(2.08e-3, rel=0.01)
    link = f["link-frequency-mismatch"].data
    assert link["omega_link"] == pytest.approx(27.75, abs=0.01)
    assert link["omega_model"] == pytest.approx(np.sqrt(1.3 / 0.0038274), rel=1e-12)
    # consistent hub inertia: no hub flag
    codes = [d.code for d in load_model("lumped", {"Jeq": 2.08e-3}).flags()]
    assert "hub-inertia-inconsistent" not in codes


def test_bad_parameters():
    with pytest.raises(ParameterError):
        load_model("lumped", {"Ks": "-1"})
    with pytest.raises(ParameterError):
        load_model("lumped", {"nope": "1"})
    with pytest.raises(ParameterError):
        load_model("lumped", {"eta_g": "nan"})
