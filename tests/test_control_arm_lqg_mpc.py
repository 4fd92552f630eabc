"""Arm LQG and MPC (issue 10 item 5, issue 12 item 5) against independent references.

- LQG with (nearly) noise-free measurements and a fast observer approaches the LQR
  (the separation principle: the estimate converges to the state);
- MPC without active constraints equals the LQR with the Riccati terminal cost
  (the finite-horizon problem with terminal cost ``S`` is the infinite-horizon one);
- with an active input limit, the limit holds at every sample;
- the modal reduction keeps the exact natural frequencies of the linearisation.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexlink.cli import main
from flexlink.control.arm import ArmLQG, ArmLQR, arm_closed_loop, reduce_arm
from flexlink.control.arm_mpc import ArmMPC
from flexlink.errors import DesignError

SETS = {"N": 2, "zeta": 0.02, "J_stator_2": 0.01}
TARGETS = {"theta_1": np.deg2rad(30.0), "theta_2": np.deg2rad(-20.0)}


def test_reduction_keeps_the_linearisation_frequencies():
    from flexlink.models.registry import load_model

    lin = load_model("arm", {"N": 8}).linearize()  # undamped: eigenvalues ±jω of A
    red = reduce_arm(lin, 1e-3)
    ev = np.linalg.eigvals(np.asarray(lin.A))
    # two rigid modes (a double 0 each, by hand: both joints driven, no spring on them)
    w_ref = np.r_[0.0, 0.0, np.sort(ev.imag[ev.imag > 1e-6])]
    kept = red.omegas
    assert np.allclose(kept, w_ref[: kept.size], rtol=1e-7, atol=1e-5)
    assert kept.max() <= np.pi / 2e-3 < w_ref[kept.size]
    # and the reduced model's own eigenvalues are ±jω of the kept modes
    er = np.linalg.eigvals(red.A)
    assert np.allclose(np.sort(er.imag[er.imag > 1e-6]), kept[2:], rtol=1e-7)


def test_lqg_with_fast_observer_approaches_lqr():
    # the estimator's model is the linearisation, the plant nonlinear: the gap closes as
    # the filter trusts the (noise-free) sensors more than its model
    lqr = ArmLQR(SETS, TARGETS)
    r0 = arm_closed_loop(lqr, t_end=1.0, dt=1e-3)
    gaps = []
    for kw in ({}, {"encoder_noise": 1e-7, "gauge_noise": 1e-7, "state_noise": 1.0}):
        lqg = ArmLQG(SETS, TARGETS, **kw)
        assert lqg.sensors == ["theta_1", "theta_2", "alpha_1", "alpha_2"]
        assert np.max(np.abs(lqg.observer_poles)) < 1.0
        r = arm_closed_loop(lqg, t_end=1.0, dt=1e-3)
        assert r.message is None
        gaps.append(max(np.max(np.abs(r.outputs[k] - r0.outputs[k])) / abs(TARGETS[k])
                        for k in TARGETS))  # fmt: skip
    assert gaps[1] < 0.6 * gaps[0] and gaps[1] < 1e-2


def test_mpc_without_active_constraints_is_the_lqr():
    c = ArmMPC(SETS, TARGETS, horizon=20, u_max=1e6, alpha_max=None, eps=1e-12, max_iter=400000)
    rng = np.random.default_rng(1)
    for _ in range(3):
        z0 = 1e-2 * rng.standard_normal(c.Phi.shape[0])
        du, info = c.solve(z0)
        assert info["ok"]
        ref = -c.lqr.K_design @ z0
        assert np.allclose(du, ref, rtol=1e-6, atol=1e-6 * np.max(np.abs(ref)))


def test_mpc_input_limit_holds_at_every_sample():
    c = ArmMPC(SETS, TARGETS, horizon=20, u_max=0.5)
    r = arm_closed_loop(c, t_end=0.3, dt=1e-3)
    assert r.message is None
    assert np.max(np.abs(r.u)) <= 0.5 + 1e-9
    assert np.max(np.abs(r.u)) > 0.49  # the limit is active on this step
    assert c.clamped_samples == 0 and c.fallback_samples == 0
    assert len(c.solve_times) == r.t.size


def test_step_arm_mpc_json_shape(capsys):
    argv = ["step", "arm", "--mpc", "--horizon", "10", "--umax", "2", "--t-end", "0.2", "--json",
            "--set", "N=2", "--set", "zeta=0.02", "--set", "J_stator_2=0.01",
            "--target", "theta_1=30deg", "--target", "theta_2=-20deg"]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["solve_time_s"]) == {"median", "max"}
    assert out["clamped_samples"] == 0
    assert set(out["outputs"]) == {"theta_1", "theta_2"}
    assert all(u["limit"] == 2.0 and u["peak"] <= 2.0 + 1e-9 for u in out["inputs"].values())


def test_design_arm_lqg_json_and_bad_options(capsys):
    argv = ["design", "arm", "--lqg", "--json", "--set", "N=2", "--target", "theta_1=10deg"]
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["kind"] == "lqg" and d["stable"] is True
    assert d["sensors"] == ["theta_1", "theta_2", "alpha_1", "alpha_2"]
    assert np.shape(d["L"]) == (d["design_model"]["design_states"], 4)
    assert main(["design", "arm", "--lqr", "--input-noise", "1", "--target", "theta_1=1deg"]) == 2
    assert "--lqg" in capsys.readouterr().err
    assert main(["step", "lumped", "--lqg"]) == 2
    assert "run-experiment --estimator kalman" in capsys.readouterr().err
    with pytest.raises(DesignError, match="noise"):
        ArmLQG(SETS, TARGETS, encoder_noise=0.0)


def test_design_2dsfl_arm_does_not_crash(capsys):
    # the Krylov matrix of this 68-state arm overflows; the staircase decides
    assert main(["design", "arm", "--set", "params=2dsfl", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["controllability"]["controllable"] and d["controllability"]["rank"] == 68
    assert d["controllability"]["raw_rank"] is None
    # a free elbow: no torque acts on it, its conjugate momentum is conserved (rank 67)
    assert main(["design", "arm", "--set", "params=2dsfl", "--set", "joint_2=free", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert not d["controllability"]["controllable"] and d["controllability"]["rank"] == 67


def test_bench_controllers_arm_json_shape(capsys):
    argv = ["bench-controllers", "arm", "--set", "N=2", "--set", "zeta=0.02",
            "--set", "J_stator_2=0.01", "--only", "lqr,mpc", "--t-end", "0.15", "--json"]  # fmt: skip
    assert main(argv) == 0
    b = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in b["controllers"]] == ["LQR", "MPC"]
    assert b["perturbations"] == ["stiffness x 0.7", "stiffness x 1.3", "payload +25 g",
                                  "payload +50 g"]  # fmt: skip
    for r in b["controllers"]:
        assert {"name", "kind", "metrics", "specs", "worst_case", "time_per_sample_s"} <= set(r)
        for key in ("settling_time", "overshoot_pct", "steady_state_error_pct",
                    "max_deflection_deg", "peak_input"):  # fmt: skip
            assert {"value", "limit", "pass"} <= set(r["specs"][key])
            worst, nominal = (
                float(v) for v in (r["worst_case"][key]["value"], r["specs"][key]["value"])
            )
            assert worst >= abs(nominal) - 1e-12
        assert set(r["joints"]) == {"theta_1", "theta_2"} and len(r["cases"]) == 4
        # the worst joint's settling time is the larger of the two joints'
        ts = [r["joints"][j]["settling_time"] for j in ("theta_1", "theta_2")]
        assert float(r["metrics"]["settling_time"]) == pytest.approx(max(float(t) for t in ts))
    mpc = b["controllers"][1]
    assert mpc["specs"]["peak_input"]["value"] <= 1.0 + 1e-9  # MPC keeps |tau| <= 5 N m
    assert mpc["clamped_samples"] == 0


def test_bench_controllers_arm_out_writes_the_table_and_figure(tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["bench-controllers", "arm", "--set", "N=2", "--set", "zeta=0.02",
            "--set", "J_stator_2=0.01", "--only", "pd,lqr", "--t-end", "0.15",
            "--target", "theta_1=30deg", "--target", "theta_2=-20deg"]  # fmt: skip
    assert main([*argv, "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in out.iterdir()) == [
        "bench.csv", "bench.json", "bench.png", "bench.txt"]  # fmt: skip
    written = json.loads((out / "bench.json").read_text())
    assert written == printed and "run" not in written["controllers"][0]
    # the starting pose: De Luca's arm starts straight (both joints at 0)
    assert written["initial_deg"] == {"theta_1": 0.0, "theta_2": 0.0}
    import pandas as pd

    df = pd.read_csv(out / "bench.csv")
    # one row per controller and plant: nominal + the four perturbed plants
    assert list(df["name"]) == ["joint PD"] * 5 + ["LQR"] * 5
    assert list(df["case"][:5]) == ["nominal", *written["perturbations"]]
    lqr = written["controllers"][1]
    row = df[(df["name"] == "LQR") & (df["case"] == "payload +50 g")].iloc[0]
    case = lqr["cases"][3]
    assert case["label"] == "payload +50 g"
    assert row["settling_time"] == pytest.approx(float(case["specs"]["settling_time"]["value"]))
    assert (out / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "bench.txt").read_text().startswith("controller")
    # --out naming a file: exit 2 before the bench runs, the file untouched
    f = tmp_path / "afile"
    f.write_text("keep")
    assert main([*argv, "--out", str(f)]) == 2
    assert "not a directory" in capsys.readouterr().err and f.read_text() == "keep"


def test_bench_controllers_arm_on_the_emulated_rig(capsys):
    argv = ["bench-controllers", "arm", "--set", "params=2dsfl", "--set", "N=2", "--rig",
            "virtual", "--only", "mpc", "--no-perturb", "--t-end", "0.1", "--json"]  # fmt: skip
    assert main(argv) == 0
    b = json.loads(capsys.readouterr().out)
    rig = b["controllers"][0]["rig"]
    assert b["rig"] == "virtual" and rig["rate_hz"] == 500.0 and rig["trip"] is None
    # the MPC holds the 1 A limit on the rig too (the rig's own clamp is 2 A)
    assert rig["specs"]["peak_input"]["value"] <= 1.0 + 1e-9 and rig["n_clamped"] == 0
    assert set(rig["joints"]) == {"theta_1", "theta_2"}


def test_full_linearisation_check_predicts_the_nonlinear_blow_up(capsys):
    # De Luca's arm as published (undamped, no elbow stator inertia): the Kalman filter
    # reads link 1's stiff tip rotation (~1e4 rad/s, far above Nyquist) through theta_2;
    # the full-linearisation check flags the spillover, and the nonlinear loop blows up
    tg = ["--target", "theta_1=30deg", "--target", "theta_2=-20deg"]
    assert main(["design", "arm", "--lqg", "--json", *tg]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["stable"] is True and d["full_linearisation"]["stable"] is False
    assert main(["step", "arm", "--lqg", "--t-end", "0.2", "--json", *tg]) == 1
    assert "blew up" in json.loads(capsys.readouterr().out)["message"]
    # the LQR on the same arm: stable on the full linearisation and on the nonlinear arm
    assert main(["design", "arm", "--lqr", "--json", *tg]) == 0
    assert json.loads(capsys.readouterr().out)["full_linearisation"]["stable"] is True


def test_mpc_deflection_limit_first_move_matches_an_independent_qp_solver():
    """With deflection limits, a sample whose hard problem is feasible gets the first
    move of that problem (solved on its instance without slack variables): scipy's
    SLSQP on the same QP gives the same, with the input limit binding on the first
    samples (a deflection limit binding on a feasible sample did not occur on this
    arm's steps: where it binds, the hard problem is infeasible and the softened one
    is solved)."""
    c = ArmMPC(SETS, TARGETS, horizon=8, u_max=0.5, alpha_max=np.deg2rad(3.0))
    r = arm_closed_loop(c, t_end=0.1, dt=1e-3)
    assert r.message is None
    N, m = c.horizon, c.G.shape[1]
    checked = binding = 0
    for k in (1, 5, 20, 40):
        z0 = c.lqr.reduction.T @ (r.x[k] - c.x_star)
        c._plan = None
        du, info = c.solve(z0)
        assert info["ok"] and info["slack"] == 0.0
        ref = _slsqp_plan(c, z0)
        scale = np.max(np.abs(ref[:m])) + 1e-3 * np.max(c.u_max)
        assert np.allclose(du, ref[:m], atol=2e-3 * scale)
        binding += np.max(np.abs(ref + np.tile(c.u_star, N))) > 0.5 - 1e-6
        checked += 1
    assert checked == 4 and binding >= 2


def _slsqp_plan(c, z0):
    """The hard MPC problem of ``c`` at ``z0`` written out from its prediction model and
    weights (not from its QP matrices) and solved by scipy's SLSQP: the inputs ``ũ``."""
    from scipy.optimize import minimize

    N, m = c.horizon, c.G.shape[1]
    am = c.alpha_max - 10 * c.eps

    def pred(U):
        zs, z = [], z0
        for j in range(N):
            z = c.Phi @ z + c.G @ U[j * m : (j + 1) * m]
            zs.append(z)
        return zs

    def cost(U):
        zs = pred(U)
        out = sum(z @ c.Q @ z for z in zs[:-1]) + zs[-1] @ c.S @ zs[-1]
        return out + sum(U[j * m : (j + 1) * m] @ c.R @ U[j * m : (j + 1) * m] for j in range(N))

    def alphas(U):
        return np.concatenate([c.c_alpha @ z + c.alpha_star for z in pred(U)])

    cons = [{"type": "ineq", "fun": lambda U: am - alphas(U)},
            {"type": "ineq", "fun": lambda U: am + alphas(U)}]  # fmt: skip
    bounds = [(-c.u_max[i % m] - c.u_star[i % m], c.u_max[i % m] - c.u_star[i % m])
              for i in range(N * m)]  # fmt: skip
    ref = minimize(cost, np.zeros(N * m), method="SLSQP", bounds=bounds, constraints=cons,
                   options={"maxiter": 2000, "ftol": 1e-15})  # fmt: skip
    assert ref.success, ref.message
    return ref.x


def test_mpc_tight_deflection_limit_gets_the_optimum_at_every_sample():
    """A 1° deflection limit at horizon 20 (the hard problem feasible throughout): every
    sample is solved, none falls back to the previous plan, and the first moves equal
    SLSQP's on the samples where the limit shapes the plan. (With the QP in ũ itself,
    OSQP stopped at 20,000 iterations on 10 of 200 samples and its "solved inaccurate"
    first moves were up to 46 % of the torque limit off; whitened inputs fixed both.)"""
    c = ArmMPC(SETS, TARGETS, horizon=20, alpha_max=np.deg2rad(1.0))
    r = arm_closed_loop(c, t_end=0.2, dt=1e-3)
    assert r.message is None
    assert c.fallback_samples == 0 and c.softened_samples == 0
    m = c.G.shape[1]
    for k in (63, 70, 77, 84, 140):
        z0 = c.lqr.reduction.T @ (r.x[k] - c.x_star)
        c._plan = None
        du, info = c.solve(z0)
        assert info["ok"] and info["slack"] == 0.0
        ref = _slsqp_plan(c, z0)
        assert np.max(np.abs(du - ref[:m])) <= 2e-3 * np.max(c.u_max), k


def test_mpc_reset_with_the_initial_state_plans_the_first_sample():
    """``reset(x0)`` solves the first problem when the loop is armed; the first sample's
    move is that of a cold solve at the same state."""
    c = ArmMPC(SETS, TARGETS, horizon=20)
    x0 = c.model.system.initial_state()
    cold = ArmMPC(SETS, TARGETS, horizon=20)
    du, info = cold.solve(c.lqr.reduction.T @ (x0 - c.x_star))
    c.reset(x0, np.zeros(0))
    assert c._plan is not None and c.solve_times == [] and c.fallback_samples == 0
    u = c.step(0.0, x0, np.zeros(0))
    assert info["ok"]
    np.testing.assert_allclose(
        u, np.clip(c.u_star + du, -c.u_max, c.u_max), atol=1e-4 * np.max(c.u_max)
    )


def test_step_arm_mpc_without_targets_says_how(capsys):
    assert main(["step", "arm", "--mpc", "--t-end", "0.1", "--set", "N=2"]) == 2
    err = capsys.readouterr().err
    assert "'arm' has 2 inputs" in err and "--target theta_1=30deg" in err
    assert "Traceback" not in err
