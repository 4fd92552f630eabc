"""Nonlinear path: agrees with the linear path on linear models, and with hand ODEs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexlink.bondgraph import BondGraph, Input
from flexlink.bondgraph.nonlinear import NonlinearSystem
from flexlink.core.linear import as_dense
from flexlink.errors import CausalityError
from flexlink.models.thesis_rayleigh import PARAMETERS, build_graph


@pytest.mark.parametrize("N", [1, 3])
def test_nonlinear_rhs_equals_linear_model_on_linear_graph(N):
    g = build_graph(PARAMETERS.resolve({"N": N}))
    lin = g.linearize()
    nl = NonlinearSystem(g)
    assert nl.states == lin.states
    rng = np.random.default_rng(0)
    A, B, C = as_dense(lin.A), as_dense(lin.B), as_dense(lin.C)
    for _ in range(5):
        x = rng.normal(size=lin.n_states)
        u = rng.normal(size=1)
        assert np.allclose(nl.rhs(0.0, x, u), A @ x + B @ u, rtol=1e-12, atol=1e-9)
        assert np.allclose(nl.output(0.0, x, u), C @ x, rtol=1e-12, atol=1e-9)


def duffing(m=2.0, k=4.0, k3=1.0, c=0.0):
    g = BondGraph("duffing")
    g.add("Se", "F", effort=Input("F"))
    g.add("1", "v")
    g.add("I", "m", I=m)
    g.add("C", "k", law=lambda q: k * q + k3 * q**3)
    if c:
        g.add("R", "c", R=c)
        g.bond("v", "c")
    g.add("Df", "vel")
    for a, b in [("F", "v"), ("v", "m"), ("v", "k"), ("v", "vel")]:
        g.bond(a, b)
    return g


def test_duffing_against_hand_ode():
    m, k, k3, c = 2.0, 4.0, 1.0, 0.3
    nl = NonlinearSystem(duffing(m, k, k3, c))
    force = lambda t: np.sin(1.3 * t)  # noqa: E731
    res = nl.simulate(5.0, x0=[0.5, 0.0], u={"F": force}, dt=0.01)

    def hand(t, y):  # y = [x, v]:  m v' = F - c v - k x - k3 x^3
        x, v = y
        return [v, (force(t) - c * v - k * x - k3 * x**3) / m]

    ref = solve_ivp(hand, (0, 5.0), [0.5, 0.0], t_eval=res["t"], rtol=1e-10, atol=1e-12)
    assert np.allclose(res["x"][:, 0], ref.y[0], atol=1e-6)  # k.q = x
    assert np.allclose(res["y"][:, 0], ref.y[1], atol=1e-6)  # detector = v


def test_nonlinear_lossless_model_conserves_energy():
    m, k, k3 = 2.0, 4.0, 1.0
    nl = NonlinearSystem(duffing(m, k, k3))
    res = nl.simulate(10.0, x0=[0.8, 0.0], dt=0.01, rtol=1e-11, atol=1e-13, method="DOP853")
    q, p = res["x"][:, 0], res["x"][:, 1]
    H = p**2 / (2 * m) + 0.5 * k * q**2 + 0.25 * k3 * q**4
    assert np.max(np.abs(H - H[0])) / H[0] < 1e-6


def test_derivative_causality_is_eliminated():
    # two masses rigidly joined (b in derivative causality) pushed by F = 1:
    # acceleration F / (m_a + m_b); the state is a's own momentum, p_a' = m_a F / (m_a + m_b)
    g = BondGraph("two")
    g.add("Se", "F", effort=1.0)
    g.add("1", "v")
    g.add("I", "a", I=1.0)
    g.add("I", "b", I=2.0)
    for x, y in [("F", "v"), ("v", "a"), ("v", "b")]:
        g.bond(x, y)
    g.output("Fb", "b", "e")
    nl = NonlinearSystem(g)
    assert nl.states == ["a.p"]
    assert np.allclose(nl.rhs(0.0, [0.7]), [1.0 / 3.0], rtol=1e-12)
    assert np.allclose(nl.output(0.0, [0.7]), [2.0 / 3.0], rtol=1e-12)  # m_b a


def test_derivative_storage_coupled_to_a_source_is_refused_by_name():
    g = BondGraph("driven")
    g.add("Sf", "v0", flow=Input("v"))
    g.add("1", "j")
    g.add("I", "m", I=1.0)
    for x, y in [("v0", "j"), ("j", "m")]:
        g.bond(x, y)
    with pytest.raises(CausalityError, match="m"):
        NonlinearSystem(g).rhs(0.0, [], [1.0])


def test_linear_simulation_uses_constant_and_time_sources():
    from flexlink.sim import simulate

    # RC circuit driven by a source that is a function of time: V(t) = 2 (t >= 0)
    R, C = 2.0, 0.5
    g = BondGraph("rc")
    g.add("Se", "V", effort=lambda t: 2.0)
    g.add("1", "j")
    g.add("R", "R", R=R)
    g.add("C", "C", C=C)
    for a, b in [("V", "j"), ("j", "R"), ("j", "C")]:
        g.bond(a, b)
    g.output("q", "C", "q")
    lin = g.linearize()
    r = simulate(lin, t_end=3.0, dt=1e-3)
    # hand: q(t) = C V (1 - exp(-t / RC))
    expected = C * 2.0 * (1 - np.exp(-r.t / (R * C)))
    assert np.allclose(r.output("q"), expected, atol=1e-9)


def test_simulate_graph_picks_the_path_and_matches_hand_solutions():
    from flexlink.sim import simulate_graph

    m, k, k3 = 2.0, 4.0, 1.0
    r = simulate_graph(duffing(m, k, k3), u=0.0, t_end=2.0, dt=0.01, x0=[0.5, 0.0])
    assert r.meta["method"] == "solve_ivp"

    def hand(t, y):
        x, v = y
        return [v, (-k * x - k3 * x**3) / m]

    ref = solve_ivp(hand, (0, 2.0), [0.5, 0.0], t_eval=r.t, rtol=1e-10, atol=1e-12)
    assert np.allclose(r.state("k.q"), ref.y[0], atol=1e-6)
    # a linear graph goes through the exact ZOH path: mass-spring, x(t) = x0 cos(w t)
    g = BondGraph("ms")
    g.add("1", "v")
    g.add("I", "m", I=m)
    g.add("C", "k", K=k)
    g.bond("v", "m")
    g.bond("v", "k")
    r2 = simulate_graph(g, t_end=2.0, dt=0.01, x0=[0.5, 0.0])
    assert r2.meta["method"] == "zoh"
    assert np.allclose(r2.state("k.q"), 0.5 * np.cos(np.sqrt(k / m) * r2.t), atol=1e-9)
