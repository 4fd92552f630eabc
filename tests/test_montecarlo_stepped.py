"""Monte Carlo with delay, saturation or a sampled controller equals the one-at-a-time path.

The batch path lifts the linear loop to the controller period and stops each simulation
where a tail bound proves no summary metric can change; with saturation it steps each
loop only until its command provably stays below the limit. References: ``step_response``
one plant at a time (the stepped ``simulate_loop``, itself checked against
python-control's ``c2d`` loop in test_sim_core), and for stability the discrete loop
built by hand from ``scipy.signal.cont2discrete``.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from flexlink.control.controller import StateFeedback, lqr_integral
from flexlink.control.lqr import lqr
from flexlink.control.montecarlo import monte_carlo, sample_parameters
from flexlink.control.simulate import step_response
from flexlink.metrics import SUMMARY_KEYS
from flexlink.models.registry import load_model
from flexlink.sim import StepOptions


def _plants(n: int, seed: int):
    names, values = sample_parameters("lumped", n, perturb=0.3, seed=seed)
    return [
        load_model("lumped", dict(zip(names, map(float, row), strict=True))).linearize().dense()
        for row in values
    ]


def _check_equal(res, plants, c, opts):
    for i, p in enumerate(plants):
        if res.metrics["rise_time"][i] != res.metrics["rise_time"][i]:
            continue  # flagged unstable (checked separately)
        _, m = step_response(p, c, opts)
        d = m.to_dict()
        for k in SUMMARY_KEYS:
            assert np.isclose(res.metrics[k][i], d[k], rtol=1e-9, atol=1e-9), (k, i)


@pytest.mark.parametrize(
    "opts",
    [
        StepOptions.from_deg(80.0, delay=0.002),
        StepOptions.from_deg(80.0, sample_rate=200.0),
        StepOptions.from_deg(80.0, vmax=5.0),
        StepOptions.from_deg(80.0, vmax=5.0, delay=0.001, sample_rate=500.0),
    ],
    ids=["delay", "sample_rate", "vmax", "all"],
)
def test_stepped_summary_equals_one_at_a_time(opts, lumped_ref):
    lin = lumped_ref.dense()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=10.0).K, lin.states, "theta")
    n = 8
    res = monte_carlo("lumped", c, n=n, perturb=0.3, seed=21, options=opts, chunk_size=5)
    assert not res.metrics["rise_time"].size - n
    assert np.all(np.isfinite(res.metrics["settling_time"]))  # this design survives all three
    if opts.vmax is not None:  # the limit is reached: the saturated start is stepped
        assert np.all(res.metrics["peak_voltage"] == opts.vmax)
    _check_equal(res, _plants(n, 21), c, opts)


def test_integral_action_sampled_and_saturated_equals_one_at_a_time(lumped_ref):
    # a controller with a state (discretised at the sample period), clipped feedback
    lin = lumped_ref.dense()
    c = lqr_integral(lin, "diag(150,1,1,3)", 10.0, q_integral=50.0)
    opts = StepOptions.from_deg(60.0, t_end=3.0, vmax=6.0, sample_rate=500.0)
    res = monte_carlo("lumped", c, n=5, perturb=0.3, seed=4, options=opts)
    assert np.all(np.isfinite(res.metrics["settling_time"]))
    _check_equal(res, _plants(5, 4), c, opts)


def _rho_by_hand(p, K, dt, ratio, d):
    """Spectral radius of the discrete loop u = -K x (+ reference), the plant ZOH at the
    controller period ``ratio dt``, the command delayed by ``d`` grid samples (d = 0 or,
    with ratio 1, d = 1)."""
    A, B = np.asarray(p.A), np.asarray(p.B)
    n = A.shape[0]
    Phi, Gam, *_ = scipy.signal.cont2discrete((A, B, np.eye(n), np.zeros((n, 1))), ratio * dt)
    if d == 0:
        M = Phi - Gam @ K
    else:  # state [x_k; u_{k-1}]
        assert ratio == 1 and d == 1
        M = np.block([[Phi, Gam], [-K, np.zeros((1, 1))]])
    return np.max(np.abs(np.linalg.eigvals(M)))


@pytest.mark.parametrize(
    "opts, ratio, d",
    [
        (StepOptions.from_deg(80.0, t_end=1.0, delay=0.001), 1, 1),
        (StepOptions.from_deg(80.0, t_end=1.0, sample_rate=500.0), 2, 0),
        (StepOptions.from_deg(80.0, t_end=1.0, vmax=10.0), 1, 0),
    ],
    ids=["delay", "sample_rate", "vmax"],
)
def test_unstable_stepped_loops_are_flagged(opts, ratio, d, lumped_ref):
    # the thesis's LQR (1.7 krad/s crossover): a 1 ms delay or 500 Hz sampling makes many
    # perturbed loops diverge; sampled at 1 kHz and saturated, some chatter at ±vmax.
    # Those samples are flagged unstable (NaN metrics), the others equal step_response.
    lin = lumped_ref.dense()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=1.0).K, lin.states, "theta")
    n = 12
    res = monte_carlo("lumped", c, n=n, perturb=0.3, seed=8, options=opts, chunk_size=5)
    plants = _plants(n, 8)
    rho = np.array([_rho_by_hand(p, c.K, opts.dt, ratio, d) for p in plants])
    assert np.any(rho > 1) and np.any(rho < 1)
    flagged = ~np.isfinite(res.metrics["rise_time"])
    assert np.array_equal(flagged, rho >= 1)
    assert res.distribution["rise_time"]["n_nonfinite"] == int(np.sum(rho >= 1))
    _check_equal(res, plants, c, opts)


@pytest.mark.parametrize("epoch", [32, 128], ids=["release-often", "release-default"])
def test_saturated_release_batches_equal_one_at_a_time(epoch, lumped_ref, monkeypatch):
    # the saturated start is stepped in groups (two threads), the loops proved linear
    # released together at different samples (a short epoch: many releases); every
    # release must give the numbers of the one-at-a-time stepped loop
    from flexlink.control import batch as cbatch

    monkeypatch.setattr(cbatch, "_SAT_GROUP", 7)
    monkeypatch.setattr(cbatch, "_SAT_RELEASE", epoch)
    lin = lumped_ref.dense()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=10.0).K, lin.states, "theta")
    opts = StepOptions.from_deg(80.0, t_end=2.0, vmax=5.0)
    n = 24
    res = monte_carlo("lumped", c, n=n, perturb=0.3, seed=3, options=opts, n_jobs=2)
    assert np.all(np.isfinite(res.metrics["settling_time"]))
    assert np.all(res.metrics["peak_voltage"] == opts.vmax)
    _check_equal(res, _plants(n, 3), c, opts)


def test_saturated_numbers_do_not_depend_on_the_chunks(lumped_ref):
    # each loop leaves the stepped start at a sample set by its own proof: the same bits
    # whatever the chunks (and so the groups stepped together)
    lin = lumped_ref.dense()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=1.0).K, lin.states, "theta")
    kw = dict(n=9, perturb=0.3, seed=2, options=StepOptions.from_deg(80.0, t_end=1.0, vmax=10.0))
    a = monte_carlo("lumped", c, chunk_size=4, **kw)
    b = monte_carlo("lumped", c, chunk_size=9, **kw)
    assert np.any(~np.isfinite(a.metrics["rise_time"]))  # some chatter: flagged in both
    for k in SUMMARY_KEYS:
        assert np.array_equal(a.metrics[k], b.metrics[k], equal_nan=True), k
