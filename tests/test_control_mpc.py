"""MPC: unconstrained = discrete LQR (python-control's dlqr), hard limits at every sample,
closed-loop cost no worse than clamped LQR, softening logged, the step --json contract."""

from __future__ import annotations

import csv
import json
import logging
import math

import control
import numpy as np
import pytest

from flexlink.control._sampled import run_sampled
from flexlink.control.mpc import mpc
from flexlink.models.registry import load_model
from flexlink.sim.linear import discretize


@pytest.fixture(scope="module")
def lin():
    return load_model("lumped").linearize().dense()


THESIS_Q = np.diag([150.0, 1.0, 1.0, 3.0])  # Appendix VI weights; LQR asks for ~17 V


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_unconstrained_mpc_equals_dlqr(lin, formulation):
    T = 1e-3
    c = mpc(lin, horizon=30, vmax=1e6, alpha_max_deg=None, Q=THESIS_Q, R=1.0, eps=1e-9,
            formulation=formulation)  # fmt: skip
    Phi, G = discretize(lin.A.toarray() if hasattr(lin.A, "toarray") else lin.A, lin.B, T)
    K, _, _ = control.dlqr(np.asarray(Phi), np.asarray(G), THESIS_Q, np.eye(1))
    rng = np.random.default_rng(1)
    r = math.radians(80.0)
    xs = np.array([r, 0.0, 0.0, 0.0])
    for _ in range(10):
        x = xs + rng.normal(scale=[0.5, 0.05, 2.0, 5.0])
        u, info = c.solve(x, r)
        assert info["ok"]
        np.testing.assert_allclose(u, -K @ (x - xs), atol=1e-6, rtol=0)


def _cost(res, Q, R, r):
    xt = res.x - np.array([r, 0, 0, 0])
    return float(np.einsum("ki,ij,kj->", xt, Q, xt) + np.sum(res.u[:, 0] ** 2) * R)


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_limits_hold_and_cost_no_worse_than_clamped_lqr(lin, formulation):
    r = math.radians(80.0)
    # the deflection limit is active during the swing (it also keeps V below 10 V here)
    c = mpc(lin, horizon=50, vmax=10.0, alpha_max_deg=10.0, Q=THESIS_Q, R=1.0,
            formulation=formulation)  # fmt: skip
    res = run_sampled(lin, c, r, t_end=2.0, vmax=10.0)
    tol_u, tol_a = 1e-6, math.radians(1e-4)
    assert np.max(np.abs(res.extra["u_cmd"])) <= 10.0 + tol_u
    assert np.max(np.abs(res.output("alpha"))) <= math.radians(10.0) + tol_a
    assert np.max(np.abs(res.output("alpha"))) > math.radians(9.99)  # so was the deflection
    assert res.meta["clamped_samples"] == 0
    # cost: voltage limit only, MPC vs the dlqr gain clipped at 10 V (a heavier hub weight:
    # at 1 kHz the discrete LQR of the thesis's weights asks for only 8.2 V)
    Qh = np.diag([600.0, 1.0, 1.0, 3.0])
    c2 = mpc(lin, horizon=50, vmax=10.0, alpha_max_deg=None, Q=Qh, R=1.0,
             formulation=formulation)  # fmt: skip
    res_mpc = run_sampled(lin, c2, r, t_end=2.0, vmax=10.0)
    assert np.max(np.abs(res_mpc.extra["u_cmd"])) > 9.99  # the voltage limit is active
    assert np.max(np.abs(res_mpc.extra["u_cmd"])) <= 10.0 + tol_u
    assert res_mpc.meta["clamped_samples"] == 0

    from flexlink.control.controller import StateFeedback

    sf = StateFeedback(c2.K, lin.states, "theta", kind="dlqr")
    res_lqr = run_sampled(lin, sf.controller(lin).discretize(1e-3), r, t_end=2.0, vmax=10.0)
    assert res_lqr.meta["clamped_samples"] > 0  # the LQR needed clamping
    assert _cost(res_mpc, Qh, 1.0, r) <= _cost(res_lqr, Qh, 1.0, r) * (1 + 1e-9)


def test_infeasible_deflection_limit_is_softened_and_logged(lin, caplog):
    c = mpc(lin, horizon=20, vmax=10.0, alpha_max_deg=1.0)
    x0 = np.array([0.0, math.radians(5.0), 0.0, 0.0])  # already beyond the limit
    c.reset(x0, np.zeros(1))
    with caplog.at_level(logging.WARNING, logger="flexlink.control.mpc"):
        u = c.step(0.0, x0, np.array([0.0]))
    assert np.isfinite(u).all() and abs(u[0]) <= 10.0
    assert c.softened_samples == 1 and c.events[0]["event"] == "softened"
    assert "softened" in caplog.text


def test_step_mpc_json_contract(tmp_path, capsys):
    from flexlink.cli import main

    f = tmp_path / "mpc.csv"
    argv = ["step", "lumped", "--mpc", "--vmax", "10", "--alpha-max-deg", "10",
            "--target-deg", "80", "--t-end", "5", "--json", "--csv", str(f)]  # fmt: skip
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    for k in ("rise_time", "settling_time", "overshoot_pct", "steady_state_error_pct",
              "max_deflection_deg", "peak_voltage", "flags", "specs"):  # fmt: skip
        assert k in d
    assert set(d["solve_time_s"]) == {"median", "max"}
    assert 0 < d["solve_time_s"]["median"] <= d["solve_time_s"]["max"]
    assert d["clamped_samples"] == 0
    assert d["peak_voltage"] <= 10.0 + 1e-6 and abs(d["max_deflection_deg"]) <= 10.0 + 1e-4
    with open(f, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {"t", "V", "u_cmd"} <= set(rows[0])
    # the applied voltage is the commanded one (no clamping was needed)
    assert max(abs(float(r["V"]) - float(r["u_cmd"])) for r in rows) == 0.0


@pytest.fixture(scope="module")
def beam10():
    return load_model("beam", {"N": 10}).linearize().dense()


def test_reduced_prediction_model_keeps_the_slow_modes_exactly(beam10):
    # modal truncation keeps the plant's own eigenvalues below the cutoff (reference: the
    # eigenvalues of the full A) and nothing else
    c = mpc(beam10, horizon=10, vmax=10.0, alpha_max_deg=10.0, rate_hz=1000.0)
    w_cut = math.pi * 1000.0
    ev_full = np.linalg.eigvals(np.asarray(beam10.A, float))
    slow = np.sort_complex(ev_full[np.abs(ev_full) <= w_cut])
    ev_red = np.sort_complex(np.linalg.eigvals(c.reduction.A11))
    assert c.n_model == slow.size < beam10.n_states
    np.testing.assert_allclose(ev_red, slow, rtol=1e-8, atol=1e-8)
    info = c.to_dict()["prediction_model"]
    assert info["reduced"] and info["states"] == slow.size
    assert info["slowest_dropped_rad_s"] > w_cut >= info["fastest_kept_rad_s"]
    # the full-model MPC has all 42 states
    assert mpc(beam10, horizon=10, cutoff_hz=None).n_model == beam10.n_states


def test_reduced_mpc_limits_hold_on_the_full_beam(beam10):
    # the limits are imposed on the reduced model; checked here on the full 42-state plant
    r = math.radians(80.0)
    c = mpc(beam10, horizon=50, vmax=10.0, alpha_max_deg=10.0)
    res = run_sampled(beam10, c, r, t_end=0.6, vmax=10.0)
    assert res.meta["clamped_samples"] == 0
    assert np.max(np.abs(res.extra["u_cmd"])) <= 10.0 + 1e-6
    a = np.abs(res.output("alpha"))
    assert a.max() <= math.radians(10.0) + math.radians(1e-3)
    assert a.max() > math.radians(9.9)  # the limit was active
    assert c.fallback_samples == 0


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_hard_problem_first_move_matches_an_independent_qp_solver(lin, formulation):
    """On the samples where the deflection limit is active, the first move OSQP returns
    (the hard problem, without slack variables) equals scipy's SLSQP on the same QP."""
    from scipy.optimize import minimize

    c = mpc(lin, horizon=20, vmax=10.0, alpha_max_deg=10.0, formulation=formulation)
    c.reset(np.zeros(4), np.zeros(1))
    res = run_sampled(lin, c, math.radians(80.0), t_end=0.05, vmax=10.0)
    N = c.horizon
    Phi, G = c.Phi, c.G[:, 0]
    Qbar = [c.Q_model] * (N - 1) + [c.P]
    am = c.alpha_max - c._backoff_a
    vb = c.vmax - c._backoff_u
    checked = active = 0
    for k in (2, 5, 10, 20, 30):
        x0 = res.x[k]
        c._plan = None  # a cold solve of this sample
        u_osqp, info = c.solve(x0, math.radians(80.0))
        x0t = c.model_state(x0) - c._xs

        def pred(U, x0t=x0t):
            xs, x = [], x0t
            for j in range(N):
                x = Phi @ x + G * U[j]
                xs.append(x)
            return xs

        def cost(U):
            return sum(xk @ Qk @ xk for xk, Qk in zip(pred(U), Qbar, strict=True)) + float(
                c.R[0, 0]
            ) * (U @ U)

        cons = [{"type": "ineq", "fun": lambda U: am - np.array([c.c_alpha @ (xk + c._xs) for xk in pred(U)])},
                {"type": "ineq", "fun": lambda U: am + np.array([c.c_alpha @ (xk + c._xs) for xk in pred(U)])}]  # fmt: skip
        bounds = [(-vb - c._us[0], vb - c._us[0])] * N
        ref = minimize(cost, np.zeros(N), method="SLSQP", bounds=bounds, constraints=cons,
                       options={"maxiter": 500, "ftol": 1e-12})  # fmt: skip
        assert ref.success, ref.message
        assert not info["softened"]
        assert u_osqp[0] == pytest.approx(ref.x[0] + c._us[0], abs=2e-3 * c.vmax)
        alpha = [abs(c.c_alpha @ (xk + c._xs)) for xk in pred(ref.x)]
        active += max(alpha) > am - 1e-6
        checked += 1
    assert checked == 5 and active >= 3  # the deflection limit binds on most of them
