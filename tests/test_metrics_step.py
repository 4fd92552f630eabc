"""Tests of flexlink.metrics against analytic values and python-control's step_info."""

from __future__ import annotations

import control
import numpy as np
import pytest

from flexlink.metrics import (
    METRIC_KEYS,
    SUMMARY_KEYS,
    MetricsError,
    metrics_from_result,
    step_metrics,
    step_metrics_batch,
)
from flexlink.sim import batch_step, closed_loop_arrays, simulate_closed_loop, state_feedback
from flexlink.sim.options import StepOptions

DEG80 = np.deg2rad(80.0)
T20 = np.linspace(0.0, 20.0, 200001)


def test_first_order_analytic():
    a = 2.0
    m = step_metrics(T20, 3.0 * (1 - np.exp(-a * T20)), target=3.0)
    assert m.rise_time == pytest.approx(np.log(9) / a, abs=1e-6)
    assert m.settling_time == pytest.approx(np.log(50) / a, abs=1e-6)
    assert m.overshoot_pct == 0.0 and m.undershoot_pct == 0.0
    assert m.steady_state_error_pct == pytest.approx(0.0, abs=1e-9)
    assert m.flags == ()


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.6])
def test_second_order_analytic(zeta):
    wn = 3.0
    wd = wn * np.sqrt(1 - zeta**2)
    phi = np.arccos(zeta)
    t = T20
    y = 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / np.sqrt(1 - zeta**2)
    m = step_metrics(t, y, target=1.0, final_value=1.0)  # y(20 s) != 1 yet for zeta = 0.1
    assert m.overshoot_pct == pytest.approx(
        100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)), rel=1e-6
    )
    assert m.peak_time == pytest.approx(np.pi / wd, abs=1e-4)
    # settling: last time |y - 1| = 0.02 on the envelope's oscillation; check the definition
    ts = m.settling_time
    after = t > ts + 1e-4
    assert np.all(np.abs(y[after] - 1) <= 0.02 + 1e-12)
    assert np.abs(y[np.searchsorted(t, ts) - 2] - 1) > 0.02 - 1e-6
    # rise time: solve y(t) = 0.1 and 0.9 numerically (bisection, independent)
    from scipy.optimize import brentq

    def f(tt, lev):
        return 1 - np.exp(-zeta * wn * tt) * np.sin(wd * tt + phi) / np.sqrt(1 - zeta**2) - lev

    t1 = brentq(f, 1e-9, np.pi / wd, args=(0.1,))
    t9 = brentq(f, 1e-9, np.pi / wd, args=(0.9,))
    assert m.rise_time == pytest.approx(t9 - t1, abs=1e-6)


_PC_Q = ([150.0, 1, 1, 3], [500.0, 50, 1, 1], [20.0, 1, 1, 1])
_PC_ZETA = (0.2, 0.7, 1.0, 2.0)


def _pc_case(refs, case):
    """Closed-loop LQR steps of Appendix I's lumped model, then second-order systems."""
    if case < len(_PC_Q):
        lumped = refs.lumped_model()
        K, _, _ = control.lqr(lumped.A, lumped.B, np.diag(_PC_Q[case]), 1.0)
        return control.ss(lumped.A - lumped.B @ K, lumped.B @ K[:, [0]] * DEG80, lumped.C[:1], 0)
    zeta = _PC_ZETA[case - len(_PC_Q)]
    return control.tf([9.0], [1, 6 * zeta, 9.0])


@pytest.mark.parametrize("case", range(len(_PC_Q) + len(_PC_ZETA)))
def test_agrees_with_python_control_step_info(case, refs):
    sys = _pc_case(refs, case)
    t = np.arange(0, 8001) * 1e-3
    _, y = control.step_response(sys, T=t)
    y = np.asarray(y).reshape(-1)
    ref = control.step_info(y, T=t)  # data mode: final value y[-1], from rest
    m = step_metrics(t, y, target=y[-1], interpolate=False)
    assert m.rise_time == pytest.approx(ref["RiseTime"], abs=1e-12)
    assert m.settling_time == pytest.approx(ref["SettlingTime"], abs=1e-12)
    assert m.overshoot_pct == pytest.approx(ref["Overshoot"], abs=1e-9)
    assert m.peak_time == pytest.approx(ref["PeakTime"], abs=1e-12)
    assert m.peak_value == pytest.approx(ref["Peak"], rel=1e-12)
    # interpolated times differ from the sampled ones by less than one step
    mi = step_metrics(t, y, target=y[-1])
    assert abs(mi.rise_time - m.rise_time) <= 1e-3 + 1e-12
    assert abs(mi.settling_time - m.settling_time) <= 1e-3 + 1e-12


def test_final_value_convention_and_target_overshoot():
    # settles at 0.91 of the target with a 2 % overshoot over its own final value
    t = np.linspace(0, 10, 10001)
    zeta, wn = 0.78, 6.0
    wd = wn * np.sqrt(1 - zeta**2)
    y = 0.91 * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
    m = step_metrics(t, y, target=1.0)
    assert m.steady_state_error_pct == pytest.approx(9.0, abs=1e-6)
    os_final = 100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2))
    assert m.overshoot_pct == pytest.approx(os_final, rel=1e-4)
    assert np.isfinite(m.settling_time)
    mt = step_metrics(t, y, target=1.0, overshoot_reference="target")
    assert mt.overshoot_pct == 0.0  # the peak 0.91 * 1.02 stays below the target


def test_python_control_crashes_where_we_flag():
    t = np.linspace(0, 5, 5001)
    y = 0.5 * (1 - np.exp(-5 * t))  # never reaches 90 % of the target 1.0
    with pytest.raises(IndexError):
        control.step_info(y, T=t, yfinal=1.0)
    m = step_metrics(t, y, target=1.0, final_value="target")
    assert m.rise_time == np.inf and "no_rise" in m.flags
    assert m.settling_time == np.inf and "not_settled" in m.flags
    assert m.steady_state_error_pct == pytest.approx(50.0, rel=1e-6)
    # python-control ignores final_output=0 (uses y[-1]); a zero final value is flagged here
    y2 = np.sin(t) * np.exp(-t)
    bogus = control.step_info(y2, T=t, yfinal=0.0)
    assert bogus == control.step_info(y2, T=t)
    m2 = step_metrics(t, y2, target=1.0, final_value=0.0)
    assert "zero_step" in m2.flags and np.isnan(m2.rise_time) and np.isnan(m2.overshoot_pct)


def test_deflection_voltage_energy_residual():
    t = np.linspace(0, 2, 2001)
    y = 1 - np.exp(-10 * t)
    alpha = np.deg2rad(-8.54) * np.sin(20 * t) * np.exp(-3 * t) / 0.8
    u = np.where(t < 1.0, 2.0, 0.0)
    u[0] = -5.0
    m = step_metrics(t, y, target=1.0, alpha=alpha, u=u)
    i = np.argmax(np.abs(alpha))
    assert m.max_deflection_deg == pytest.approx(np.rad2deg(alpha[i]))
    assert m.max_deflection_deg < 0
    assert m.peak_voltage == 5.0
    assert m.control_energy == pytest.approx(np.trapezoid(u**2, t), rel=1e-12)
    k = np.searchsorted(t, m.settling_time) + 0
    assert m.residual_vibration_deg == pytest.approx(np.rad2deg(np.abs(alpha[k:]).max()), rel=1e-9)
    d = m.to_dict()
    for key in (
        "rise_time",
        "settling_time",
        "overshoot_pct",
        "steady_state_error_pct",
        "max_deflection_deg",
        "peak_voltage",
        "flags",
    ):
        assert key in d
    assert set(METRIC_KEYS) <= set(d)


def test_nonfinite_and_bad_input():
    t = np.linspace(0, 1, 11)
    y = np.ones(11)
    y[3] = np.nan
    m = step_metrics(t, y, target=1.0)
    assert "nonfinite" in m.flags and np.isnan(m.rise_time)
    with pytest.raises(MetricsError):
        step_metrics(t[::-1], y, target=1.0)
    with pytest.raises(MetricsError):
        step_metrics(t, np.ones(5), target=1.0)
    with pytest.raises(MetricsError):
        step_metrics(t, np.ones(11), target=1.0, settling_threshold=0.0)
    with pytest.raises(MetricsError):
        step_metrics(t, np.ones(11), target=1.0, overshoot_reference="peak")


def test_thesis_lqr_on_lumped(refs):
    lumped = refs.lumped_model()
    K, _, _ = control.lqr(lumped.A, lumped.B, np.diag([150.0, 1, 1, 3]), 1.0)
    r = simulate_closed_loop(lumped, K, reference=DEG80)
    m = metrics_from_result(r, target=DEG80)
    assert m.max_deflection_deg == pytest.approx(-12.6, abs=0.05)  # outside the 10 deg spec
    assert m.peak_voltage == pytest.approx(17.1, abs=0.05)
    assert m.steady_state_error_pct == pytest.approx(0.0, abs=1e-6)


def test_chunked_batch_metrics_equal_trajectory_metrics(refs):
    # metrics are defined once (step_metrics_batch); the batch path reduces each chunk of
    # trajectories to metrics, which must not depend on the chunking and must equal the
    # single-simulation metrics
    lumped = refs.lumped_model()
    K, _, _ = control.lqr(lumped.A, lumped.B, np.diag([150.0, 1, 1, 3]), 1.0)
    rng = np.random.default_rng(3)
    N = 40
    As = np.repeat(lumped.A[None], N, 0) * rng.uniform(0.7, 1.3, (N, 1, 1))
    As[:, :2] = lumped.A[:2]  # keep the kinematic rows
    Bs = np.repeat(lumped.B[None], N, 0) * rng.uniform(0.7, 1.3, (N, 1, 1))
    Acl, Bcl, Ccl, Dcl = closed_loop_arrays(As, Bs, lumped.C, lumped.D, state_feedback(lumped, K))
    Acl[0] = lumped.A  # one open-loop-like (no feedback) case: drifts, never settles
    Acl[0][2, 0] += 1.0  # make it unstable
    t = np.arange(2001) * 1e-3
    for interp in (True, False):

        def reduce(tt, Y, sl, interp=interp):
            return step_metrics_batch(
                tt, Y[:, :, 0], target=DEG80, alpha=Y[:, :, 1], u=Y[:, :, 2], interpolate=interp
            )

        st = batch_step(Acl, Bcl, Ccl, Dcl, amplitude=DEG80, t_end=2.0, reduce=reduce, chunk=7)
        Y = batch_step(Acl, Bcl, Ccl, Dcl, amplitude=DEG80, t_end=2.0)
        ref = step_metrics_batch(
            t, Y[:, :, 0], target=DEG80, alpha=Y[:, :, 1], u=Y[:, :, 2], interpolate=interp
        )
        for k in ref:
            assert np.allclose(st[k], ref[k], rtol=1e-9, atol=1e-9, equal_nan=True), k
    assert set(SUMMARY_KEYS) <= set(st)
    # a single one agrees with step_metrics on the simulate_closed_loop result
    m = metrics_from_result(
        simulate_closed_loop(
            lumped.replace(A=As[5], B=Bs[5]), K, reference=DEG80, options=StepOptions(t_end=2.0)
        ),
        target=DEG80,
        interpolate=False,
    )
    for k, v in m.to_dict().items():
        if k != "flags":
            assert np.isclose(st[k][5], v, rtol=1e-8, atol=1e-9, equal_nan=True), k
