"""PID family: closed loop against the hand-derived characteristic polynomial, the sampled
law against the ZOH-discretised continuous law, anti-windup, automatic tuning, the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexlink.control._sampled import step_of
from flexlink.control.pid import PID, tune_pid
from flexlink.core.linear import LinearModel
from flexlink.errors import DesignError
from flexlink.sim.closed_loop import closed_loop_matrices
from flexlink.sim.options import StepOptions

# Lumped model written by hand in its physical form (thesis Sec. 3.1 / Appendix I):
#   θ'' =  a α − b θ' + g V
#   α'' = −c α + b θ' − g V
# (a = Ks/Jeq, c = Ks (Jeq + Js)/(Jeq Js), b = back-EMF damping / Jeq, g = motor gain / Jeq)
Ks, Jeq, Js = 1.3, 9.76e-5, 0.0038274
Rm, kt, km, Kg, eg, em = 2.6, 0.0077, 0.0077, 70.0, 0.9, 0.69
A_ = Ks / Jeq
C_ = Ks * (Jeq + Js) / (Jeq * Js)
G_ = eg * Kg * em * kt / Rm / Jeq
B_ = (0.015 + eg * Kg**2 * em * kt * km / Rm) / Jeq


def hand_plant() -> LinearModel:
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, A_, -B_, 0], [0, -C_, B_, 0]], float)
    B = np.array([[0], [0], [G_], [-G_]], float)
    return LinearModel(
        A,
        B,
        np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]]),
        np.zeros((2, 1)),
        states=["theta", "alpha", "theta_dot", "alpha_dot"],
        inputs=["V"],
        outputs=["theta", "alpha"],
        roles={"hub_angle": "theta", "tip_deflection": "alpha"},
    )


def hand_polynomial(kp, ki, kd, ka, wf):
    """Hand derivation: θ/V = g (s² + c − a)/Den, α/V = −g s²/Den,
    Den = s (s³ + b s² + c s + b (c − a)); with C_θ = kp + ki/s + kd ωf s/(s + ωf) and
    u = C_θ (r − θ) − k_α α, the closed loop is s (s+ωf) [Den + C_θ N_θ + k_α N_α] = 0."""
    P = np.polynomial.polynomial
    den = P.polymul([0, 1], [B_ * (C_ - A_), C_, B_, 1])
    nth = np.array([G_ * (C_ - A_), 0, G_])
    nal = np.array([0, 0, -G_])
    s_sf = [0, wf, 1]  # s (s + wf) ascending: wf s + s²
    term_c = P.polyadd(P.polymul([ki, kp], [wf, 1]), [0, 0, kd * wf])
    char = P.polyadd(P.polymul(s_sf, den), P.polymul(term_c, nth))
    char = P.polyadd(char, P.polymul([0, ka * wf, ka], nal))  # k_α s (s + ωf) N_α
    return char[::-1] / char[-1]  # descending, monic


@pytest.mark.parametrize(
    "kp,ki,kd,ka", [(4.0, 1.5, 0.1, -8.0), (2.7, 0.3, 0.002, 0.0), (6.0, 5.0, 0.3, 12.0)]
)
def test_closed_loop_matches_hand_polynomial(kp, ki, kd, ka):
    plant = hand_plant()
    c = PID(kp=kp, ki=ki, kd=kd, k_alpha=ka, derivative_filter_hz=50.0)
    Acl, *_ = closed_loop_matrices(plant, c.linear_controller(plant))
    got = np.poly(np.linalg.eigvals(Acl)).real
    want = hand_polynomial(kp, ki, kd, ka, 2 * math.pi * 50.0)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-6 * np.abs(want).max())


def test_sampled_law_equals_zoh_of_continuous_law():
    """PID.step reproduces the continuous law discretised by flexlink.sim (ZOH)."""
    plant = hand_plant()
    c = PID(kp=4.0, ki=2.0, kd=0.1, k_alpha=-8.0, derivative_filter_hz=40.0, rate_hz=500.0)
    lc = c.linear_controller(plant).discretize(c.dt)
    rng = np.random.default_rng(0)
    c.reset(np.zeros(2), np.zeros(1))
    xc = np.zeros(lc.n_c)
    for _ in range(200):
        y = rng.normal(size=2)
        r = rng.normal(size=1)
        u = c.step(0.0, y, r)
        u_ref = lc.C @ xc + lc.D_r @ r + lc.D_y @ y
        xc = lc.A @ xc + lc.B_r @ r + lc.B_y @ y
        np.testing.assert_allclose(u, u_ref, rtol=1e-10, atol=1e-10)


def test_anti_windup_limits_overshoot_under_saturation():
    plant = hand_plant()
    kw = dict(kp=4.0, ki=20.0, kd=0.1, k_alpha=-8.0)
    _, with_aw = step_of(
        plant, PID(**kw, u_max=3.0), StepOptions.from_deg(80.0, t_end=4.0, vmax=3.0)
    )
    _, without = step_of(
        plant, PID(**kw, u_max=None), StepOptions.from_deg(80.0, t_end=4.0, vmax=3.0)
    )
    assert with_aw.overshoot_pct < 0.5 * without.overshoot_pct


def test_tune_pid_meets_table_5_1_on_lumped(lumped_lin):
    res = tune_pid(lumped_lin)
    assert res.feasible and res.specs.passed
    # re-simulate the returned gains with the sample loop: the reported metrics hold
    _, m = step_of(lumped_lin, res.controller, StepOptions.from_deg(80.0, t_end=3.0))
    for k in ("settling_time", "overshoot_pct", "max_deflection_deg", "peak_voltage"):
        assert m.to_dict()[k] == pytest.approx(res.metrics[k], rel=1e-6, abs=1e-9)
    assert max(res.poles.real) < 0


def test_invalid_pid_inputs():
    with pytest.raises(DesignError, match="Nyquist"):
        PID(kp=1.0, derivative_filter_hz=600.0, rate_hz=1000.0)
    with pytest.raises(DesignError, match="kp"):
        PID(kp=float("nan"))
    with pytest.raises(DesignError, match="form"):
        tune_pid(hand_plant(), form="pdq")


@pytest.fixture(scope="module")
def lumped_lin():
    from flexlink.models.registry import load_model

    return load_model("lumped").linearize().dense()


def test_cli_design_pid_auto_json(capsys):
    from flexlink.cli import main

    assert main(["design", "lumped", "--pid", "--auto", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d["pid"]) == {"kp", "ki", "kd", "k_alpha", "derivative_filter_hz", "rate_hz"}
    assert d["feasible"] is True and d["specs"]["passed"] is True
    for key in ("K", "specs", "metrics", "feasible", "closed_loop_eigenvalues", "controller"):
        assert key in d
    assert d["kind"] == "pid"
    # the gains reproduce the metrics through the given-gains path of the CLI
    p = d["pid"]
    args = ["step", "lumped", "--pid", "--kp", str(p["kp"]), "--kd", str(p["kd"]), "--json",
            "--ki", str(p["ki"]), "--k-alpha", str(p["k_alpha"]), "--t-end", "3"]  # fmt: skip
    assert main(args) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["specs"]["passed"] is True
    assert s["settling_time"] == pytest.approx(d["metrics"]["settling_time"], rel=1e-6)


def test_cli_rejects_bad_combinations(capsys):
    from flexlink.cli import main

    assert main(["design", "lumped", "--kp", "3"]) == 2
    assert "--kp needs --pid" in capsys.readouterr().err
    assert main(["design", "lumped", "--pid", "--lqr"]) == 2
    assert main(["design", "lumped", "--pid"]) == 2
    assert main(["step", "lumped", "--mpc", "--hinf"]) == 2
