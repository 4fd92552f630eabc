"""A steady-state Kalman filter on the design model, fed the rig's two sensors (LQG on the rig)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexlink.cli import main
from flexlink.control import lqr
from flexlink.control.controller import StateFeedback
from flexlink.control.observers import discrete_kalman
from flexlink.errors import DesignError
from flexlink.models.registry import load_model
from flexlink.rig.experiment import rig_controller
from flexlink.sim import discretize


def test_estimator_is_stable_and_unbiased_on_its_own_model():
    lin = load_model("lumped").linearize()
    est = discrete_kalman(lin, 1e-3)  # the rig's estimator: an Observer (current form)
    M, C = est.L, est.C
    Phi, Gam = discretize(lin.A, lin.B, 1e-3)[:2]
    Gam = Gam[:, 0]
    # error dynamics of the filter: e+ = (I - M C) Phi e+ ; independent eigenvalue check
    n = lin.n_states
    E = (np.eye(n) - M @ C) @ Phi
    assert np.max(np.abs(np.linalg.eigvals(E))) < 1.0
    # fed noise-free measurements of the model driven by a voltage, the estimate converges:
    # run the observer's own recursion xo+ = A xo + B [u; y], estimate x^ = C_est xo + D_est y
    x = np.zeros(n)
    xo = np.array([0.2, 0.0, 0.0, 0.0])  # wrong initial (prior) estimate
    for k in range(3000):
        u = 1.0 if k < 500 else 0.0
        y = np.asarray(C @ x)
        post = est.C_est @ xo + est.D_est @ y
        assert np.allclose(post, xo + M @ (y - C @ xo))  # the current estimate
        xo = est.A @ xo + est.B @ np.r_[u, y]
        x = Phi @ x + Gam * u
    # the prior estimate of the next sample equals the true next state
    assert np.allclose(xo, x, rtol=1e-6, atol=1e-7)  # initial error 0.2 rad decayed
    assert abs(x[0]) > 0.1  # the hub did move (the check is not trivially 0 = 0)


def test_lqg_on_the_virtual_rig_meets_the_tracking_target(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run-experiment", "--rig", "virtual", "--lqr", "--Q", "diag(150,1,1,3)", "--R",
                 "1", "--target-deg", "80", "--t-end", "5", "--out", str(out), "--estimator",
                 "kalman", "--json"]) == 0  # fmt: skip
    m = json.loads(capsys.readouterr().out)
    assert m["trip"] is None
    assert abs(m["steady_state_error_pct"]) < 3.0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["estimator"] == "kalman"


def test_kalman_lets_a_beam_designed_controller_run_on_the_rig(tmp_path, capsys):
    # the differentiator can only estimate theta, alpha and their rates; the filter
    # estimates every state of the design model
    args = ["run-experiment", "--rig", "virtual", "--model", "beam", "--model-set", "N=3",
            "--model-set", "params=consistent", "--lqr", "--Q", "diag(" + ",".join(["1"] * 14)
            + ")", "--R", "0.01", "--target-deg", "30", "--t-end", "2", "--json"]  # fmt: skip
    assert main(args + ["--out", str(tmp_path / "a")]) == 2
    assert "cannot be estimated on the rig" in capsys.readouterr().err
    assert main(args + ["--out", str(tmp_path / "b"), "--estimator", "kalman"]) == 0
    assert json.loads(capsys.readouterr().out)["trip"] is None


def test_estimator_and_controller_must_share_a_model():
    lin = load_model("lumped").linearize()
    other = load_model("beam", {"N": 2}).linearize()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=1.0).K, lin.states, "theta")
    with pytest.raises(DesignError, match="different models"):
        rig_controller(c, other, 1e-3, estimator="kalman")
