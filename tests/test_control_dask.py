"""Monte Carlo on a dask.distributed cluster gives the same numbers as in-process."""

from __future__ import annotations

import numpy as np
import pytest

distributed = pytest.importorskip("dask.distributed")


def test_dask_backend_matches_vectorized():
    from flexlink.control import lqr
    from flexlink.control.controller import StateFeedback
    from flexlink.control.montecarlo import monte_carlo
    from flexlink.models.registry import load_model

    lin = load_model("lumped").linearize().dense()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=1.0).K, lin.states, "theta", kind="lqr")
    kw = dict(n=40, perturb=0.3, seed=3)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster:
        d = monte_carlo("lumped", c, scheduler=cluster.scheduler_address, **kw)
    v = monte_carlo("lumped", c, backend="vectorized", **kw)
    assert d.n == v.n == 40
    for key, dist in v.distribution.items():
        for stat, val in dist.items():
            assert np.isclose(d.distribution[key][stat], val, rtol=1e-12, equal_nan=True)
    assert d.fraction_meeting_specs == v.fraction_meeting_specs


def test_dask_streaming_same_numbers_whatever_chunks_and_workers():
    # two workers, chunks of 7 samples, streamed: every sample's metrics equal the
    # in-process run with chunks of 1000
    from flexlink.control import lqr
    from flexlink.control.controller import StateFeedback
    from flexlink.control.montecarlo import monte_carlo
    from flexlink.models.registry import load_model

    lin = load_model("lumped").linearize().dense()
    c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=1.0).K, lin.states, "theta", kind="lqr")
    kw = dict(n=60, perturb=0.3, seed=11)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster:
        d = monte_carlo("lumped", c, scheduler=cluster.scheduler_address, chunk_size=7, **kw)
    v = monte_carlo("lumped", c, backend="vectorized", **kw)
    assert d.backend == "dask"
    for k, arr in v.metrics.items():
        assert np.array_equal(d.metrics[k], arr, equal_nan=True), k
    assert np.array_equal(d.passed, v.passed)
