"""Controllability/observability, pole placement and LQR against the thesis's printed
matrices and independent scipy computations."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from flexlink.control.analysis import controllability, ctrb, observability, obsv
from flexlink.control.lqr import lqr, parse_weight
from flexlink.control.place import place
from flexlink.errors import DesignError, ShapeError


def test_raw_rank_pitfall_on_appendix_iii(refs):
    # the textbook test on the raw matrix: columns span ~1 to ~1e16 -> numpy says 3
    P = ctrb(refs.RAY_A, refs.RAY_B)
    norms = np.linalg.norm(P, axis=0)
    assert norms.max() / norms.min() > 1e15
    assert np.linalg.matrix_rank(P) == 3


def test_appendix_iii_is_controllable_and_observable(refs):
    r = controllability(refs.RAY_A, refs.RAY_B)
    assert r.controllable and r.rank == 5 and r.raw_rank == 3
    assert r.margin > 1e-7
    o = observability(refs.RAY_A, refs.RAY_C)
    assert o.observable and o.rank == 5


def test_lumped_is_controllable_and_observable(refs):
    lin = refs.lumped_model()
    assert controllability(lin).controllable
    assert observability(lin).observable
    assert np.linalg.matrix_rank(ctrb(*refs.lumped_AB())) == 4


def test_uncontrollable_and_unobservable_detected():
    # two identical decoupled modes driven by one input: PBH loses rank at -1
    r = controllability(np.diag([-1.0, -1.0]), np.array([[1.0], [1.0]]))
    assert not r.controllable and r.rank == 1
    # a state the outputs never see
    A = np.array([[-1.0, 0.0], [0.0, -2.0]])
    assert not observability(A, np.array([[1.0, 0.0]])).observable
    assert np.allclose(obsv(A, np.array([[1.0, 0.0]])), [[1, 0], [-1, 0]])


def test_place_appendix_iii_poles(refs):
    res = place(refs.RAY_A, refs.RAY_B, refs.RAY_POLES)
    assert res.K.shape == (1, 5)
    # independent check: eigenvalues of the printed A minus B K
    ev = np.sort_complex(np.linalg.eigvals(refs.RAY_A - refs.RAY_B @ res.K))
    assert np.allclose(ev, np.sort_complex(refs.RAY_POLES), rtol=1e-6)
    assert res.max_relative_error < 1e-6


def test_place_parses_strings_and_rejects_bad_input(refs):
    A, B = refs.lumped_AB()
    res = place(A, B, "-10, -8+23j, -8-23j, -900")
    assert res.K.shape == (1, 4)
    assert np.allclose(
        np.sort_complex(res.achieved), np.sort_complex([-10, -8 + 23j, -8 - 23j, -900]), rtol=1e-8
    )
    with pytest.raises(DesignError, match="poles given"):
        place(A, B, "-1,-2")
    with pytest.raises(DesignError, match="conjugate"):
        place(A, B, "-1,-2,-3+1j,-4")
    with pytest.raises(DesignError, match="not a number"):
        place(A, B, "-1,-2,__import__('os'),-4")
    with pytest.raises(ShapeError):
        place(A, B[:3], "-1,-2,-3,-4")


def test_lqr_lumped_thesis_weights_against_scipy(refs):
    A, B = refs.lumped_AB()
    Q = np.diag([150.0, 1.0, 1.0, 3.0])
    P = sla.solve_continuous_are(A, B, Q, np.eye(1))
    K_ref = B.T @ P
    res = lqr(refs.lumped_model(), Q="diag(150,1,1,3)", R=1)
    assert res.K.shape == (1, 4)
    assert np.allclose(res.K, K_ref, rtol=1e-8)
    assert np.allclose(res.P, P, rtol=1e-8)
    assert np.allclose(np.sort_complex(res.E), np.sort_complex(np.linalg.eigvals(A - B @ K_ref)))
    # sqrt(q1 / R) is the hub-angle gain of any LQR on a plant with a pure integrator
    assert res.K[0, 0] == pytest.approx(np.sqrt(150.0), rel=1e-9)


@pytest.mark.parametrize("qdiag", [[1, 1, 1, 1, 1], [1, 1, 1, 2.5, 0.001]])
def test_lqr_appendix_iv_v_weights(qdiag, refs):
    Q = np.diag(qdiag)
    P = sla.solve_continuous_are(refs.RAY_A, refs.RAY_B, Q, np.eye(1))
    res = lqr(refs.RAY_A, refs.RAY_B, Q, 1.0)
    assert np.allclose(res.K, refs.RAY_B.T @ P, rtol=1e-6, atol=1e-9)
    assert np.all(res.E.real < 0)
    # Riccati residual
    resid = A_T_P = (
        refs.RAY_A.T @ res.P + res.P @ refs.RAY_A - res.P @ refs.RAY_B @ refs.RAY_B.T @ res.P + Q
    )
    assert np.abs(A_T_P).max() < 1e-6 * max(1.0, np.abs(Q).max()) + 1e-6 * np.abs(res.P).max()
    assert resid.shape == (5, 5)


def test_parse_weight_forms_and_errors(refs):
    assert parse_weight("diag(1, 2.5e-3)", 2).diagonal().tolist() == [1.0, 0.0025]
    assert parse_weight("[[2, 0], [0, 3]]", 2).tolist() == [[2, 0], [0, 3]]
    assert parse_weight([1, 2], 2).tolist() == [[1, 0], [0, 2]]
    assert parse_weight(3.0, 1).tolist() == [[3.0]]
    for bad, msg in [
        ("diag(1,2)", "must be 3 x 3"),
        ("diag(1,x,3)", "not a number"),
        ("__import__('os').system('true')", "cannot parse"),
        ("[[1, 2], [3, 4], [5, 6]]", "must be 3 x 3"),
    ]:
        with pytest.raises(DesignError, match=msg):
            parse_weight(bad, 3)
    with pytest.raises(DesignError, match="symmetric"):
        parse_weight([[1, 2], [0, 1]], 2)
    with pytest.raises(DesignError, match="positive definite"):
        lqr(*refs.lumped_AB(), Q=1, R=0)


def test_hautus_margin_by_hand():
    # A = diag(-1, -2), B = [1, 1]/sqrt(2): left eigenvectors e1, e2, so the Hautus
    # measure is |e_i^T B| = 1/sqrt(2) at each eigenvalue (balancing leaves a diagonal A)
    r = controllability(np.diag([-1.0, -2.0]), np.array([[1.0], [1.0]]))
    assert r.controllable and r.rank == 2
    assert r.margin == pytest.approx(1 / np.sqrt(2), rel=1e-12)
    # B = e1: the mode at -2 is orthogonal to the input (uncontrollable), rank 1
    r = controllability(np.diag([-1.0, -2.0]), np.array([[1.0], [0.0]]))
    assert not r.controllable and r.rank == 1
    assert r.margin == 0.0 and r.worst_eigenvalue == pytest.approx(-2.0)


def test_symmetric_two_mass_chain_loses_the_antisymmetric_mode():
    # wall -k- m1 -k- m2 -k- wall with the same force on both masses: the antisymmetric
    # mode (x1 = -x2, omega^2 = 3k/m) is never excited; the symmetric one (k/m) is.
    # Stiff (k/m = 1e8) to stress the scaling; with the force on m1 only, both modes move.
    k, m = 1e8, 1.0
    Kq = np.array([[2 * k, -k], [-k, 2 * k]]) / m
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Kq, np.zeros((2, 2))]])
    r = controllability(A, np.array([[0.0], [0.0], [1.0], [1.0]]))
    assert not r.controllable and r.rank == 2
    assert abs(abs(r.worst_eigenvalue) - np.sqrt(3 * k / m)) < 1e-6 * np.sqrt(k)
    r = controllability(A, np.array([[0.0], [0.0], [1.0], [0.0]]))
    assert r.controllable and r.rank == 4 and r.margin > 1e-6


def test_defective_double_integrator_cluster():
    # rigid body (Jordan block at 0) and a decoupled uncontrolled integrator
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    r = controllability(A, np.array([[0.0], [1.0], [0.0]]))
    assert not r.controllable and r.rank == 2 and r.margin < 1e-12
    assert controllability(A[:2, :2], np.array([[0.0], [1.0]])).margin == pytest.approx(1.0)
