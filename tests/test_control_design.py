"""Automatic design, the thesis's LQR on lumped, robustness and Monte Carlo.

Designs are verified by an independent closed-loop simulation (exact ZOH of the
loop, conftest.py's step_sim fixture helper) with metrics computed here by hand."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.control.auto import auto_design
from flexlink.control.controller import StateFeedback
from flexlink.control.lqr import lqr
from flexlink.control.montecarlo import monte_carlo, sample_parameters, summarize
from flexlink.control.robust import loop_margins, payload_sweep, stiffness_sweep
from flexlink.control.simulate import step_response
from flexlink.control.specs import Specs
from flexlink.errors import DesignError
from flexlink.sim.options import StepOptions

R80 = np.deg2rad(80.0)


def _hand_metrics(t, x, u, r):
    th = x[:, 0]
    yf = th[-1]
    outside = np.nonzero(np.abs(th - yf) > 0.02 * abs(yf - th[0]))[0]
    ts = t[outside[-1] + 1] if outside.size else 0.0
    return dict(
        settling_time=ts,
        overshoot_pct=max(0.0, (th.max() - yf) / yf * 100),
        steady_state_error_pct=abs(r - yf) / r * 100,
        max_deflection_deg=np.rad2deg(x[np.argmax(np.abs(x[:, 1])), 1]),
        peak_voltage=np.abs(u).max(),
    )


@pytest.fixture(scope="module")
def auto_lumped():
    from flexlink.models.registry import load_model

    return load_model("lumped").linearize().dense()


def test_thesis_lqr_on_lumped_violates_deflection_and_voltage(refs):
    A, B = refs.lumped_AB()
    K = lqr(A, B, "diag(150,1,1,3)", 1).K
    t, x, u = refs.step_sim(A, B, K, 0, R80)
    hm = _hand_metrics(t, x, u, R80)
    assert hm["max_deflection_deg"] == pytest.approx(-12.6, abs=0.1)
    assert hm["peak_voltage"] == pytest.approx(17.1, abs=0.1)
    # the tools report the same numbers and the two failed specs
    lin = refs.lumped_model()
    c = StateFeedback(K, lin.states, "theta")
    _, m = step_response(lin, c, options=StepOptions.from_deg(80.0))
    md = m.to_dict()
    assert md["max_deflection_deg"] == pytest.approx(hm["max_deflection_deg"], abs=0.02)
    assert md["peak_voltage"] == pytest.approx(hm["peak_voltage"], rel=1e-9)
    table = Specs().check(md)
    assert not table.passed
    assert {r.name for r in table.rows if not r.passed} == {"max_deflection_deg", "peak_voltage"}


def test_auto_design_meets_specs_with_margin_on_lumped(auto_lumped, refs):
    lin = auto_lumped
    res = auto_design(lin, seed=0)
    assert res.feasible
    assert res.controller.K.shape == (1, 4)
    assert res.controller.shaper is None and res.controller.Ki is None
    # independent verification of the returned gains
    A, B = refs.lumped_AB()
    assert np.allclose(lin.A, A) and np.allclose(lin.B, B)
    t, x, u = refs.step_sim(A, B, res.controller.K, 0, R80)
    hm = _hand_metrics(t, x, u, R80)
    assert hm["settling_time"] <= 0.5
    assert abs(hm["max_deflection_deg"]) <= 9.5
    assert hm["peak_voltage"] <= 9.5
    assert hm["overshoot_pct"] <= 2.85
    assert hm["steady_state_error_pct"] <= 2.85
    assert res.specs.passed and res.specs.min_margin >= 0.05
    # the K is an LQR gain for the reported weights
    assert np.allclose(lqr(A, B, res.Q, res.R).K, res.controller.K, rtol=1e-8)
    # deterministic
    res2 = auto_design(lin, seed=0)
    assert np.array_equal(res2.controller.K, res.controller.K)


def test_auto_design_with_integral_and_shaping_options(auto_lumped):
    lin = auto_lumped
    ri = auto_design(lin, integral=True, n_initial=64, n_rounds=3, n_per_round=16)
    assert ri.controller.Ki is not None and ri.feasible
    rs = auto_design(lin, shaping="zv", n_initial=64, n_rounds=3, n_per_round=16)
    assert rs.feasible


def test_loop_margins_against_python_control(refs):
    import control

    lin = refs.lumped_model()
    K = lqr(lin, Q="diag(150,1,1,3)").K
    m = loop_margins(lin, K=K)
    L = control.ss(lin.A, lin.B, K, 0)
    gm, pm, wcg, wcp = control.margin(L)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    # LQR guarantees at least 60 degrees of phase margin at the plant input
    assert m.phase_margin_deg >= 60.0
    assert m.gain_crossover == pytest.approx(wcp, rel=1e-6)


def test_stiffness_and_payload_sweeps_lumped(refs):
    lin = refs.lumped_model()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)").K, lin.states, "theta")
    cases = stiffness_sweep("lumped", c, factors=(0.7, 1.0, 1.3))
    assert [cs.overrides["Ks"] for cs in cases] == pytest.approx([0.91, 1.3, 1.69])
    # independent: eigenvalues of the perturbed Appendix I matrices with the same K
    for cs, f in zip(cases, (0.7, 1.0, 1.3), strict=True):
        A, B = refs.lumped_AB(Ks=1.3 * f)
        ref = np.sort_complex(np.linalg.eigvals(A - B @ c.K))
        assert np.allclose(np.sort_complex(cs.eigenvalues), ref, rtol=1e-8)
        assert cs.stable and "settling_time" in cs.metrics
    nominal = cases[1].metrics["max_deflection_deg"]
    assert nominal == pytest.approx(-12.6, abs=0.1)
    pl = payload_sweep("lumped", c, masses=(0.0, 0.05))
    assert len(pl) == 2 and all(p.stable for p in pl)
    with pytest.raises(DesignError, match="payload_mass"):
        payload_sweep("thesis-rayleigh", c)


def test_monte_carlo_reproducible_and_backend_independent(refs):
    lin = refs.lumped_model()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)").K, lin.states, "theta")
    a = monte_carlo("lumped", c, n=40, perturb=0.3, seed=3, params=["Ks", "Jeq"])
    b = monte_carlo(
        "lumped",
        c,
        n=40,
        perturb=0.3,
        seed=3,
        params=["Ks", "Jeq"],
        backend="joblib",
        n_jobs=2,
        chunk_size=10,
    )
    assert a.to_dict()["max_deflection_deg"] == b.to_dict()["max_deflection_deg"]
    assert a.parameters == ["Ks", "Jeq"]
    assert np.all(np.abs(a.samples[:, 0] / 1.3 - 1) <= 0.3 + 1e-12)
    # sample 0 checked against the independent simulator
    Ks, Jeq = a.samples[0]
    A, B = refs.lumped_AB(Ks=Ks, Jeq=Jeq)
    t, x, u = refs.step_sim(A, B, c.K, 0, R80)
    hm = _hand_metrics(t, x, u, R80)
    assert a.metrics["max_deflection_deg"][0] == pytest.approx(hm["max_deflection_deg"], abs=0.02)
    assert a.metrics["peak_voltage"][0] == pytest.approx(hm["peak_voltage"], rel=1e-9)
    assert a.fraction_meeting_specs == 0.0  # the thesis's LQR never meets |V| <= 10 V
    d = a.to_dict()
    assert set(d["settling_time"]) >= {"mean", "min", "p5", "p50", "p95", "max"}


def test_monte_carlo_input_errors(refs):
    lin = refs.lumped_model()
    c = StateFeedback(lqr(lin, Q=1).K, lin.states, "theta")
    with pytest.raises(DesignError, match="not a numeric parameter"):
        sample_parameters("lumped", 3, params=["nope"])
    with pytest.raises(DesignError, match="perturb"):
        monte_carlo("lumped", c, n=3, perturb=1.5)
    with pytest.raises(DesignError, match="dask"):
        monte_carlo("lumped", c, n=3, scheduler="tcp://127.0.0.1:1")
    # efficiencies are clipped to their range (eta <= 1)
    names, v = sample_parameters("lumped", 200, perturb=0.3, seed=0)
    assert v[:, names.index("eta_g")].max() <= 1.0
    assert summarize([1.0, np.nan, 3.0])["n_nonfinite"] == 1
