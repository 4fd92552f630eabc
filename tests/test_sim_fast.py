"""The modal step path (issue 15, item 4) equals the ZOH recursion.

References are independent of :mod:`flexlink.sim.modal`: ``scipy.signal.cont2discrete``
+ ``scipy.signal.dlsim`` on the closed-loop matrices, hand-solved scalar systems, and the
direct path of :func:`simulate_loop` (``propagation="direct"``).
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import scipy.signal

from flexlink.control.lqr import lqr
from flexlink.core.linear import LinearModel
from flexlink.models.registry import load_model
from flexlink.sim import (
    IntegralAction,
    SimulationError,
    StepOptions,
    closed_loop_matrices,
    simulate_closed_loop,
    simulate_loop,
    state_feedback,
)
from flexlink.sim.linear import simulate
from flexlink.sim.modal import modal_form, modal_outputs
from flexlink.sim.signals import Pulse, Ramp, Step

T_END = 2.0
DT = 1e-3


def _dlsim(plant, ctrl, r, x0, t_end=T_END):
    """scipy's discrete simulation of the closed loop, held reference ``r``."""
    A, B, C, D = closed_loop_matrices(plant, ctrl)
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, C, D), DT, method="zoh")
    t = np.arange(int(round(t_end / DT)) + 1) * DT
    u = np.tile(np.atleast_1d(r), (t.size, 1))
    _, y, x = scipy.signal.dlsim((Ad, Bd, Cd, Dd, DT), u, t, x0=x0)
    return y, x


def _rel(a, b):
    """Largest error per column relative to that column's largest magnitude."""
    return float(np.max(np.abs(a - b).max(axis=0) / np.maximum(np.abs(b).max(axis=0), 1e-300)))


@pytest.fixture(scope="module")
def beam10():
    lin = load_model("beam", {"N": 10}).linearize().dense()
    K = np.asarray(lqr(lin, np.eye(lin.n_states), 1.0).K)
    return lin, K


def test_lumped_lqr_equals_dlsim():
    lin = load_model("lumped").linearize().dense()
    K = np.asarray(lqr(lin, np.diag([150.0, 1, 1, 3]), 1.0).K)
    ctrl = state_feedback(lin, K)
    r = np.deg2rad(80.0)
    res = simulate_loop(lin, ctrl, r, options=StepOptions(t_end=T_END))
    assert res.meta["propagation"] == "modal"
    y, x = _dlsim(lin, ctrl, r, np.zeros(lin.n_states))
    p = lin.n_outputs
    assert _rel(res.y, y[:, :p]) < 1e-9
    assert _rel(res.u, y[:, p:]) < 1e-9
    assert _rel(res.x, x) < 1e-9


def test_beam10_lqr_equals_dlsim_and_direct(beam10):
    lin, K = beam10
    ctrl = state_feedback(lin, K)
    r = np.deg2rad(80.0)
    opts = StepOptions(t_end=T_END)
    fast = simulate_loop(lin, ctrl, r, options=opts)
    direct = simulate_loop(lin, ctrl, r, options=opts, propagation="direct")
    assert fast.meta["propagation"] == "modal" and direct.meta["propagation"] == "direct"
    assert fast.meta["modal_cond"] < 1e6
    y, x = _dlsim(lin, ctrl, r, np.zeros(lin.n_states))
    p = lin.n_outputs
    assert _rel(fast.y, y[:, :p]) < 1e-9 and _rel(fast.u, y[:, p:]) < 1e-9
    assert _rel(fast.y, direct.y) < 1e-9 and _rel(fast.u, direct.u) < 1e-9
    assert np.array_equal(fast.extra["u_cmd"], fast.u[:, 0])
    # the states are computed on first use, equal to scipy's
    assert "_x" in fast.__dict__ and not isinstance(fast.__dict__["_x"], np.ndarray)
    assert _rel(fast.x, x) < 1e-9
    assert _rel(pickle.loads(pickle.dumps(fast)).x, direct.x) < 1e-9


def test_integral_action_and_initial_state(beam10):
    # controller states (the integrator) are outputs of the modal path; x0 != 0
    lin, K = beam10
    lin_aug_states = lin.n_states + 1
    Ka = np.asarray(
        lqr(
            LinearModel(
                np.block([[lin.A, np.zeros((lin.n_states, 1))], [lin.C[:1], np.zeros((1, 1))]]),
                np.vstack([lin.B, np.zeros((1, 1))]),
                np.eye(lin_aug_states),
                np.zeros((lin_aug_states, 1)),
            ),
            np.diag(np.r_[np.ones(lin.n_states), 50.0]),
            1.0,
        ).K
    )
    integ = IntegralAction(output="theta", gain=Ka[0, -1:])
    ctrl = state_feedback(lin, Ka[:, :-1], integral=integ)
    assert ctrl.n_c == 1
    x0 = np.random.default_rng(3).normal(size=lin.n_states) * 1e-3
    res = simulate_loop(lin, ctrl, 0.5, options=StepOptions(t_end=T_END), x0=x0)
    assert res.meta["propagation"] == "modal"
    y, x = _dlsim(lin, ctrl, 0.5, np.r_[x0, 0.0])
    p = lin.n_outputs
    assert _rel(res.y, y[:, :p]) < 1e-9 and _rel(res.u, y[:, p:]) < 1e-9
    z = res.extra[ctrl.state_names[0]]
    assert np.max(np.abs(z - x[:, -1])) < 1e-9 * np.max(np.abs(x[:, -1]))


def test_defective_loop_falls_back():
    # double integrator, u = 1 (r - q) - 2 dq/dt: closed loop s^2 + 2 s + 1, a Jordan block
    plant = LinearModel(
        np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.eye(2), np.zeros((2, 1)),
        states=["q", "v"], outputs=["q", "v"], roles={"hub_angle": "q"},
    )  # fmt: skip
    res = simulate_closed_loop(plant, [[1.0, 2.0]], reference=1.0, options=StepOptions(t_end=5))
    assert res.meta["propagation"] == "direct"
    assert "ill-conditioned" in res.meta["modal_fallback"]
    t = res.t
    assert np.allclose(res.output("q"), 1 - (1 + t) * np.exp(-t), atol=1e-12)  # by hand
    with pytest.raises(SimulationError, match="ill-conditioned"):
        simulate_closed_loop(plant, [[1.0, 2.0]], reference=1.0, propagation="modal")


def test_non_step_reference_falls_back(beam10):
    lin, K = beam10
    res = simulate_closed_loop(lin, K, reference=Ramp(0.5), options=StepOptions(t_end=0.2))
    assert res.meta["propagation"] == "direct"
    assert "changes more than" in res.meta["modal_fallback"]


def test_modal_outputs_integrator_and_near_integrator():
    # dx/dt = diag(0, -1e-9, -3) x + b r: the first two by hand t*r and the series
    A = np.diag([0.0, -1e-9, -3.0])
    B = np.array([[1.0], [1.0], [3.0]])
    t = np.arange(2001) * 1e-3
    mf = modal_form(A)
    y = modal_outputs(mf, B, np.eye(3), np.zeros((3, 1)), np.array([1.0, 2.0, 0.0]), [2.0], t)
    assert np.allclose(y[:, 0], 1.0 + 2.0 * t, rtol=0, atol=1e-14)
    lam = -1e-9
    exact1 = 2.0 * np.exp(lam * t) + 2.0 * np.expm1(lam * t) / lam
    assert np.allclose(y[:, 1], exact1, rtol=0, atol=1e-14)
    assert np.allclose(y[:, 2], 2.0 * (1 - np.exp(-3 * t)), rtol=0, atol=1e-14)


def test_oscillator_by_hand():
    # x'' + 2 z w x' + w^2 x = w^2 r: the step response of a damped oscillator
    w, z = 40.0, 0.05
    A = np.array([[0.0, 1.0], [-(w**2), -2 * z * w]])
    B = np.array([[0.0], [w**2]])
    t = np.arange(3001) * 1e-3
    y = modal_outputs(modal_form(A), B, np.array([[1.0, 0.0]]), np.zeros((1, 1)), np.zeros(2),
                      [1.0], t)[:, 0]  # fmt: skip
    wd = w * np.sqrt(1 - z**2)
    exact = 1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z**2) * np.sin(wd * t))
    assert np.max(np.abs(y - exact)) < 1e-12


def test_bad_propagation_name(beam10):
    lin, K = beam10
    with pytest.raises(SimulationError, match="propagation"):
        simulate_closed_loop(lin, K, propagation="fast")


def test_open_loop_pulse_equals_dlsim():
    # the study's voltage pulse (a switch between grid points), lumped: A has an integrator
    lin = load_model("lumped").linearize().dense()
    res = simulate(lin, Pulse(5.0, 0.0, 0.1234), t_end=T_END)
    assert res.meta["propagation"] == "modal" and res.meta["modal_switches"] == 1
    direct = simulate(lin, Pulse(5.0, 0.0, 0.1234), t_end=T_END, propagation="direct")
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((lin.A, lin.B, lin.C, lin.D), DT)
    _, y, x = scipy.signal.dlsim((Ad, Bd, Cd, Dd, DT), direct.u, direct.t)
    assert _rel(res.y, y) < 1e-9 and _rel(res.x, x) < 1e-9
    assert _rel(res.y, direct.y) < 1e-9


def test_delayed_step_reference(beam10):
    # a step at t = 0.25 s and back to half at 1 s: two switches, superposed
    lin, K = beam10
    ref = lambda t: 0.8 * np.asarray(Step(1.0, 0.25)(t)) - 0.4 * np.asarray(Step(1.0, 1.0)(t))  # noqa: E731
    opts = StepOptions(t_end=T_END)
    fast = simulate_closed_loop(lin, K, reference=ref, options=opts)
    direct = simulate_closed_loop(lin, K, reference=ref, options=opts, propagation="direct")
    assert fast.meta["propagation"] == "modal" and fast.meta["modal_switches"] == 2
    assert _rel(fast.y, direct.y) < 1e-9 and _rel(fast.u, direct.u) < 1e-9
