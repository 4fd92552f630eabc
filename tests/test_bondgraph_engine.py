"""Engine tests: classic systems against hand derivations, merging, derivative
causality, conflicts, symbolic vs numeric, order independence."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

from flexlink.bondgraph import BondGraph, Capsule, Input
from flexlink.core.linear import as_dense
from flexlink.errors import CausalityError, ConnectionError_, ModelError, ParameterError


def _graph(elements, bonds, name="g"):
    g = BondGraph(name)
    for kind, nm, kw in elements:
        g.add(kind, nm, **kw)
    for a, b in bonds:
        g.bond(a, b)
    return g


def _tf(lin, s, out=0, inp=0):
    A, B, C, D = (as_dense(lin.A), as_dense(lin.B), as_dense(lin.C), as_dense(lin.D))
    n = A.shape[0]
    return (C @ np.linalg.solve(s * np.eye(n) - A, B) + D)[out, inp]


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b)) / np.maximum(np.abs(np.asarray(b)), 1e-300))


# -- series RLC --------------------------------------------------------------


def rlc(R=10.0, L=0.5, C=0.02):
    return _graph(
        [
            ("Se", "V", {"effort": Input("V")}),
            ("1", "j", {}),
            ("R", "R", {"R": R}),
            ("I", "L", {"I": L}),
            ("C", "C", {"C": C}),
        ],
        [("V", "j"), ("j", "R"), ("j", "L"), ("j", "C")],
    )


def test_series_rlc_against_hand_derivation():
    R, L, C = 10.0, 0.5, 0.02
    g = rlc(R, L, C)
    g.output("q", "C", "q")
    lin = g.linearize()
    assert lin.states == ["C.q", "L.p"]
    # L q'' + R q' + q/C = V  -> s^2 + (R/L) s + 1/(LC)
    expected = np.roots([1.0, R / L, 1.0 / (L * C)])
    got = np.sort_complex(lin.eigenvalues())
    assert _rel(np.sort_complex(expected), got) < 1e-9
    for s in (0.3j, 2.0 + 1j, 15j):
        h = 1.0 / (L * s**2 + R * s + 1.0 / C)
        assert abs(_tf(lin, s, lin.output_index("q")) - h) / abs(h) < 1e-9


# -- DC motor + gearbox + load: two inertias through a TF (derivative causality) --


def test_dc_motor_gearbox_inertia_merges_inertias():
    Rm, La, k, Jm, bm, Kg, JL, bL = 2.6, 0.18e-3, 0.0077, 3.9e-7, 1e-6, 70.0, 2e-3, 4e-3
    g = _graph(
        [
            ("Se", "V", {"effort": Input("V")}),
            ("1", "elec", {}),
            ("R", "Rm", {"R": Rm}),
            ("I", "La", {"I": La}),
            ("GY", "k", {"r": k}),
            ("1", "shaft", {}),
            ("I", "Jm", {"I": Jm}),
            ("R", "bm", {"R": bm}),
            ("TF", "gear", {"n": 1.0 / Kg}),
            ("1", "load", {}),
            ("I", "JL", {"I": JL}),
            ("R", "bL", {"R": bL}),
            ("Df", "w", {}),
        ],
        [
            ("V", "elec"),
            ("elec", "Rm"),
            ("elec", "La"),
            ("elec", "k:1"),
            ("k:2", "shaft"),
            ("shaft", "Jm"),
            ("shaft", "bm"),
            ("shaft", "gear:1"),
            ("gear:2", "load"),
            ("load", "JL"),
            ("load", "bL"),
            ("load", "w"),
        ],
    )
    lin = g.linearize()
    assert lin.n_states == 2  # one inertia eliminated into the other
    assert len(lin.meta["derivative_causality"]) == 1
    # hand-merged: La di/dt = V - Rm i - k Kg wL ; Jeff dwL/dt = Kg k i - beff wL
    Jeff = JL + Kg**2 * Jm
    beff = bL + Kg**2 * bm
    Ah = np.array([[-Rm / La, -k * Kg / La], [Kg * k / Jeff, -beff / Jeff]])
    Bh = np.array([[1.0 / La], [0.0]])
    ev_h = np.sort_complex(np.linalg.eigvals(Ah))
    assert _rel(ev_h, np.sort_complex(lin.eigenvalues())) < 1e-9
    for s in (1j, 10.0 + 3j, 300j):
        h = (np.array([[0.0, 1.0]]) @ np.linalg.solve(s * np.eye(2) - Ah, Bh))[0, 0]
        assert abs(_tf(lin, s, lin.output_index("w")) - h) / abs(h) < 1e-9


def test_two_inertias_on_one_junction_equal_hand_merged_model():
    I1, I2, b = 2.0, 3.0, 0.5
    g = _graph(
        [
            ("Se", "F", {"effort": Input("F")}),
            ("1", "j", {}),
            ("I", "m1", {"I": I1}),
            ("I", "m2", {"I": I2}),
            ("R", "b", {"R": b}),
            ("Df", "v", {}),
        ],
        [("F", "j"), ("j", "m1"), ("j", "m2"), ("j", "b"), ("j", "v")],
    )
    lin = g.linearize()
    assert lin.n_states == 1
    assert lin.meta["derivative_causality"] == ["m2.p"]
    # state = generalised momentum (I1 + I2) v:  dp/dt = F - b p/(I1+I2); v = p/(I1+I2)
    assert as_dense(lin.A)[0, 0] == pytest.approx(-b / (I1 + I2), rel=1e-12)
    assert as_dense(lin.B)[0, 0] == pytest.approx(1.0, rel=1e-12)
    assert as_dense(lin.C)[0, 0] == pytest.approx(1.0 / (I1 + I2), rel=1e-12)
    sym = g.symbolic().numeric()
    assert np.allclose(sym.A, as_dense(lin.A), rtol=1e-12)


# -- two masses and a spring through a TF lever ---------------------------------


def test_two_masses_spring_lever():
    m1, m2, kk, a = 1.5, 0.7, 200.0, 2.5
    g = _graph(
        [
            ("Se", "F", {"effort": Input("F")}),
            ("1", "v1", {}),
            ("I", "m1", {"I": m1}),
            ("TF", "lever", {"n": 1.0 / a}),  # e1 = e2 / a, f2 = f1 / a ... lever point speed
            ("0", "spring", {}),
            ("C", "k", {"K": kk}),
            ("1", "v2", {}),
            ("I", "m2", {"I": m2}),
            ("Df", "x2dot", {}),
        ],
        [
            ("F", "v1"),
            ("v1", "m1"),
            ("v1", "lever:1"),
            ("lever:2", "spring"),
            ("spring", "k"),
            ("spring", "v2"),
            ("v2", "m2"),
            ("v2", "x2dot"),
        ],
    )
    lin = g.linearize()
    r = 1.0 / a  # lever point velocity = r v1
    # m1 x1'' = F - r k (r x1 - x2) ;  m2 x2'' = k (r x1 - x2)
    M = np.diag([m1, m2])
    K = kk * np.array([[r * r, -r], [-r, 1.0]])
    ev = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(M, K)).real.clip(0)))
    got = np.sort(np.abs(lin.eigenvalues()))
    # states p1, spring deflection, p2: eigenvalues 0 (rigid body) and +-i w
    assert lin.n_states == 3
    assert got[0] == pytest.approx(0.0, abs=1e-9)
    assert got[1:] == pytest.approx([ev[1], ev[1]], rel=1e-9)
    for s in (0.5j, 3.0 + 4j, 40j):
        X = np.linalg.solve(M * s**2 + K, np.array([1.0, 0.0]))
        h = s * X[1]
        assert abs(_tf(lin, s, lin.output_index("x2dot")) - h) / abs(h) < 1e-9


# -- quarter car ---------------------------------------------------------------


def quarter_car(ms=250.0, mu=35.0, ks=16000.0, bs=1000.0, kt=160000.0):
    return _graph(
        [
            ("Sf", "road", {"flow": Input("zr_dot")}),
            ("0", "tire", {}),
            ("C", "kt", {"K": kt}),
            ("1", "wheel", {}),
            ("I", "mu", {"I": mu}),
            ("0", "susp", {}),
            ("1", "rel", {}),
            ("C", "ks", {"K": ks}),
            ("R", "bs", {"R": bs}),
            ("1", "body", {}),
            ("I", "ms", {"I": ms}),
            ("Df", "body_v", {}),
        ],
        [
            ("road", "tire"),
            ("tire", "kt"),
            ("tire", "wheel"),
            ("wheel", "mu"),
            ("wheel", "susp"),
            ("susp", "rel"),
            ("rel", "ks"),
            ("rel", "bs"),
            ("susp", "body"),
            ("body", "ms"),
            ("body", "body_v"),
        ],
    )


def test_quarter_car_against_hand_derivation():
    ms, mu, ks, bs, kt = 250.0, 35.0, 16000.0, 1000.0, 160000.0
    lin = quarter_car(ms, mu, ks, bs, kt).linearize()
    assert lin.n_states == 4
    M = np.diag([ms, mu])
    Cd = np.array([[bs, -bs], [-bs, bs]])
    K = np.array([[ks, -ks], [-ks, ks + kt]])
    # first-order form in (x, v): eigenvalues of [[0, I], [-M^-1 K, -M^-1 C]]
    Af = np.block(
        [[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(M, K), -np.linalg.solve(M, Cd)]]
    )
    assert _rel(np.sort_complex(np.linalg.eigvals(Af)), np.sort_complex(lin.eigenvalues())) < 1e-9
    for s in (2j, 1.0 + 8j, 60j):
        X = np.linalg.solve(M * s**2 + Cd * s + K, np.array([0.0, kt]))  # per unit zr
        h = X[0]  # body velocity / road velocity = Xs / Zr
        assert abs(_tf(lin, s, lin.output_index("body_v")) - h) / abs(h) < 1e-9


# -- energy conservation -----------------------------------------------------------


def test_lossless_model_conserves_energy():
    # LC ladder, no resistance: energy sum p^2/2I + q^2/2C
    g = _graph(
        [
            ("Sf", "src", {"flow": Input("i")}),
            ("0", "n1", {}),
            ("C", "C1", {"C": 1e-3}),
            ("1", "m1", {}),
            ("I", "L1", {"I": 0.2}),
            ("0", "n2", {}),
            ("C", "C2", {"C": 2e-3}),
            ("1", "m2", {}),
            ("I", "L2", {"I": 0.5}),
        ],
        [
            ("src", "n1"),
            ("n1", "C1"),
            ("n1", "m1"),
            ("m1", "L1"),
            ("m1", "n2"),
            ("n2", "C2"),
            ("n2", "m2"),
            ("m2", "L2"),
        ],
    )
    lin = g.linearize()
    A = as_dense(lin.A)
    weights = {"C1.q": 1 / 1e-3, "C2.q": 1 / 2e-3, "L1.p": 1 / 0.2, "L2.p": 1 / 0.5}
    Q = np.diag([weights[s] for s in lin.states])
    x = np.array([1e-3, 0.02, -2e-3, 0.05])
    H0 = 0.5 * x @ Q @ x
    dt = 1e-3
    Phi = sla.expm(A * dt)
    worst = 0.0
    for _ in range(10_000):  # 10 s
        x = Phi @ x
        worst = max(worst, abs(0.5 * x @ Q @ x - H0) / H0)
    assert worst < 1e-6


# -- merging of C ports on a 1-junction ---------------------------------------------


def test_capsule_chain_merges_states_and_has_no_spurious_zero_modes():
    cell = Capsule("cell", ports=("a", "b"), params={"k": 100.0, "J": 0.01})
    cell.add("1", "ja")
    cell.add("1", "jb")
    cell.add("CF", "C", K=[["k", "-k"], ["-k", "k"]])
    cell.add("I", "J", I="J")
    cell.bond("ja", "C:1")
    cell.bond("jb", "C:2")
    cell.bond("jb", "J")
    cell.expose("a", "ja")
    cell.expose("b", "jb")
    g = BondGraph("chain")
    g.add("Sf", "clamp", flow=0.0)
    g.add("1", "base")
    g.bond("clamp", "base")
    names = g.chain(cell, "seg", 5, k=100.0, J=0.01)
    g.bond("base", f"{names[0]}:a")
    g.add("1", "end")
    g.bond(f"{names[-1]}:b", "end")
    lin = g.linearize()
    # 5 inertias + 5 moving node rotations (merged C ports); the clamped base node's
    # rotation is a constant and is not a state
    assert lin.n_states == 10
    assert lin.meta["constant_states"] == ["seg.1.C.q[1]"]
    assert any("seg.2.C.q[1]" in v for v in lin.meta["merged_states"].values())
    # fixed-free spring-mass chain: compare with hand-built stiffness/mass matrices
    n = 5
    K = np.zeros((n, n))
    for i in range(n):
        K[i, i] += 100.0
        if i + 1 < n:
            K[i, i] += 100.0
            K[i, i + 1] = K[i + 1, i] = -100.0
    w_hand = np.sort(np.sqrt(np.linalg.eigvalsh(K / 0.01)))
    ev = lin.eigenvalues()
    nonzero = np.sort(np.abs(ev[np.abs(ev) > 1e-6]))
    # no zero eigenvalue: no redundant or constant states
    assert np.sum(np.abs(ev) <= 1e-6) == 0
    assert np.allclose(nonzero[::2], w_hand, rtol=1e-9)


# -- conflicts and bad input ----------------------------------------------------------


def test_two_flow_sources_on_one_junction_is_a_conflict():
    g = _graph(
        [
            ("Sf", "s1", {"flow": 1.0}),
            ("Sf", "s2", {"flow": 2.0}),
            ("1", "j", {}),
            ("R", "r", {"R": 1.0}),
        ],
        [("s1", "j"), ("s2", "j"), ("j", "r")],
    )
    with pytest.raises(CausalityError, match="s1.*s2|s2.*s1"):
        g.linearize()


def test_two_effort_sources_on_zero_junction_is_a_conflict():
    g = _graph(
        [
            ("Se", "e1", {"effort": 1.0}),
            ("Se", "e2", {"effort": 2.0}),
            ("0", "j", {}),
            ("R", "r", {"R": 1.0}),
        ],
        [("e1", "j"), ("e2", "j"), ("j", "r")],
    )
    with pytest.raises(CausalityError, match="e1.*e2|e2.*e1"):
        g.linearize()


def test_bad_graphs_raise_model_errors_naming_the_element():
    g = BondGraph("x")
    with pytest.raises(ModelError, match="unknown element kind 'Q'"):
        g.add("Q", "q1")
    g.add("R", "r", R=1.0)
    with pytest.raises(ModelError, match="duplicate element name 'r'"):
        g.add("C", "r", C=1.0)
    with pytest.raises(ConnectionError_, match="unknown element 'nope'"):
        g.bond("r", "nope")
    with pytest.raises(ParameterError, match="has no parameter 'X'"):
        g.add("C", "c", X=1.0)
    g2 = _graph(
        [("Se", "V", {"effort": 1.0}), ("1", "j", {}), ("C", "c", {"C": 1.0})], [("V", "j")]
    )
    with pytest.raises(ConnectionError_, match="dangling port.*c"):
        g2.linearize()
    g3 = _graph([("Se", "V", {"effort": 1.0}), ("C", "c", {"C": 1.0})], [("V", "c"), ("V", "c")])
    with pytest.raises(ConnectionError_, match="bonded twice"):
        g3.linearize()
    g4 = _graph(
        [("Se", "V", {"effort": 1.0}), ("1", "j", {}), ("C", "c", {"C": 1.0}), ("De", "d", {})],
        [("V", "j"), ("j", "c"), ("j", "d")],
    )
    with pytest.raises(ConnectionError_, match="detector 'd'.*0-junction"):
        g4.linearize()
    g5 = _graph([("Se", "V", {"effort": 1.0}), ("C", "c", {"C": float("nan")})], [("V", "c")])
    with pytest.raises(ParameterError, match="not finite"):
        g5.linearize()


def test_rejected_add_leaves_graph_unchanged():
    g = rlc()
    before = (dict(g._elements), list(g._bonds))
    with pytest.raises(ModelError):
        g.add("CF", "bad", K=[[1.0, 2.0]])
    with pytest.raises(ModelError):
        g.bond("j", "missing")
    assert (dict(g._elements), list(g._bonds)) == before


def test_nonphysical_parameters_are_diagnosed():
    g = rlc(R=-1.0)
    codes = [(d.code, d.data.get("element")) for d in g.element_diagnostics()]
    assert ("non-physical-parameter", "R") in codes


def test_algebraic_loop_through_resistors_is_solved():
    # V -> R1 (series) -> R2 (shunt) -> R3 (series) -> C (shunt): Thevenin by hand
    R1, R2, R3, C = 2.0, 3.0, 5.0, 0.1
    g = _graph(
        [
            ("Se", "V", {"effort": Input("V")}),
            ("1", "a", {}),
            ("R", "R1", {"R": R1}),
            ("0", "b", {}),
            ("R", "R2", {"R": R2}),
            ("1", "c", {}),
            ("R", "R3", {"R": R3}),
            ("0", "d", {}),
            ("C", "C", {"C": C}),
        ],
        [
            ("V", "a"),
            ("a", "R1"),
            ("a", "b"),
            ("b", "R2"),
            ("b", "c"),
            ("c", "R3"),
            ("c", "d"),
            ("d", "C"),
        ],
    )
    lin = g.linearize()
    assert lin.meta["algebraic_loops"] == [["R1", "R2", "R3"]]  # SCAP leaves a loop: solved
    Rth = R3 + R1 * R2 / (R1 + R2)
    gain = R2 / (R1 + R2)
    assert as_dense(lin.A)[0, 0] == pytest.approx(-1.0 / (Rth * C), rel=1e-12)
    assert as_dense(lin.B)[0, 0] == pytest.approx(gain / Rth, rel=1e-12)


# -- property tests ----------------------------------------------------------------

_stage = st.tuples(
    st.sampled_from(["series", "shunt"]),
    st.sampled_from(["R", "C", "I"]),
    st.floats(min_value=0.1, max_value=10.0),
)


def _ladder(stages, order=None):
    # a source resistance keeps storage out of derivative causality driven by the input
    elements = [("Se", "src", {"effort": Input("u")}), ("1", "j0", {}), ("R", "rs", {"R": 0.5})]
    bonds = [("src", "j0"), ("j0", "rs")]
    prev = "j0"
    for i, (where, kind, val) in enumerate(stages):
        key = {"R": "R", "C": "C", "I": "I"}[kind]
        j = f"j{i + 1}"
        elements.append(("0" if where == "shunt" else "1", j, {}))
        elements.append((kind, f"e{i}", {key: val}))
        bonds.append((prev, j))
        bonds.append((j, f"e{i}"))
        prev = j
    elements.append(("R", "load", {"R": 1.0}))
    bonds.append((prev, "load"))
    elements.append(("Df", "out", {}))
    elements.append(("1", "jo", {}))
    # observe the load flow through a 1-junction in series
    bonds[-1] = (prev, "jo")
    bonds.append(("jo", "load"))
    bonds.append(("jo", "out"))
    if order is not None:
        bonds = [bonds[i] for i in order]
    return _graph(elements, bonds, "ladder")


@settings(max_examples=25, deadline=None)
@given(st.lists(_stage, min_size=1, max_size=5))
def test_symbolic_and_numeric_paths_agree_on_random_ladders(stages):
    g = _ladder(stages)
    num = g.linearize()
    sym = g.symbolic().numeric()
    assert sym.states == num.states
    assert sym.outputs == num.outputs
    for M1, M2 in ((sym.A, num.A), (sym.B, num.B), (sym.C, num.C), (sym.D, num.D)):
        M1 = as_dense(M1)
        M2 = as_dense(M2)
        assert M1.shape == M2.shape
        scale = max(1.0, float(np.max(np.abs(M2)))) if M2.size else 1.0
        assert np.max(np.abs(M1 - M2), initial=0.0) <= 1e-9 * scale


@settings(max_examples=25, deadline=None)
@given(st.lists(_stage, min_size=1, max_size=6), st.randoms(use_true_random=False))
def test_causality_does_not_depend_on_bond_order(stages, rnd):
    g1 = _ladder(stages)
    n = len(g1._bonds)
    order = list(range(n))
    rnd.shuffle(order)
    g2 = _ladder(stages, order)
    t1 = sorted((r["from"], r["to"], r["effort_set_by"]) for r in g1.causality().table())
    t2 = sorted((r["from"], r["to"], r["effort_set_by"]) for r in g2.causality().table())
    assert t1 == t2
    l1, l2 = g1.linearize(), g2.linearize()
    assert l1.states == l2.states
    assert np.allclose(as_dense(l1.A), as_dense(l2.A), rtol=1e-12, atol=1e-12)


def test_two_capacitors_on_one_zero_junction_merge_by_derivative_causality():
    # current source into C1 || C2 || R: one state, time constant R (C1 + C2)
    C1, C2, R = 1e-3, 3e-3, 50.0
    g = _graph(
        [
            ("Sf", "i", {"flow": Input("i")}),
            ("0", "n", {}),
            ("C", "C1", {"C": C1}),
            ("C", "C2", {"C": C2}),
            ("R", "R", {"R": R}),
            ("De", "v", {}),
        ],
        [("i", "n"), ("n", "C1"), ("n", "C2"), ("n", "R"), ("n", "v")],
    )
    lin = g.linearize()
    assert lin.n_states == 1 and lin.meta["derivative_causality"] == ["C2.q"]
    assert as_dense(lin.A)[0, 0] == pytest.approx(-1.0 / (R * (C1 + C2)), rel=1e-12)
    # DC: the voltage settles at R i
    assert lin.dc_gain()[lin.output_index("v"), 0] == pytest.approx(R, rel=1e-12)
    sym = g.symbolic().numeric()
    assert np.allclose(sym.A, as_dense(lin.A), rtol=1e-12)


def test_inertias_on_one_zero_junction_share_one_state():
    # a voltage source across two inductors in parallel (with a series resistance):
    # both integrate the same voltage -> one state; total current = p (1/L1 + 1/L2)
    L1, L2, Rs = 0.2, 0.5, 4.0
    g = _graph(
        [
            ("Se", "V", {"effort": Input("V")}),
            ("1", "s", {}),
            ("R", "Rs", {"R": Rs}),
            ("0", "n", {}),
            ("I", "L1", {"I": L1}),
            ("I", "L2", {"I": L2}),
            ("Df", "i", {}),
        ],
        [("V", "s"), ("s", "Rs"), ("s", "n"), ("n", "L1"), ("n", "L2"), ("s", "i")],
    )
    lin = g.linearize()
    assert lin.n_states == 1
    assert lin.meta["merged_states"] == {"L1.p": ["L2.p"]}
    Lp = L1 * L2 / (L1 + L2)  # parallel inductance: di/dt = (V - Rs i) / Lp
    assert as_dense(lin.A)[0, 0] == pytest.approx(-Rs / Lp, rel=1e-12)


def test_storage_driven_directly_by_a_source_is_reported_by_name():
    # a capacitor across an ideal voltage source: its charge would need dV/dt
    g = _graph(
        [("Se", "V", {"effort": Input("V")}), ("0", "n", {}), ("C", "Cx", {"C": 1.0}),
         ("R", "R", {"R": 1.0})],
        [("V", "n"), ("n", "Cx"), ("n", "R")],
    )  # fmt: skip
    with pytest.raises(CausalityError, match="derivative of an input.*Cx"):
        g.linearize()
