"""LinearModel: shape validation, interop with python-control and scipy.signal."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy import signal

from flexlink.core.linear import LinearModel, check_shapes
from flexlink.errors import ShapeError
from flexlink.models.registry import load_model


def test_shape_errors_name_the_matrix_and_both_sizes():
    with pytest.raises(
        ShapeError, match="matrix B has the wrong number of rows; expected 4 instead of 3"
    ):
        check_shapes(np.zeros((4, 4)), np.zeros((3, 1)), np.zeros((2, 4)), np.zeros((2, 1)))
    with pytest.raises(
        ShapeError, match="matrix C has the wrong number of columns; expected 4 instead of 5"
    ):
        check_shapes(np.zeros((4, 4)), np.zeros((4, 1)), np.zeros((2, 5)), np.zeros((2, 1)))
    with pytest.raises(ShapeError, match="states has 1 names; expected 2"):
        LinearModel(np.eye(2), np.ones((2, 1)), np.eye(2), np.zeros((2, 1)), states=["a"])


def test_python_control_round_trip_keeps_matrices_and_names():
    lin = load_model("lumped").linearize()
    sys = lin.to_control()
    assert list(sys.state_labels) == lin.states and list(sys.output_labels) == lin.outputs
    back = LinearModel.from_control(sys, name="lumped")
    for key in "ABCD":
        assert np.array_equal(getattr(back, key), getattr(lin, key))
    assert back.states == lin.states and back.inputs == lin.inputs
    # an independent check of the transfer function theta/V at s = 2j through python-control
    s = 2j
    A, B, C = lin.A, lin.B, lin.C
    h = (C @ np.linalg.solve(s * np.eye(4) - A, B))[0, 0]
    assert complex(control.evalfr(sys[0, 0], s)) == pytest.approx(h, rel=1e-12)


def test_scipy_round_trip():
    lin = load_model("thesis-rayleigh", {"N": 1}).linearize()
    ss = lin.to_scipy()
    assert isinstance(ss, signal.StateSpace)
    back = LinearModel.from_scipy(ss, states=lin.states, inputs=lin.inputs, outputs=lin.outputs)
    assert np.allclose(back.A, lin.A) and back.states == lin.states


def test_dc_gain_finite_and_infinite():
    assert np.isinf(load_model("lumped").linearize().dc_gain()).all()
    tr = load_model("thesis-rayleigh", {"N": 1}).linearize()
    g = tr.dc_gain()[tr.output_index("theta"), 0]
    assert g == pytest.approx(0.1309, abs=5e-4)
