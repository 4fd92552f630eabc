"""H-inf / H2: the weighted closed loop's norm by an independent frequency sweep, balanced
truncation within its error bound, sampled closed loop stable, the CLI."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from flexlink.control._sampled import step_of
from flexlink.control.hinf import h2, hinf
from flexlink.errors import DesignError
from flexlink.models.registry import load_model
from flexlink.sim.options import StepOptions


@pytest.fixture(scope="module")
def lin():
    return load_model("lumped").linearize().dense()


@pytest.fixture(scope="module")
def design(lin):
    return hinf(lin)


def _peak_gain(sys, w):
    """max over w of the largest singular value of sys(jw) (numpy, independent of slycot)."""
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    best = 0.0
    for wk in w:
        H = C @ np.linalg.solve(1j * wk * np.eye(n) - A, B) + D
        best = max(best, float(np.linalg.svd(H, compute_uv=False)[0]))
    return best


def test_closed_loop_norm_below_gamma(design):
    CL = design.P.lft(design.K_full)
    assert np.max(np.linalg.eigvals(np.asarray(CL.A)).real) < 0
    w = np.logspace(-4, 10, 3000)
    peak = _peak_gain(CL, w)
    # the controller is synthesised for the bound gamma (1 % above the optimum): the
    # closed loop's H-inf norm is below it by theory; a sweep can only underestimate it.
    # Measured on lumped: peak 1.07493 vs gamma 1.07508 (optimum 1.06443)
    assert peak <= design.gamma * (1 + 1e-9)
    assert peak > 0.98 * design.gamma  # the sweep sees the peak region (not a vacuous bound)
    assert design.gamma == pytest.approx(1.01 * design.info["gamma_optimal"], rel=1e-12)


def test_hinf_controller_is_well_conditioned(design):
    # at the optimum, SB10AD's controller has a pole near -5e8 rad/s and, with some
    # rounding (an AMD EPYC here), an unstable weighted loop; 1 % above it, every
    # controller pole is slower than the 1 kHz Nyquist frequency (nothing to residualize)
    poles = np.linalg.eigvals(np.asarray(design.K_full.A))
    assert np.all(poles.real < 0) and np.max(np.abs(poles)) < np.pi * 1000.0
    assert design.info["residualized_fast_modes"] == 0


def test_balanced_truncation_within_error_bound(lin):
    d_full = hinf(lin)
    d_red = hinf(lin, order=2)
    assert d_red.K.nstates == 2
    # the residualized controller that was truncated, and its Hankel singular values
    from flexlink.control.hinf import _residualize_fast

    Kr, _ = _residualize_fast(d_full.K_full, np.pi * 1000.0)
    hsv = np.sort(np.asarray(control.hsvd(Kr)))[::-1]
    bound = 2 * hsv[2:].sum()
    diff = control.ss(
        np.block([[np.asarray(Kr.A), np.zeros((Kr.nstates, 2))],
                  [np.zeros((2, Kr.nstates)), np.asarray(d_red.K.A)]]),
        np.vstack([np.asarray(Kr.B), np.asarray(d_red.K.B)]),
        np.hstack([np.asarray(Kr.C), -np.asarray(d_red.K.C)]),
        np.asarray(Kr.D) - np.asarray(d_red.K.D),
    )  # fmt: skip
    assert _peak_gain(diff, np.logspace(-4, 6, 2000)) <= bound * (1 + 1e-6)


def test_sampled_hinf_meets_specs_and_h2_runs(lin, design):
    _, m = step_of(lin, design.controller, StepOptions.from_deg(80.0, t_end=3.0))
    assert np.isfinite(m.settling_time) and abs(m.final_value - np.deg2rad(80)) < 0.05
    d2 = h2(lin)
    assert np.isfinite(d2.gamma) and d2.gamma > 0
    _, m2 = step_of(lin, d2.controller, StepOptions.from_deg(80.0, t_end=3.0))
    assert np.isfinite(m2.settling_time)


def test_bad_order_is_rejected(lin):
    with pytest.raises(DesignError, match="order"):
        hinf(lin, order=99)


def test_cli_design_hinf_json(capsys):
    from flexlink.cli import main

    assert main(["design", "lumped", "--hinf", "--order", "3", "--json"]) in (0, 1)
    d = json.loads(capsys.readouterr().out)
    assert d["kind"] == "hinf" and d["hinf"]["order"] == 3 and d["hinf"]["gamma"] > 0
    assert d["assumptions"]["feedback"] == "output"
