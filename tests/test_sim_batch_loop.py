"""The batch path (perturbed plants, one controller) equals the one-at-a-time path.

References are independent of the batch code: scipy.linalg.expm for the stacked
exponential and ``simulate_loop``/``step_response`` one plant at a time (whose stepped
path is itself checked against python-control's ``c2d`` loop in test_sim_core).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from flexlink.control.batch import closed_loop_metrics
from flexlink.control.controller import StateFeedback, lqr_integral
from flexlink.control.lqr import lqr
from flexlink.control.simulate import step_response
from flexlink.metrics import SUMMARY_KEYS
from flexlink.sim import StepOptions, simulate_loop
from flexlink.sim.batch import batch_loop, expm_stack


def _plants(ref, n: int, seed: int = 7):
    # the Monte Carlo's perturbed models: lumped with its parameters drawn within ±30 %
    from flexlink.control.montecarlo import sample_parameters
    from flexlink.models.registry import load_model

    names, values = sample_parameters("lumped", n, perturb=0.3, seed=seed)
    plants = [
        load_model("lumped", dict(zip(names, map(float, row), strict=True))).linearize().dense()
        for row in values
    ]
    return ref.dense(), plants


def test_expm_stack_equals_scipy():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(50, 5, 5)) * rng.uniform(1e-3, 30, (50, 1, 1))
    ref = np.stack([scipy.linalg.expm(m) for m in M])
    assert np.allclose(expm_stack(M), ref, rtol=1e-11, atol=1e-13 * np.abs(ref).max())


@pytest.mark.parametrize(
    "opts",
    [
        StepOptions.from_deg(80.0, t_end=1.0, vmax=10.0),
        StepOptions.from_deg(80.0, t_end=1.0, delay=0.003),
        StepOptions.from_deg(80.0, t_end=1.0, sample_rate=200.0),
        StepOptions.from_deg(80.0, t_end=1.0, vmax=8.0, delay=0.002, sample_rate=500.0),
    ],
    ids=["vmax", "delay", "sample_rate", "all"],
)
def test_stepped_batch_equals_one_at_a_time(opts, lumped_ref):
    lin, plants = _plants(lumped_ref, 6)
    # a slower design than Appendix VI's (whose 1.7 krad/s crossover a 1 ms delay destabilises)
    c = StateFeedback(lqr(lin, Q="diag(10,1,1,1)", R=10.0).K, lin.states, "theta")
    ctrl = c.controller(lin)
    Y = batch_loop(*(np.stack([getattr(p, k) for p in plants]) for k in "ABCD"), ctrl, opts)
    for i, p in enumerate(plants):
        r = simulate_loop(p, ctrl, options=opts)
        assert r.meta["method"] == "stepped"
        assert np.allclose(Y[i, :, :2], r.y, rtol=1e-9, atol=1e-12)
        assert np.allclose(Y[i, :, 2], r.u[:, 0], rtol=1e-9, atol=1e-12)
    M = closed_loop_metrics(plants, c, opts)
    for i, p in enumerate(plants):
        _, m = step_response(p, c, opts)
        d = m.to_dict()
        for k in SUMMARY_KEYS:
            assert np.isclose(M[k][i], d[k], rtol=1e-9, atol=1e-9), (k, i)


def test_stepped_batch_with_controller_state_equals_one_at_a_time(lumped_ref):
    # integral action: a controller with a state, discretised at the sample period
    lin, plants = _plants(lumped_ref, 4, seed=2)
    # (with R = 1 the loop sampled at 500 Hz is unstable and chatters at ±vmax: the
    # batch path flags it, test_montecarlo_stepped.py)
    c = lqr_integral(lin, "diag(150,1,1,3)", 10.0, q_integral=50.0)
    opts = StepOptions.from_deg(60.0, t_end=1.5, vmax=6.0, sample_rate=500.0)
    M = closed_loop_metrics(plants, c, opts)
    for i, p in enumerate(plants):
        _, m = step_response(p, c, opts)
        d = m.to_dict()
        for k in SUMMARY_KEYS:
            assert np.isclose(M[k][i], d[k], rtol=1e-9, atol=1e-9), (k, i)


def test_linear_batch_equals_one_at_a_time(lumped_ref):
    lin, plants = _plants(lumped_ref, 8, seed=3)
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=1.0).K, lin.states, "theta")
    opts = StepOptions.from_deg(80.0, t_end=2.0)
    M = closed_loop_metrics(plants, c, opts)
    for i, p in enumerate(plants):
        _, m = step_response(p, c, opts)
        d = m.to_dict()
        for k in SUMMARY_KEYS:
            assert np.isclose(M[k][i], d[k], rtol=1e-9, atol=1e-9), (k, i)


def test_linearize_many_equals_one_model_per_sample():
    from flexlink.control.montecarlo import sample_parameters
    from flexlink.models.registry import load_model

    names, values = sample_parameters("lumped", 50, perturb=0.3, seed=4)
    A, B, C, D = load_model("lumped").linearize_many({k: values[:, j] for j, k in enumerate(names)})
    for i, row in enumerate(values):
        lin = load_model("lumped", dict(zip(names, map(float, row), strict=True))).linearize()
        for got, ref in zip((A[i], B[i], C[i], D[i]), (lin.A, lin.B, lin.C, lin.D), strict=True):
            assert np.array_equal(got, np.asarray(ref))


@pytest.mark.parametrize("design", ["lqr", "slow"])
def test_monte_carlo_summary_equals_one_at_a_time(design, lumped_ref):
    # the Monte Carlo's summary path stops each simulation where a Lyapunov bound proves
    # the rest cannot change a summary metric: compare with full step_response runs
    from flexlink.control.montecarlo import monte_carlo

    lin = lumped_ref.dense()
    Q, R = ("diag(150,1,1,3)", 1.0) if design == "lqr" else ("diag(10,1,1,1)", 10.0)
    c = StateFeedback(lqr(lin, Q=Q, R=R).K, lin.states, "theta")
    opts = StepOptions.from_deg(80.0)
    n = 60
    res = monte_carlo("lumped", c, n=n, perturb=0.3, seed=5, options=opts, chunk_size=25)
    _, plants = _plants(lumped_ref, n, seed=5)
    for i, p in enumerate(plants):
        _, m = step_response(p, c, opts)
        d = m.to_dict()
        for k in SUMMARY_KEYS:
            assert np.isclose(res.metrics[k][i], d[k], rtol=1e-9, atol=1e-9), (k, i)


def test_monte_carlo_stepped_summary_equals_one_at_a_time(lumped_ref):
    # delay and saturation: the Monte Carlo's stepped batch path (summary keys only)
    from flexlink.control.montecarlo import monte_carlo

    lin = lumped_ref.dense()
    c = StateFeedback(lqr(lin, Q="diag(10,1,1,1)", R=10.0).K, lin.states, "theta")
    opts = StepOptions.from_deg(80.0, t_end=2.0, delay=0.002, vmax=8.0)
    res = monte_carlo("lumped", c, n=8, perturb=0.3, seed=6, options=opts)
    _, plants = _plants(lumped_ref, 8, seed=6)
    for i, p in enumerate(plants):
        _, m = step_response(p, c, opts)
        d = m.to_dict()
        for k in SUMMARY_KEYS:
            assert np.isclose(res.metrics[k][i], d[k], rtol=1e-9, atol=1e-9), (k, i)


@pytest.mark.parametrize("T, To", [(1000, 1000), (1001, 130), (777, 64), (300, 1)])
def test_blocked_propagation_equals_dlsim(T, To):
    # the blocked propagation of the truncated path (window, last output, extremes of the
    # first output after the window; block states given or not) against scipy's dlsim
    import scipy.signal

    from flexlink.sim.batch import _run_chunk, batch_discretize, step_tail_bounds

    rng = np.random.default_rng(T)
    N, n, p = 5, 4, 3
    A = rng.normal(size=(N, n, n)) - 4.0 * np.eye(n)
    B, C = rng.normal(size=(N, n, 1)), rng.normal(size=(N, p, n))
    D = rng.normal(size=(N, p, 1))
    amp = rng.uniform(0.5, 2.0, N)
    Phi, Gam = batch_discretize(A, B, 0.01)
    ref = np.stack([
        scipy.signal.dlsim((Phi[i], Gam[i], C[i], D[i], 0.01), np.full(T, amp[i]))[1]
        for i in range(N)
    ])  # fmt: skip
    tb = step_tail_bounds(Phi, Gam, C, D, amp, T, block=64)
    ops = (tb["P"], tb["S"], tb["CPT"], tb["CS"])
    scale = np.abs(ref).max()
    for states in (None, tb["states"]):
        Y, y_last, (hi, lo) = _run_chunk(Phi, Gam, C, D, amp, None, T, 64, T_out=To, ops=ops,
                                         tail_extremes=True, states=states)  # fmt: skip
        assert np.allclose(Y, ref[:, :To], rtol=0, atol=1e-12 * scale)
        assert np.allclose(y_last, ref[:, -1], rtol=0, atol=1e-12 * scale)
        if To < T:
            assert np.allclose(hi, ref[:, To:, 0].max(axis=1), rtol=0, atol=1e-12 * scale)
            assert np.allclose(lo, ref[:, To:, 0].min(axis=1), rtol=0, atol=1e-12 * scale)
    Yall = _run_chunk(Phi, Gam, C, D, amp, None, T, 64)  # no operators given
    assert np.allclose(Yall, ref, rtol=0, atol=1e-12 * scale)
    head = rng.normal(size=(N, 17, p))  # samples placed before the window
    Yh = _run_chunk(Phi, Gam, C, D, amp, None, T, 64, T_out=To, ops=ops, head=head)[0]
    assert Yh.shape == (N, 17 + To, p) and np.array_equal(Yh[:, :17], head)
    assert np.allclose(Yh[:, 17:], ref[:, :To], rtol=0, atol=1e-12 * scale)
