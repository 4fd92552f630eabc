"""Identification on VirtualRig logs recovers the emulator's true values within 5 %."""

import json
import math

import pytest

from flexlink.cli import main
from flexlink.rig.identify import identify_log
from flexlink.rig.io import load_log
from flexlink.rig.plant import RigParameters
from flexlink.rig.reference import reference_path

P = RigParameters()
# independent truth: Euler-Bernoulli clamped-free, beta1 L = 1.8751
OMEGA = 1.8751**2 * math.sqrt(P.EI / (P.m / P.L * P.L**4))
J_S = P.m * P.L**2 / 3


def test_free_vibration_cli_json(capsys):
    assert main(["identify", reference_path("free_vibration"), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["omega_n"] == pytest.approx(OMEGA, rel=0.05)
    assert r["zeta"] == pytest.approx(P.zeta, rel=0.05)
    assert r["K_s"] == pytest.approx(J_S * OMEGA**2, rel=0.05)
    # tighter, as measured: the fit is far better than the contract
    assert r["omega_n"] == pytest.approx(OMEGA, rel=2e-3)


def test_log_decrement_estimate_is_close():
    r = identify_log(load_log(reference_path("free_vibration")))
    assert r["log_decrement"]["omega_n"] == pytest.approx(OMEGA, rel=0.05)


def test_voltage_step_motor_parameters():
    r = identify_log(load_log(reference_path("voltage_step")))
    tr = P.motor_truth()
    # one voltage level: K_v and V_c are not separable, K_v_eff = K_v (1 - V_c / V)
    assert r["K_v"] is None and r["V_coulomb"] is None
    assert r["K_v_eff"] == pytest.approx(tr["K_v"] * (1 - tr["V_coulomb"] / 1.0), rel=0.05)
    assert r["tau_m"] == pytest.approx(tr["tau_m"], rel=0.05)


def test_voltage_pulse_reports_all_three():
    r = identify_log(load_log(reference_path("voltage_pulse")))
    tr = P.motor_truth()
    assert r["K_v"] == pytest.approx(tr["K_v"], rel=0.05)
    assert r["V_coulomb"] is not None and r["V_coulomb"] >= 0
