"""thesis-rayleigh reproduces Appendix III's printed matrices (4 significant figures)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexlink.cli import main
from flexlink.core.linear import as_dense
from flexlink.models.registry import load_model

# Appendix III (and A.II.II), as printed
A_PRINTED = np.array(
    [
        [-1.37693, 0, -13.4025, -1.30808, -0.65404],
        [0, -14444.4, -3420.59, 0, 0],
        [-0.688463, 1854.72, -180.493, -0.65404, -1.30808],
        [526.316, 0, 0, 0, 0],
        [0, 0, 10245.9, 0, 0],
    ]
)
B_PRINTED = np.array([[0.0], [1.0], [0.0], [0.0], [0.0]])
C_PRINTED = np.array(
    [
        [526.316, 0, 0, 0, 0],
        [0, 0, 10245.9, 0, 0],
        [0, 0, 10245.9, 0, 0],
        [0, 0, 445389, 0, 0],
    ]
)


def _sig4(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    mask = b != 0
    assert np.all(a[~mask] == 0), "entries printed as zero must be zero"
    rel = np.abs(a[mask] - b[mask]) / np.abs(b[mask])
    return float(rel.max())


def test_appendix_iii_matrices_reproduced_to_four_significant_figures():
    lin = load_model("thesis-rayleigh", {"N": 1}).linearize()
    assert lin.states == [
        "beam.1.J2.p",
        "motor.La.p",
        "hub.J.p",
        "beam.1.C.q[2]",
        "beam.1.C.q[1]",
    ]
    assert _sig4(as_dense(lin.A), A_PRINTED) < 5e-5
    assert _sig4(as_dense(lin.B), B_PRINTED) < 5e-5
    assert _sig4(as_dense(lin.C)[:4], C_PRINTED) < 5e-5


def test_cli_linearize_json_matches_appendix(capsys):
    assert main(["linearize", "thesis-rayleigh", "--set", "N=1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"states", "inputs", "outputs", "A", "B", "C", "D"}
    assert _sig4(np.array(out["A"]), A_PRINTED) < 5e-5
    assert _sig4(np.array(out["C"])[:4], C_PRINTED) < 5e-5


def test_spurious_ground_stiffness_gives_finite_dc_gain():
    m = load_model("thesis-rayleigh", {"N": 1})
    lin = m.linearize()
    # hand: static torque balance K [q_hub, q_tip] = [tau, 0] with the printed K
    K = np.array([[1.30808, 0.65404], [0.65404, 1.30808]])
    # static current i = V / Rm (motor at rest), hub torque = 43.47 * k * i
    tau_per_volt = 43.47 * 0.00768 / 2.6
    q = np.linalg.solve(K, [tau_per_volt, 0.0])
    G = -as_dense(lin.C) @ np.linalg.solve(as_dense(lin.A), as_dense(lin.B))
    assert G[lin.output_index("theta"), 0] == pytest.approx(q[0], rel=1e-4)
    assert q[0] == pytest.approx(0.131, abs=5e-4)  # the figure
    codes = {d.code for d in m.diagnostics()}
    assert {"spurious-ground-stiffness", "efficiency-in-ratio"} <= codes


@pytest.mark.parametrize("N", [2, 7, 20])
def test_n_elements_state_count_and_symbolic_agreement(N):
    m = load_model("thesis-rayleigh", {"N": N})
    lin = m.linearize()
    # N tip-side inertias + flux + hub momentum + (N + 1) merged node rotations
    assert lin.n_states == 2 * N + 3
    ev = lin.eigenvalues()
    assert np.min(np.abs(ev)) > 1.0  # no spurious zero eigenvalues from redundant states
    if N == 2:
        sym = m.graph.symbolic().numeric()
        num = m.graph.linearize()
        assert sym.states == num.states
        assert np.allclose(sym.A, as_dense(num.A), rtol=1e-9, atol=1e-9)
