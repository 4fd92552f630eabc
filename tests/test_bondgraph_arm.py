"""State-modulated transformers, controlled sources, output expressions, initial values.

The reference is the rigid two-link planar arm of ``models/data/rigid_two_link.toml``
derived by hand with Lagrange's equations (below, independent of the engine):
coordinates theta1 (absolute) and theta2 (relative), point masses m1, m2 at the
link tips, hub inertias J1 (turning with link 1) and J2 (with link 2), an elbow
spring k2, joint torques tau1, tau2.

    M11 = J1 + J2 + m1 L1^2 + m2 (L1^2 + L2^2 + 2 L1 L2 cos th2)
    M12 = J2 + m2 (L2^2 + L1 L2 cos th2),   M22 = J2 + m2 L2^2
    h   = m2 L1 L2 sin th2
    M11 th1'' + M12 th2'' - h (2 th1' th2' + th2'^2) = tau1
    M12 th1'' + M22 th2'' + h th1'^2                = tau2 - k2 th2
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexlink.bondgraph import BondGraph
from flexlink.bondgraph.nonlinear import NonlinearSystem
from flexlink.errors import ModelError
from flexlink.models.filemodel import bundled_file, load_file_model

P = {"L1": 0.5, "L2": 0.4, "m1": 1.2, "m2": 0.6, "J1": 0.1, "J2": 0.05, "k2": 2.0}
Q0 = (0.2, 0.5)
BREAKS = [0.0, 0.3, 0.5, 0.8, 2.0]


def torques(t: float) -> tuple[float, float]:
    """The torque pulses: tau1 = 1 N m on [0, 0.5), tau2 = -0.4 N m on [0.3, 0.8)."""
    return (1.0 if t < 0.5 else 0.0, -0.4 if 0.3 <= t < 0.8 else 0.0)


def _piecewise(f, y0, t_eval):
    """Integrate across the torque steps one smooth piece at a time (DOP853, tight)."""
    ys, ts = [], []
    y = np.asarray(y0, float)
    for a, b in zip(BREAKS[:-1], BREAKS[1:], strict=True):
        mid = 0.5 * (a + b)
        sel = t_eval[(t_eval >= a) & (t_eval < b)] if b < BREAKS[-1] else t_eval[t_eval >= a]
        sol = solve_ivp(
            lambda t, x, mid=mid: f(t, x, mid),
            (a, b),
            y,
            t_eval=sel,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        assert sol.success
        ts.append(sol.t)
        ys.append(sol.y.T)
        end = solve_ivp(
            lambda t, x, mid=mid: f(t, x, mid), (a, b), y, method="DOP853", rtol=1e-12, atol=1e-12
        )
        y = end.y[:, -1]
    return np.concatenate(ts), np.concatenate(ys)


@pytest.fixture(scope="module")
def arm():
    return load_file_model(bundled_file("rigid_two_link"))


def test_rigid_two_link_equals_hand_lagrange(arm):
    nl = NonlinearSystem(arm.graph)
    assert nl.states == ["J1.p", "J2.p", "q1.q", "q2.q"]
    assert nl.inputs == ["tau1", "tau2"]
    assert np.allclose(nl.x0, [0.0, 0.0, *Q0])
    t_eval = np.linspace(0.0, 2.0, 41)
    # the piece's midpoint picks the torques, so the step falls exactly on a break
    _, ref = _piecewise(_lag, [*Q0, 0, 0], t_eval)
    _, bg = _piecewise(lambda t, x, mid: nl.rhs(t, x, torques(mid)), nl.x0, t_eval)
    assert np.max(np.abs(bg[:, 2] - ref[:, 0])) < 1e-8  # theta_1
    assert np.max(np.abs(bg[:, 3] - ref[:, 1])) < 1e-8  # theta_2
    # the joint rates from the hub momenta: w1 = p_J1 / J1, w1 + w2 = p_J2 / J2
    assert np.max(np.abs(bg[:, 0] / P["J1"] - ref[:, 2])) < 1e-7
    assert np.max(np.abs(bg[:, 1] / P["J2"] - ref[:, 2] - ref[:, 3])) < 1e-7
    assert np.ptp(ref[:, 1]) > 0.1  # the elbow really moves


def _lag(t, y, mid):
    """The hand-derived Lagrange equations (torques of the piece containing ``mid``)."""
    th1, th2, w1, w2 = y
    tau = torques(mid)
    L1, L2, m1, m2, J1, J2, k2 = (P[k] for k in ("L1", "L2", "m1", "m2", "J1", "J2", "k2"))
    c2, s2 = np.cos(th2), np.sin(th2)
    M11 = J1 + J2 + m1 * L1**2 + m2 * (L1**2 + L2**2 + 2 * L1 * L2 * c2)
    M12 = J2 + m2 * (L2**2 + L1 * L2 * c2)
    M22 = J2 + m2 * L2**2
    h = m2 * L1 * L2 * s2
    rhs = np.array([tau[0] + h * (2 * w1 * w2 + w2**2), tau[1] - k2 * th2 - h * w1**2])
    acc = np.linalg.solve(np.array([[M11, M12], [M12, M22]]), rhs)
    return [w1, w2, acc[0], acc[1]]


def test_output_expressions_and_gains(arm):
    nl = NonlinearSystem(arm.graph)
    y = nl.output(0.0, nl.x0, [0.0, 0.0])
    q1, q2 = Q0
    out = dict(zip(nl.outputs, y, strict=True))
    assert out["theta_1"] == pytest.approx(q1) and out["theta_2"] == pytest.approx(q2)
    assert out["theta_2_deg"] == pytest.approx(np.degrees(q2), rel=1e-14)
    assert out["x_tip"] == pytest.approx(0.5 * np.cos(q1) + 0.4 * np.cos(q1 + q2), rel=1e-14)
    assert out["y_tip"] == pytest.approx(0.5 * np.sin(q1) + 0.4 * np.sin(q1 + q2), rel=1e-14)


def test_linearisation_about_the_pose_matches_hand_mass_matrix(arm):
    lin = arm.linearize()
    assert lin.states == ["J1.p", "J2.p", "q1.q", "q2.q"]
    # at rest: th'' = M(q)^-1 (tau - [0, k2 th2]); the hub momenta change as
    # p_J1' = J1 th1'', p_J2' = J2 (th1'' + th2'')
    q2 = Q0[1]
    L1, L2, m1, m2, J1, J2, k2 = (P[k] for k in ("L1", "L2", "m1", "m2", "J1", "J2", "k2"))
    M = np.array(
        [
            [
                J1 + J2 + m1 * L1**2 + m2 * (L1**2 + L2**2 + 2 * L1 * L2 * np.cos(q2)),
                J2 + m2 * (L2**2 + L1 * L2 * np.cos(q2)),
            ],
            [J2 + m2 * (L2**2 + L1 * L2 * np.cos(q2)), J2 + m2 * L2**2],
        ]
    )
    Minv = np.linalg.inv(M)
    T = np.array([[J1, 0.0], [J2, J2]])  # hub momentum rates from the joint accelerations
    B = np.asarray(lin.B)
    assert np.allclose(B[:2], T @ Minv, rtol=1e-7, atol=1e-9)
    assert np.allclose(B[2:], 0.0, atol=1e-9)
    # the spring at the pose: d(p_J)/d(th2) = T M^-1 [0, -k2] (the bent pose also
    # shifts M, but at rest with the spring loaded the torque term is what is left)
    A = np.asarray(lin.A)
    dM = np.array(
        [
            [-2 * m2 * L1 * L2 * np.sin(q2), -m2 * L1 * L2 * np.sin(q2)],
            [-m2 * L1 * L2 * np.sin(q2), 0.0],
        ]
    )
    f = np.array([0.0, -k2 * q2])
    d_acc = Minv @ np.array([0.0, -k2]) - Minv @ dM @ Minv @ f
    assert np.allclose(A[:2, 3], T @ d_acc, rtol=1e-6, atol=1e-8)
    assert np.allclose(A[2:, :2], [[1 / J1, 0.0], [-1 / J1, 1 / J2]], rtol=1e-9)


def test_python_api_angle_and_controlled_source():
    # a pendulum-like rotor: J q'' = tau - k sin(q) written with an MSe of the angle
    g = BondGraph("rotor")
    g.param("J", 0.5)
    g.param("k", 3.0)
    g.input("tau")
    g.add("MSe", "T", effort="tau - k*sin(q)")
    g.add("1", "w")
    g.add("I", "J", I="J")
    g.bond("T", "w")
    g.bond("w", "J")
    g.angle("q", "w", initial=0.4)
    g.output("angle", "q", "q", gain=2.0)
    nl = NonlinearSystem(g)
    assert nl.states == ["J.p", "q.q"] and nl.inputs == ["tau"]
    assert np.allclose(nl.rhs(0.0, [0.5, 0.4], [1.0]), [1.0 - 3.0 * np.sin(0.4), 1.0])
    assert nl.output(0.0, [0.5, 0.4], [1.0]) == pytest.approx([0.8])
    lin = g.linearize()  # about q = 0.4, at rest
    assert np.allclose(lin.A, [[0.0, -3.0 * np.cos(0.4)], [2.0, 0.0]], atol=1e-8)
    assert np.allclose(lin.B, [[1.0], [0.0]]) and np.allclose(lin.C, [[0.0, 2.0]])


def test_unknown_state_symbol_named():
    g = BondGraph("bad")
    g.input("u")
    g.add("MSe", "S", effort="u*qq")
    g.add("1", "w")
    g.add("I", "m", I=1.0)
    g.bond("S", "w")
    g.bond("w", "m")
    with pytest.raises(ModelError, match="qq"):
        NonlinearSystem(g)


_ROTOR = """format_version = 1
name = "rotor"
inputs = ["tau"]
[parameters]
J = { value = 0.5, gt = 0 }
k = 3.0
[states]
q = { angle = "w" }
[initial]
q = 0.4
[[elements]]
name = "T"
kind = "MSe"
effort = "tau - k*sin(q)"
[[elements]]
name = "w"
kind = "1"
[[elements]]
name = "J"
kind = "I"
I = "J"
[[bonds]]
from = "T"
to = "w"
[[bonds]]
from = "w"
to = "J"
[outputs]
angle = { element = "q", variable = "q", gain = 2 }
height = { expr = "1 - cos(q)" }
"""


def test_model_file_states_inputs_and_expressions():
    from flexlink.bondgraph.modelfile import parse_model_text

    mf = parse_model_text(_ROTOR, source="rotor.toml")
    nl = NonlinearSystem(mf.build())
    assert nl.states == ["J.p", "q.q"] and nl.inputs == ["tau"]
    assert np.allclose(nl.x0, [0.0, 0.4])
    assert np.allclose(nl.rhs(0.0, [0.5, 0.4], [1.0]), [1.0 - 3.0 * np.sin(0.4), 1.0])
    assert np.allclose(nl.output(0.0, [0.5, 0.4], [1.0]), [0.8, 1.0 - np.cos(0.4)])


@pytest.mark.parametrize(
    "old, new, needle, line_of",
    [
        (
            'effort = "tau - k*sin(q)"',
            'effort = "tau - k*sin(qq)"',
            "undefined parameter 'qq'",
            "effort =",
        ),
        ('q = { angle = "w" }', 'q = { angle = "nope" }', "unknown element 'nope'", "q = { angle"),
        (
            'q = { angle = "w" }',
            'q = { angle = "w", spin = 1 }',
            "unknown key 'spin'",
            "q = { angle",
        ),
        ('inputs = ["tau"]', 'inputs = ["k"]', "already a parameter", None),
        ('height = { expr = "1 - cos(q)" }', 'height = { expr = "1 - cos(z)" }', "'z'", "height ="),
        ("q = 0.4", "J.p = 1", "", None),
    ],
)
def test_model_file_signal_errors_name_the_line(old, new, needle, line_of):
    from flexlink.bondgraph.modelfile import parse_model_text
    from flexlink.errors import ModelFileError

    text = _ROTOR.replace(old, new)
    assert text != _ROTOR
    if not needle:  # a state name is accepted too
        mf = parse_model_text(text.replace("J.p = 1", '"J.p" = 1.0'), source="rotor.toml")
        assert np.allclose(NonlinearSystem(mf.build()).x0, [1.0, 0.0])
        return
    with pytest.raises(ModelError, match=needle) as ei:
        parse_model_text(text, source="rotor.toml")
    assert ei.value.file == "rotor.toml"
    if line_of is not None:
        want = next(i for i, ln in enumerate(text.splitlines(), 1) if line_of in ln)
        assert ei.value.line == want
    assert isinstance(ei.value, ModelFileError | ModelError)


def test_output_gains_inside_capsules_on_both_paths():
    from flexlink.bondgraph import Capsule, Input

    c = Capsule("c", ports=("a",))
    c.add("1", "j")
    c.add("I", "m", I=2.0)
    c.bond("j", "m")
    c.expose("a", "j")
    c.output("v", "j", "f", gain=10.0)  # 10 x velocity = 10 p / m
    g = BondGraph("g")
    g.add("Se", "F", effort=Input("F"))
    g.add_capsule(c, "x")
    g.bond("F", "x:a")
    g.output("p", "x.m", "p", gain=3.0)
    lin = g.linearize()
    assert lin.outputs == ["x.v", "p"]
    assert np.allclose(lin.C, [[5.0], [3.0]])
    assert np.allclose(NonlinearSystem(g).output(0.0, [1.0], [0.0]), [5.0, 3.0])
