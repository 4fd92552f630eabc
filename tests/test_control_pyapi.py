"""python-control's call forms for flexlink's design and analysis functions.

References are python-control's own ``lqr``, ``dlqr``, ``lqe``, ``place``, ``ctrb`` and
``obsv`` on the thesis's printed matrices (Appendix I, Appendix III), fixtures from
conftest.py.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy import signal

from flexlink.control import (
    controllability,
    ctrb,
    dlqr,
    lqe,
    lqr,
    observability,
    obsv,
    place,
    step_response,
)
from flexlink.control.controller import StateFeedback
from flexlink.errors import DesignError, ShapeError
from flexlink.sim.options import StepOptions

Q4 = np.diag([150.0, 1.0, 1.0, 3.0])


def _systems(lin):
    """The same plant as a LinearModel, a control.StateSpace and a scipy StateSpace."""
    A, B, C, D = lin.A, lin.B, lin.C, lin.D
    return {
        "LinearModel": lin,
        "control.StateSpace": control.ss(A, B, C, D),
        "scipy.signal.StateSpace": signal.StateSpace(A, B, C, D),
    }


@pytest.mark.parametrize("kind", ["LinearModel", "control.StateSpace", "scipy.signal.StateSpace"])
def test_lqr_sys_Q_R_matches_python_control(lumped_ref, kind):
    sys = _systems(lumped_ref)[kind]
    K_ref, S_ref, E_ref = control.lqr(lumped_ref.A, lumped_ref.B, Q4, 1.0)
    K, S, E = lqr(sys, Q4, 1.0)
    np.testing.assert_allclose(K, K_ref, rtol=1e-8)
    np.testing.assert_allclose(S, S_ref, rtol=1e-8, atol=1e-12)
    # python-control returns E as complex64
    np.testing.assert_allclose(np.sort_complex(E), np.sort_complex(E_ref), rtol=1e-6)
    res = lqr(sys, Q4, 1.0)
    assert res.K.shape == (1, 4) and res.Q.shape == (4, 4) and res.S is res.P
    assert len(res) == 3 and res[0] is res.K


def test_lqr_positional_Q_is_not_treated_as_B(lumped_ref, appendix_i):
    # the former signature lqr(model, B, Q, R) read lqr(lin, Q, R) as Q = R*I
    A, B = appendix_i
    K_ref, _, _ = control.lqr(A, B, Q4, 2.0)
    np.testing.assert_allclose(lqr(lumped_ref, Q4, 2.0).K, K_ref, rtol=1e-8)
    np.testing.assert_allclose(lqr(A, B, Q4, 2.0).K, K_ref, rtol=1e-8)
    np.testing.assert_allclose(lqr(lumped_ref, Q="diag(150,1,1,3)", R=2).K, K_ref, rtol=1e-8)
    np.testing.assert_allclose(lqr(A, B=B, Q=Q4, R=2.0).K, K_ref, rtol=1e-8)
    K_wrong, _, _ = control.lqr(A, B, 2.0 * np.eye(4), 1.0)
    assert not np.allclose(lqr(lumped_ref, Q4, 2.0).K, K_wrong, rtol=1e-3)


def test_lqr_cross_weight_matches_python_control(appendix_i):
    A, B = appendix_i
    N = np.array([[0.5], [0.0], [0.1], [0.0]])
    K_ref, S_ref, _ = control.lqr(A, B, Q4, 1.0, N)
    K, S, _ = lqr(A, B, Q4, 1.0, N)
    np.testing.assert_allclose(K, K_ref, rtol=1e-8)
    np.testing.assert_allclose(S, S_ref, rtol=1e-8, atol=1e-12)


def test_lqr_B_with_a_model_is_an_error(lumped_ref, appendix_i):
    _, B = appendix_i
    with pytest.raises(DesignError, match="B"):
        lqr(lumped_ref, B, Q4, 1.0)
    with pytest.raises(DesignError, match="B is given together with a model"):
        lqr(lumped_ref, B=B, Q=Q4)
    with pytest.raises(DesignError, match="both by position and by keyword"):
        lqr(lumped_ref, Q4, Q=Q4)
    with pytest.raises(DesignError, match="too many positional"):
        lqr(lumped_ref, Q4, 1.0, np.zeros((4, 1)), 5)


def test_shape_messages_are_python_controls(appendix_i):
    A, B = appendix_i
    msg = "state-space matrix B has the wrong number of rows; expected 4 instead of 3"
    for call in (
        lambda: lqr(A, B[:3], Q4, 1),
        lambda: place(A, B[:3], [-1, -2, -3, -4]),
        lambda: ctrb(A, B[:3]),
        lambda: controllability(A, B[:3]),
        lambda: dlqr(A, B[:3], Q4, 1),
    ):
        with pytest.raises(ShapeError, match=msg):
            call()
    with pytest.raises(ShapeError, match="matrix C has the wrong number of columns; expected 4"):
        obsv(A, np.ones((1, 3)))
    with pytest.raises(ShapeError, match="matrix A must be square"):
        lqr(A[:3], B[:3], np.eye(3), 1)
    with pytest.raises(DesignError, match="give a system"):
        lqr(A)


def test_lqr_rejects_a_transfer_function():
    with pytest.raises(DesignError, match="state-space"):
        lqr(control.tf([1], [1, 1]), 1, 1)


@pytest.mark.parametrize("kind", ["LinearModel", "control.StateSpace", "scipy.signal.StateSpace"])
def test_place_matches_python_control(lumped_ref, kind):
    poles = [-5.0, -6.0, -8.0 + 20j, -8.0 - 20j]
    K_ref = control.place(lumped_ref.A, lumped_ref.B, poles)
    res = place(_systems(lumped_ref)[kind], poles)
    np.testing.assert_allclose(res.K, K_ref, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(res), K_ref, rtol=1e-6)
    np.testing.assert_allclose(place(lumped_ref.A, lumped_ref.B, poles).K, K_ref, rtol=1e-6)
    np.testing.assert_allclose(place(lumped_ref, poles=poles).K, K_ref, rtol=1e-6)
    with pytest.raises(DesignError, match="B is not given together with a model"):
        place(lumped_ref, lumped_ref.B, poles)


def test_place_on_the_stiff_rayleigh_model(rayleigh_ref, refs):
    # python-control's place on the unbalanced system as the reference; flexlink balances
    K_ref = control.place(refs.RAY_A, refs.RAY_B, refs.RAY_POLES)
    res = place(rayleigh_ref, refs.RAY_POLES)
    np.testing.assert_allclose(res.K, K_ref, rtol=1e-5)
    assert res.max_relative_error < 1e-6


@pytest.mark.parametrize("kind", ["LinearModel", "control.StateSpace", "scipy.signal.StateSpace"])
def test_ctrb_obsv_match_python_control(lumped_ref, kind):
    sys = _systems(lumped_ref)[kind]
    A, B, C = lumped_ref.A, lumped_ref.B, lumped_ref.C
    np.testing.assert_allclose(ctrb(sys), control.ctrb(A, B), rtol=1e-12)
    np.testing.assert_allclose(ctrb(A, B), control.ctrb(A, B), rtol=1e-12)
    np.testing.assert_allclose(obsv(sys), control.obsv(A, C), rtol=1e-12)
    np.testing.assert_allclose(obsv(A, C), control.obsv(A, C), rtol=1e-12)
    np.testing.assert_allclose(ctrb(A, B, t=2), control.ctrb(A, B, t=2), rtol=1e-12)
    assert controllability(sys).controllable and observability(sys).observable


def test_lqe_matches_python_control(lumped_ref):
    A, B, C = lumped_ref.A, lumped_ref.B, lumped_ref.C
    QN, RN = np.array([[2.0]]), np.diag([1e-4, 1e-3])
    L_ref, P_ref, E_ref = control.lqe(A, B, C, QN, RN)
    for args in ((lumped_ref, QN, RN), (control.ss(A, B, C, lumped_ref.D), QN, RN)):
        L, P, E = lqe(*args)
        np.testing.assert_allclose(L, L_ref, rtol=1e-7)
        np.testing.assert_allclose(P, P_ref, rtol=1e-7, atol=1e-14)
        np.testing.assert_allclose(np.sort_complex(E), np.sort_complex(E_ref), rtol=1e-6)
    L, P, E = lqe(A, B, C, QN, RN)
    np.testing.assert_allclose(L, L_ref, rtol=1e-7)


def test_dlqr_matches_python_control(lumped_ref):
    dsys = control.c2d(control.ss(lumped_ref.A, lumped_ref.B, lumped_ref.C, lumped_ref.D), 0.002)
    K_ref, S_ref, E_ref = control.dlqr(dsys, Q4, 1.0)
    for res in (
        dlqr(dsys, Q4, 1.0),
        dlqr(dsys.A, dsys.B, Q4, 1.0),
        dlqr(lumped_ref, Q4, 1.0, dt=0.002),
    ):
        K, S, E = res
        np.testing.assert_allclose(K, K_ref, rtol=1e-7)
        np.testing.assert_allclose(S, S_ref, rtol=1e-7)
        np.testing.assert_allclose(np.sort_complex(E), np.sort_complex(E_ref), rtol=1e-6)
    assert dlqr(lumped_ref, Q4, 1.0, dt=0.002).dt == 0.002
    with pytest.raises(DesignError, match="continuous-time; give dt="):
        dlqr(lumped_ref, Q4, 1.0)


def test_step_response_accepts_a_control_statespace(lumped_ref):
    K, _, _ = control.lqr(lumped_ref.A, lumped_ref.B, Q4, 1.0)
    c = StateFeedback(K, lumped_ref.states, "theta", kind="lqr")
    ss = control.ss(
        lumped_ref.A,
        lumped_ref.B,
        lumped_ref.C,
        lumped_ref.D,
        states=lumped_ref.states,
        inputs=["V"],
        outputs=["theta", "alpha"],
    )
    _, m_ref = step_response(lumped_ref, c, StepOptions.from_deg(80.0, t_end=2.0))
    _, m = step_response(ss, c, StepOptions.from_deg(80.0, t_end=2.0))
    assert m.to_dict() == m_ref.to_dict()


def test_observers_and_servo_designs_take_a_control_statespace(lumped_ref):
    from flexlink.control import kalman, lqr_integral, luenberger

    A, B, C, D = lumped_ref.A, lumped_ref.B, lumped_ref.C, lumped_ref.D
    ss = control.ss(A, B, C, D, states=lumped_ref.states, inputs=["V"], outputs=["theta", "alpha"])
    for sys in (lumped_ref, ss):
        kf = kalman(sys, process_noise=0.25, measurement_noise=1e-6)
        RN = 1e-6 * np.eye(kf.C.shape[0])
        L_ref, _, _ = control.lqe(A, B, kf.C, np.array([[0.25]]), RN)
        np.testing.assert_allclose(kf.L, L_ref, rtol=1e-6)
        lo = luenberger(sys, [-20, -21, -22, -23])
        # one output: the dual placement is ill-conditioned (achieved to about 1e-6)
        np.testing.assert_allclose(np.sort(lo.eigenvalues.real), [-23, -22, -21, -20], rtol=1e-5)
    K1 = lqr_integral(lumped_ref, Q4, 1.0).K
    K2 = lqr_integral(ss, Q4, 1.0).K
    np.testing.assert_allclose(K1, K2, rtol=1e-12)
