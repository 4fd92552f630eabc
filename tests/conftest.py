"""Shared test references, typed once and handed out as fixtures.

Every reference here is independent of the code under test: the thesis's printed
matrices and formulas.

- ``TABLE31``: the Table 3.1 parameter values.
- ``lumped_AB(**over)``: Appendix I / VI MATLAB formulas with the Table 3.1 values
  (states theta, alpha, theta_dot, alpha_dot; input V).
- ``lumped_model(**over)``: the same as a :class:`LinearModel` with outputs theta, alpha.
- ``RAY_A, RAY_B, RAY_C, RAY_STATES, RAY_POLES`` and ``rayleigh_model()``: Appendix
  III's 5-state single-element Rayleigh model as printed (states: tip momentum,
  armature flux linkage, hub momentum, tip rotation, hub rotation).
- ``step_sim(...)``: a small exact (ZOH of a constant reference) closed-loop step
  simulator used only to check results independently of flexlink.sim.

Tests take them as fixtures: ``appendix_i`` (``(A, B)``), ``lumped_ref`` (the
LinearModel), ``rayleigh_ref`` and ``refs`` (this module's helpers, for overrides such
as ``refs.lumped_AB(Ks=2.0)``), never by importing another test module.
"""

from __future__ import annotations

import types

import numpy as np
import pytest
import scipy.linalg as sla

from flexlink.core.linear import LinearModel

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

#: the thesis's LQR weights for `lumped` (Section 5.4)
THESIS_Q = np.diag([150.0, 1.0, 1.0, 3.0])


def lumped_AB(**over: float) -> tuple[np.ndarray, np.ndarray]:
    """Appendix I's ``A`` (4 x 4) and ``B`` (4 x 1) with Table 3.1 values (and overrides)."""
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
    """Appendix I as a LinearModel with `lumped`'s names and roles."""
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
    """Appendix III's printed Rayleigh model as a LinearModel."""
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


_REFS = types.SimpleNamespace(
    TABLE31=TABLE31,
    THESIS_Q=THESIS_Q,
    lumped_AB=lumped_AB,
    lumped_model=lumped_model,
    RAY_A=RAY_A,
    RAY_B=RAY_B,
    RAY_C=RAY_C,
    RAY_STATES=RAY_STATES,
    RAY_POLES=RAY_POLES,
    rayleigh_model=rayleigh_model,
    step_sim=step_sim,
)


@pytest.fixture(scope="session")
def refs() -> types.SimpleNamespace:
    """The reference helpers of this module (for overrides: ``refs.lumped_AB(Ks=2)``)."""
    return _REFS


@pytest.fixture
def appendix_i() -> tuple[np.ndarray, np.ndarray]:
    """Appendix I's ``(A, B)`` with the Table 3.1 values (fresh arrays per test)."""
    return lumped_AB()


@pytest.fixture
def lumped_ref() -> LinearModel:
    """Appendix I as a LinearModel (states theta, alpha, theta_dot, alpha_dot)."""
    return lumped_model()


@pytest.fixture
def rayleigh_ref() -> LinearModel:
    """Appendix III's printed 5-state Rayleigh model."""
    return rayleigh_model()
