"""Monte Carlo on dask.distributed: streamed chunks, the same numbers whatever the
workers and chunks, a killed worker survived (its chunks recomputed elsewhere).

The reference is the in-process run (``backend="vectorized"``, chunks of 1000), itself
checked against ``step_response`` one sample at a time in test_sim_batch_loop.
"""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

distributed = pytest.importorskip("dask.distributed")


def _design():
    from flexlink.control import lqr
    from flexlink.control.controller import StateFeedback
    from flexlink.models.registry import load_model

    lin = load_model("lumped").linearize().dense()
    return StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=1.0).K, lin.states, "theta", kind="lqr")


def _same(a, b):
    for k, arr in b.metrics.items():
        assert np.array_equal(a.metrics[k], arr, equal_nan=True), k
    assert np.array_equal(a.passed, b.passed)
    assert a.to_dict()["settling_time"] == b.to_dict()["settling_time"]


def test_killed_worker_is_survived_and_numbers_unchanged():
    # two worker processes; once two chunks are back (the others, four per worker, in
    # flight), one worker process is killed (SIGKILL: no goodbye to the scheduler); the
    # scheduler reschedules its chunks, the nanny starts a new worker, the run finishes
    # with every sample's metrics equal to the in-process run's
    from flexlink.control.montecarlo import monte_carlo

    c = _design()
    kw = dict(n=600, perturb=0.3, seed=13)
    killed: list[int] = []
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster:

        def on_chunk(done: int, total: int) -> None:
            if done == 2 and not killed:
                nanny = next(iter(cluster.workers.values()))
                pid = nanny.process.pid
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        d = monte_carlo("lumped", c, scheduler=cluster.scheduler_address, chunk_size=25,
                        on_chunk=on_chunk, **kw)  # fmt: skip
    assert killed, "no worker was killed"
    assert d.backend == "dask" and d.resources["chunks"] == 24
    v = monte_carlo("lumped", c, backend="vectorized", **kw)
    _same(d, v)


def test_traces_written_per_chunk_equal_the_in_process_ones(tmp_path):
    # --keep-traces: each chunk's trajectories in its own file, the same from a
    # worker thread as in-process; the metrics do not depend on it
    from flexlink.control.montecarlo import monte_carlo
    from flexlink.sim import StepOptions

    c = _design()
    kw = dict(n=9, perturb=0.3, seed=2, options=StepOptions.from_deg(80.0, t_end=1.0))
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster:
        d = monte_carlo("lumped", c, scheduler=cluster.scheduler_address, chunk_size=4,
                        keep_traces=str(tmp_path / "dask"), **kw)  # fmt: skip
    v = monte_carlo("lumped", c, chunk_size=9, keep_traces=str(tmp_path / "vec"), **kw)
    _same(d, v)
    assert sorted(os.listdir(tmp_path / "dask")) == [f"chunk_00000{i}.npz" for i in range(3)]
    ref = np.load(tmp_path / "vec" / "chunk_000000.npz")
    for i in range(3):
        part = np.load(tmp_path / "dask" / f"chunk_00000{i}.npz")
        rows = slice(int(part["first"]), int(part["first"]) + part["theta"].shape[0])
        for k in ("theta", "alpha", "u"):
            assert np.array_equal(part[k], ref[k][rows]), k
    # the peak voltage in the file is the metric's (an independent reading of the trace)
    assert np.allclose(np.abs(ref["u"]).max(axis=1), v.metrics["peak_voltage"], rtol=1e-12)
    assert ref["t"][-1] == pytest.approx(1.0)
