"""The bond-graph beam (element capsules through the engine) equals the direct assembly."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.core.linear import as_dense
from flexlink.models.registry import load_model

CASES = [
    {"N": 4},
    {"N": 4, "hub": "free"},
    {"N": 4, "hub": "clamped"},
    {"N": 6, "zeta": 0.03, "params": "consistent"},
    {"N": 5, "La": 1e-3, "payload_mass": 0.05, "payload_inertia": 1e-4, "theory": "timoshenko"},
    {"N": 8, "theory": "rayleigh", "hub": "free", "J_hub": 2e-3},
]


def _tf(lin, s):
    A = as_dense(lin.A)
    return as_dense(lin.C) @ np.linalg.solve(s * np.eye(A.shape[0]) - A, as_dense(lin.B))


@pytest.mark.parametrize("over", CASES)
def test_bondgraph_and_direct_assembly_agree(over):
    bg = load_model("beam", {**over, "assembly": "bondgraph"})
    direct = load_model("beam", {**over, "assembly": "direct"})
    lb, ld = bg.linearize(), direct.linearize()
    assert lb.meta["assembly"] == "bondgraph"
    assert lb.n_states == ld.n_states  # no redundant or constant states
    assert lb.outputs == ld.outputs and lb.inputs == ld.inputs
    for s in (0.5j, 7j, 40.0 + 90j, 900j):
        Hb, Hd = _tf(lb, s), _tf(ld, s)
        assert np.allclose(Hb, Hd, rtol=1e-6, atol=1e-12 * np.abs(Hd).max())
    eb = np.sort(np.abs(lb.eigenvalues()))
    ed = np.sort(np.abs(ld.eigenvalues()))
    assert np.allclose(eb, ed, rtol=1e-6, atol=1e-7 * ed.max())  # double rigid pole: noise


def test_bondgraph_beam_keeps_the_rigid_body_mode_and_flags_the_loss_field():
    m = load_model("beam", {"N": 3, "assembly": "bondgraph"})
    ev = m.linearize().eigenvalues()
    assert np.sum(np.abs(ev) < 1e-6) == 1
    codes = {(d.code, (d.data or {}).get("element")) for d in m.diagnostics()}
    assert ("non-symmetric-field", "motor.loss") in codes
    # inertias at shared nodes were eliminated into the independent ones
    assert "el.2.M.p[w1]" in m.linearize().meta["derivative_causality"]


def test_auto_assembly_switches_to_direct_for_large_n():
    assert load_model("beam", {"N": 10}).assembly() == "bondgraph"
    assert load_model("beam", {"N": 500}).assembly() == "direct"
