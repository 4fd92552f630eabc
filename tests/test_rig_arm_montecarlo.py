"""``flexlink montecarlo arm`` (issue 10 item 5): perturbed arm parameters, the closed loop
on the nonlinear arm, per-joint metrics with Table 5.1 per joint and per link."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import scipy.io as sio

import flexlink
from flexlink.cli import main
from flexlink.control.arm import arm_step
from flexlink.control.montecarlo_arm import arm_monte_carlo, arm_nominal_parameters

SETS = {"params": "2dsfl", "N": 2}
TG = {"theta_1": math.radians(20), "theta_2": math.radians(-10)}


def test_unperturbed_samples_equal_the_nominal_step():
    """perturb = 0: every sample is the nominal arm, so each distribution collapses onto
    ``step arm``'s (control/arm.py's own closed loop) metric."""
    mc = arm_monte_carlo(SETS, TG, "lqr", n=2, perturb=0.0, t_end=0.6, dt=2e-3, R=100.0)
    ref, _ = arm_step(SETS, TG, "lqr", t_end=0.6, dt=2e-3, R=100.0)
    for name in TG:
        for key in ("settling_time", "overshoot_pct", "max_deflection_deg", "rise_time"):
            d = mc["outputs"][name][key]
            want = ref["outputs"][name][key]
            if math.isfinite(want):
                assert d["min"] == pytest.approx(want, rel=1e-9, abs=1e-12)
                assert d["max"] == pytest.approx(want, rel=1e-9, abs=1e-12)
        assert mc["outputs"][name]["fraction_meeting_specs"] == float(
            ref["outputs"][name]["specs"]["passed"]
        )
    for k in (1, 2):
        assert mc["links"][f"alpha_{k}"]["max_deflection_deg"]["p50"] == pytest.approx(
            abs(ref["links"][f"alpha_{k}"]["max_deflection_deg"]), rel=1e-9
        )
    assert mc["fraction_meeting_specs"] == float(ref["passed"])
    assert mc["simulation"] == "nonlinear"


def test_nominal_values_are_the_labs():
    """The perturbed nominal values: EI_k = Ks_k L_k / 3 and the hub inertias J11, J21 as
    recorded in the lab's file (read here)."""
    lab = sio.loadmat(Path(flexlink.__file__).parent / "rig/data/2dsfl/lqr_full_10deg.mat")
    v = arm_nominal_parameters({"params": "2dsfl"}, ["EI", "J_rotor_2"])
    assert v["EI_1"] == pytest.approx(lab["Ks1"][0, 0] * lab["L1"][0, 0] / 3, rel=1e-12)
    assert v["EI_2"] == pytest.approx(lab["Ks2"][0, 0] * lab["L2"][0, 0] / 3, rel=1e-12)
    assert v["J_rotor_2"] == pytest.approx(lab["J21"][0, 0], rel=1e-12)
    assert set(v) == {"EI_1", "EI_2", "J_rotor_2"}


def test_perturbed_draws_spread_the_metrics():
    mc = arm_monte_carlo(SETS, TG, "lqr", n=3, perturb=0.3, t_end=0.6, dt=2e-3, R=100.0,
                         params=["J_rotor", "EI"], seed=4)  # fmt: skip
    d = mc["outputs"]["theta_1"]["rise_time"]
    assert d["max"] > d["min"]
    assert mc["parameters"] == ["J_rotor_1", "J_rotor_2", "EI_1", "EI_2"]  # as asked


def test_cli_json_and_bad_parameters(capsys):
    base = ["montecarlo", "arm", "--set", "params=2dsfl", "--set", "N=2", "--lqr", "--R", "100",
            "--target", "theta_1=20deg", "--n", "2", "--t-end", "0.3", "--dt", "0.002"]  # fmt: skip
    assert main([*base, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d["outputs"]) == {"theta_1"} and set(d["links"]) == {"alpha_1", "alpha_2"}
    assert d["n"] == 2 and 0.0 <= d["fraction_meeting_specs"] <= 1.0
    assert main([*base, "--params", "m_hub_1"]) == 2
    assert "m_hub_1" in capsys.readouterr().err
    assert main([*base, "--params", "wobble"]) == 2
    assert "wobble" in capsys.readouterr().err
    assert main([*base[:-6], "--target", "theta_3=5deg", "--n", "1"]) == 2
    assert "theta_3" in capsys.readouterr().err
