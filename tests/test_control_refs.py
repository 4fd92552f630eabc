"""Independent reference models for the control tests (thesis's printed matrices).

- ``lumped_AB()``: Appendix I / VI MATLAB formulas with the Table 3.1 values.
- ``rayleigh_ABC()``: Appendix III's 5-state single-element Rayleigh model as printed
  (states: tip momentum, armature flux linkage, hub momentum, tip rotation, hub rotation).
- ``step_sim(...)``: a small exact (ZOH of a constant reference) closed-loop step
  simulator used only to check results independently of flexlink.sim.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from flexlink.bondgraph.linear import LinearModel

TABLE31 = dict(
    Ks=1.3,
    Jeq=9.76e-5,
    Js=0.0038274,
    Req=0.015,
    Rm=2.6,
    kt=0.0077,
    km=0.0077,
    Kg=70.0,
    eta_g=0.9,
    eta_m=0.69,
)


def lumped_AB(**over: float) -> tuple[np.ndarray, np.ndarray]:
    p = {**TABLE31, **over}
    Ks, Jeq, Js, Req = p["Ks"], p["Jeq"], p["Js"], p["Req"]
    A = np.array(
        [
            [0, 0, 1, 0],
            [0, 0, 0, 1],
            [0, Ks / Jeq, -Req / Jeq, 0],
            [0, -Ks * (Jeq + Js) / Jeq / Js, Req / Jeq, 0],
        ],
        dtype=float,
    )
    Bo = np.array([[0.0], [0.0], [1 / Jeq], [-1 / Jeq]])
    k = p["eta_g"] * p["Kg"] * p["eta_m"] * p["kt"] / p["Rm"]
    B = k * Bo
    g = p["eta_g"] * p["Kg"] ** 2 * p["eta_m"] * p["kt"] * p["km"] / p["Rm"]
    A[2, 2] -= Bo[2, 0] * g
    A[3, 2] -= Bo[3, 0] * g
    return A, B


def lumped_model(**over: float) -> LinearModel:
    A, B = lumped_AB(**over)
    C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    return LinearModel(
        A,
        B,
        C,
        np.zeros((2, 1)),
        states=["theta", "alpha", "theta_dot", "alpha_dot"],
        inputs=["V"],
        outputs=["theta", "alpha"],
        name="lumped-ref",
        roles={
            "hub_angle": "theta",
            "tip_deflection": "alpha",
            "hub_angle_output": "theta",
            "tip_deflection_output": "alpha",
        },
    )


RAY_A = np.array(
    [
        [-1.37693, 0, -13.4025, -1.30808, -0.65404],
        [0, -14444.4, -3420.59, 0, 0],
        [-0.688463, 1854.72, -180.493, -0.65404, -1.30808],
        [526.316, 0, 0, 0, 0],
        [0, 0, 10245.9, 0, 0],
    ]
)
RAY_B = np.array([[0.0], [1.0], [0.0], [0.0], [0.0]])
RAY_C = np.array(
    [
        [526.316, 0, 0, 0, 0],
        [0, 0, 10245.9, 0, 0],
        [0, 0, 10245.9, 0, 0],
        [0, 0, 445389, 0, 0],
    ]
)
RAY_STATES = ["beam.1.J2.p", "motor.La.p", "hub.J.p", "beam.1.C.q[2]", "beam.1.C.q[1]"]
RAY_POLES = 1e4 * np.array([-1.3982, -0.0732, -0.0008 + 0.0023j, -0.0008 - 0.0023j, -0.0011])


def rayleigh_model() -> LinearModel:
    return LinearModel(
        RAY_A,
        RAY_B,
        RAY_C,
        np.zeros((4, 1)),
        states=RAY_STATES,
        inputs=["V"],
        outputs=["tip_speed", "hub_speed", "hub_speed_2", "motor_speed"],
        name="rayleigh-ref",
        roles={"hub_angle": "beam.1.C.q[1]", "tip_deflection": "beam.1.C.q[2]"},
    )


def step_sim(A, B, K, ref_index, r, *, t_end=5.0, dt=1e-3):
    """Exact discretised closed-loop step of u = K(e r - x) from rest; returns t, x, u."""
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    K = np.atleast_2d(np.asarray(K, float))
    n = A.shape[0]
    e = np.zeros(n)
    e[ref_index] = 1.0
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A - B @ K
    M[:n, n] = (B @ K @ e) * r
    E = sla.expm(M * dt)
    Ad, bd = E[:n, :n], E[:n, n]
    steps = int(round(t_end / dt))
    x = np.zeros((steps + 1, n))
    for k in range(steps):
        x[k + 1] = Ad @ x[k] + bd
    u = (K @ (e[:, None] * r - x.T)).ravel()
    return np.arange(steps + 1) * dt, x, u


def test_references_are_consistent():
    A, B = lumped_AB()
    # a rigid-body (zero) eigenvalue and a flexible pair near the link's 18.5 rad/s
    ev = np.linalg.eigvals(A)
    assert np.min(np.abs(ev)) < 1e-9
    assert np.any(np.abs(np.abs(ev) - 18.6) < 0.5)
    assert RAY_A.shape == (5, 5)
