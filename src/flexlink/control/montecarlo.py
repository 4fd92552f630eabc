"""Monte Carlo robustness study: one nominal design, N perturbed closed-loop steps.

The controller is designed once on the nominal model. Each sample re-loads the model
(:func:`flexlink.models.registry.load_model`) with its physical parameters (all
numeric parameters with a non-zero nominal value, or those named) drawn uniformly
within ``±perturb`` of nominal — intersected with each parameter's valid range
(an efficiency of 0.9 + 30 % would exceed 1) — and simulates the tracking step.
The draws are made up front from one seeded generator, so the numbers do not depend
on the backend: in-process (default), ``joblib`` processes, or a
``dask.distributed`` cluster.

Examples
--------
>>> from flexlink.control.montecarlo import summarize
>>> summarize([1.0, 2.0, 3.0])["p50"]
2.0
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DesignError
from ..metrics import SUMMARY_KEYS
from ..sim.options import StepOptions
from .specs import Specs

__all__ = [
    "MonteCarloResult",
    "sample_parameters",
    "monte_carlo",
    "summarize",
]


def summarize(values: Sequence[float]) -> dict[str, float]:
    """Mean, min, p5, p50, p95, max (non-finite values counted in ``n_nonfinite``)."""
    v = np.asarray(values, dtype=float)
    fin = v[np.isfinite(v)]
    if fin.size == 0:
        nan = float("nan")
        return dict(mean=nan, min=nan, p5=nan, p50=nan, p95=nan, max=nan, n_nonfinite=int(v.size))
    p5, p50, p95 = np.percentile(fin, [5, 50, 95])
    return dict(
        mean=float(fin.mean()),
        min=float(fin.min()),
        p5=float(p5),
        p50=float(p50),
        p95=float(p95),
        max=float(fin.max()),
        n_nonfinite=int(v.size - fin.size),
    )


def sample_parameters(
    model: str,
    n: int,
    *,
    perturb: float = 0.3,
    seed: int = 0,
    params: Sequence[str] | None = None,
    base_overrides: Mapping[str, Any] | None = None,
) -> tuple[list[str], np.ndarray]:
    """Draw ``n`` parameter sets; return ``(names, values)`` with ``values`` of shape (n, k)."""
    from ..models.registry import get_spec, load_model

    if not (isinstance(n, int) and n >= 1):
        raise DesignError(f"--n must be a positive integer, got {n!r}")
    if not (math.isfinite(perturb) and 0 <= perturb < 1):
        raise DesignError(f"--perturb must be in [0, 1), got {perturb}")
    try:
        pset = get_spec(model).parameters
    except Exception:
        pset = None
    if pset is None:
        # a model file: perturb the values it reports
        values = load_model(model, dict(base_overrides or {})).values
        numeric = {k: v for k, v in values.items() if isinstance(v, float)}
        ranges = {k: (None, None) for k in numeric}
    else:
        values = pset.resolve(dict(base_overrides or {}))
        numeric = {p.name: values[p.name] for p in pset if p.kind == "number"}
        ranges = {p.name: (p.low, p.high) for p in pset if p.kind == "number"}
    if params:
        for p in params:
            if p not in numeric:
                raise DesignError(
                    f"--params: {p!r} is not a numeric parameter of {model!r}; "
                    f"choose among {sorted(numeric)}"
                )
        names = list(params)
    else:
        names = [k for k, v in numeric.items() if v != 0.0]
    rng = np.random.default_rng(seed)
    # one (n, k) draw, row by row: the first rows do not depend on n
    U = rng.random((n, len(names)))
    out = np.empty((n, len(names)))
    for j, k in enumerate(names):
        nom = float(numeric[k])
        a, b = sorted((nom * (1 - perturb), nom * (1 + perturb)))
        lo, hi = ranges[k]
        if lo is not None:
            a = max(a, float(lo))
        if hi is not None:
            b = min(b, float(hi))
        out[:, j] = a + (b - a) * U[:, j] if b > a else nom
    return names, out


@dataclass
class MonteCarloResult:
    """Distribution of the step metrics over the samples."""

    n: int
    distribution: dict[str, dict[str, float]]
    fraction_meeting_specs: float
    parameters: list[str]
    perturb: float
    seed: int
    samples: np.ndarray = field(repr=False)
    metrics: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    passed: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, bool))
    #: samples whose loop is unstable (NaN metrics; ``n_unstable`` in :meth:`to_dict`)
    unstable: np.ndarray | None = field(repr=False, default=None)
    backend: str = "vectorized"
    #: the folder of the chunks' trajectories (``keep_traces``), else None
    traces: str | None = None
    #: dask only: workers, chunks, peak resident memory of the client and each worker (MiB)
    resources: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"n": self.n}
        d.update(self.distribution)
        d["fraction_meeting_specs"] = self.fraction_meeting_specs
        d["parameters"] = list(self.parameters)
        d["perturb"] = self.perturb
        d["seed"] = self.seed
        d["backend"] = self.backend
        if self.unstable is not None:
            d["n_unstable"] = int(np.sum(self.unstable))
        if self.traces is not None:
            d["traces"] = self.traces
        if self.resources:
            d["resources"] = dict(self.resources)
        return d


def _run_chunk(
    model: str,
    base_overrides: dict[str, Any],
    controller: dict[str, Any],
    names: list[str],
    values: np.ndarray,
    options: StepOptions,
    specs: dict[str, Any],
    n_jobs: int = 1,
    traces: tuple[str, int, int] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Metrics (k x len(SUMMARY_KEYS)), pass and unstable flags for a block of samples; with
    ``traces = (folder, chunk index, first sample)`` its trajectories are written there."""
    from ..models.registry import load_model
    from .batch import stack_metrics
    from .controller import controller_from_dict

    ctrl = controller_from_dict(controller)
    sp = Specs.from_dict(specs)
    nominal = load_model(model, dict(base_overrides))
    template = nominal.linearize().dense()
    stack = nominal.linearize_many({k: values[:, j] for j, k in enumerate(names)})
    if stack is None:  # no vectorised parameter map: load the samples one at a time
        plants = []
        for row in values:
            over = {**base_overrides, **{k: float(v) for k, v in zip(names, row, strict=True)}}
            plants.append(load_model(model, over).linearize().dense())
        for p in plants:
            ctrl.check_plant(p)
        stack = tuple(np.stack([getattr(p, k) for p in plants]) for k in "ABCD")
    d = stack_metrics(template, *stack, ctrl, options, n_jobs=n_jobs, keys=SUMMARY_KEYS)
    M = np.column_stack([d[k] for k in SUMMARY_KEYS])
    if traces is not None:
        _write_traces(traces, template, stack, ctrl, options, d["flag_unstable"], len(values))
    return M, sp.passed_many({k: d[k] for k in SUMMARY_KEYS}), np.asarray(d["flag_unstable"])


def _write_traces(
    traces: tuple[str, int, int], template: Any, stack: tuple[np.ndarray, ...], ctrl: Any,
    options: StepOptions, unstable: np.ndarray, k: int,
) -> None:  # fmt: skip
    """``folder/chunk_NNNNNN.npz``: ``t``, ``theta``, ``alpha``, ``u`` (``(k, T)``, rad, rad,
    V; NaN rows for unstable loops) and ``first`` (the chunk's first sample index) — the
    whole-horizon responses the metrics describe (one simulation more per chunk)."""
    from ..sim.batch import batch_loop, batch_step
    from ..sim.closed_loop import closed_loop_arrays
    from ..sim.linear import time_grid
    from .batch import _rows, _shape_block

    folder, index, first = traces
    o = options
    t = time_grid(o.t_end, o.dt)
    ih, ia = _rows(template)
    pn = template.n_outputs
    Y = np.full((k, t.size, 3), np.nan)
    ok = np.nonzero(~np.asarray(unstable, bool))[0]
    A, B, C, D = (a[ok] for a in stack)
    lc = ctrl.controller(template)
    if ok.size and (o.delay or o.vmax is not None or o.sample_rate is not None):
        if ctrl.shaper is not None:
            raise DesignError("--keep-traces: a shaped design with --delay, --vmax or "
                              "--sample-rate is not supported")  # fmt: skip
        Yl = batch_loop(A, B, C, D, lc, o)
        Y[ok, :, 0] = Yl[:, :, ih]
        Y[ok, :, 1] = Yl[:, :, ia] if ia is not None else 0.0
        Y[ok, :, 2] = Yl[:, :, pn]
    elif ok.size:
        Acl, Bcl, Ccl, Dcl = closed_loop_arrays(A, B, C, D, lc)
        rows = [ih, ia if ia is not None else ih, pn]
        Yc = batch_step(Acl, Bcl, Ccl[:, rows], Dcl[:, rows], amplitude=o.target,
                        t_end=o.t_end, dt=o.dt)  # fmt: skip
        if ia is None:
            Yc[:, :, 1] = 0.0
        Y[ok] = _shape_block(Yc, [ctrl.shaper] * ok.size, o.dt)
    path = os.path.join(folder, f"chunk_{index:06d}.npz")
    tmp = path + ".part.npz"
    np.savez(tmp, t=t, theta=Y[:, :, 0], alpha=Y[:, :, 1], u=Y[:, :, 2], first=first)
    os.replace(tmp, path)  # a chunk recomputed elsewhere (a lost worker) rewrites it whole


def _run_dask(
    scheduler: str | None,
    n_jobs: int,
    chunks: list[np.ndarray],
    head: tuple[Any, ...],
    tail: tuple[Any, ...],
    traces: list[Any],
    on_chunk: Callable[[int, int], None] | None = None,
) -> tuple[list[tuple[np.ndarray, ...]], dict[str, Any]]:
    """The chunks on a ``dask.distributed`` cluster (a local one without ``scheduler``),
    streamed: at most a few chunks per worker in flight, only their metrics come back,
    placed by chunk index (the numbers do not depend on the order of completion, the
    number of workers or a worker lost and its chunks recomputed — ``dask.distributed``
    reschedules the tasks of a lost worker). Returns the parts and the resources used
    (workers, chunks, peak resident memory of the client and of each worker, MiB)."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise DesignError(
            "the dask backend needs dask.distributed, which is not installed; "
            "install the extra: pip install 'flexlink[distributed]'"
        ) from exc
    cluster = None
    try:
        if scheduler:
            client = Client(scheduler, timeout="10s")
        else:
            cluster = LocalCluster(
                n_workers=max(1, n_jobs), threads_per_worker=1, dashboard_address=None
            )
            client = Client(cluster)
    except OSError as exc:
        raise DesignError(f"cannot reach dask scheduler {scheduler!r}: {exc}") from exc
    parts: list[Any] = [None] * len(chunks)
    res: dict[str, Any] = {"chunks": len(chunks)}
    try:
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        res["workers"] = workers
        window = 4 * workers
        futs: dict[Any, int] = {}
        pending = iter(enumerate(chunks))

        def submit(i: int, c: np.ndarray) -> Any:
            f = client.submit(_run_chunk, *head, c, *tail, traces=traces[i], pure=False)
            futs[f] = i
            return f

        ac = as_completed([submit(i, c) for i, c in itertools.islice(pending, window)])
        done = 0
        for f in ac:
            parts[futs.pop(f)] = f.result()
            f.release()
            done += 1
            if on_chunk is not None:
                on_chunk(done, len(chunks))
            for i, c in itertools.islice(pending, 1):
                ac.add(submit(i, c))
        try:
            rss = client.run(_peak_rss_mib)
            res["peak_rss_mib_workers"] = [round(v, 1) for v in rss.values()]
        except Exception:  # noqa: BLE001 - a worker leaving at the end: no figure, no failure
            res["peak_rss_mib_workers"] = []
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    res["peak_rss_mib_client"] = round(_peak_rss_mib(), 1)
    return parts, res


def _peak_rss_mib() -> float:
    """Peak resident memory of this process (MiB; ``ru_maxrss`` is KiB on Linux)."""
    import resource
    import sys

    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / (2**20 if sys.platform == "darwin" else 2**10)


def monte_carlo(
    model: str,
    controller: Any,
    *,
    n: int = 1000,
    perturb: float = 0.3,
    seed: int = 0,
    params: Sequence[str] | None = None,
    base_overrides: Mapping[str, Any] | None = None,
    specs: Specs | None = None,
    options: StepOptions | None = None,
    backend: str = "auto",
    n_jobs: int = 2,
    scheduler: str | None = None,
    chunk_size: int = 1000,
    keep_traces: str | None = None,
    on_chunk: Callable[[int, int], None] | None = None,
) -> MonteCarloResult:
    """Run the Monte Carlo study.

    Parameters
    ----------
    model : str
        Bundled model name or model file.
    controller : StateFeedback
        Designed on the nominal model.
    n, perturb, seed, params
        Number of samples, relative half-width, seed, parameter names (default all).
    options : StepOptions, optional
        The simulated step (target, horizon, grid, delay, saturation, sample rate).
    backend : {"auto", "vectorized", "joblib", "dask"}
        ``"vectorized"``: one process, batches of closed loops stepped together in
        ``n_jobs`` threads. ``"joblib"``: the same chunks over ``n_jobs`` local processes
        (each pays the start-up: slower on two cores). ``"dask"``: the chunks streamed
        over a ``dask.distributed`` cluster (``scheduler``, else a local cluster of
        ``n_jobs`` worker processes), only their metrics kept. ``"auto"`` (default):
        vectorized, or dask when ``scheduler`` is given. The numbers are identical
        whatever the backend, the number of workers or ``chunk_size``.
    n_jobs : int
        Threads for ``vectorized``, processes for ``joblib`` and a local dask cluster.
    scheduler : str, optional
        Address of a ``dask.distributed`` scheduler (needs the ``distributed`` extra).
    chunk_size : int
        Samples per task.
    keep_traces : str, optional
        A folder: every chunk also writes its whole-horizon trajectories there
        (``chunk_NNNNNN.npz``: ``t``, ``theta``, ``alpha``, ``u``, ``first``; about 120 kB
        per sample on the default grid). By default only the metrics are kept. On a
        cluster the folder must be shared by the workers.
    on_chunk : callable, optional
        ``on_chunk(done, total)`` after each chunk (progress; dask and vectorized).
    """
    specs = specs or Specs()
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise DesignError(f"--chunk-size must be a positive integer, got {chunk_size!r}")
    if scheduler:
        backend = "dask"
    if backend == "auto":
        backend = "vectorized"
    if backend not in ("vectorized", "joblib", "dask"):
        raise DesignError(f"backend must be auto, vectorized, joblib or dask, got {backend!r}")
    names, values = sample_parameters(
        model, n, perturb=perturb, seed=seed, params=params, base_overrides=base_overrides
    )
    base = dict(base_overrides or {})
    cdict = controller.to_dict()
    sim = options if options is not None else StepOptions()
    sdict = specs.to_dict()
    chunks = [values[i : i + chunk_size] for i in range(0, n, chunk_size)]
    traces: list[Any] = [None] * len(chunks)
    if keep_traces is not None:
        folder = os.path.abspath(os.fspath(keep_traces))
        if os.path.exists(folder) and not os.path.isdir(folder):
            raise DesignError(f"--keep-traces: {folder!r} exists and is not a folder")
        os.makedirs(folder, exist_ok=True)
        traces = [(folder, i, i * chunk_size) for i in range(len(chunks))]
    resources: dict[str, Any] = {}
    if backend == "vectorized":
        parts = []
        for i, c in enumerate(chunks):
            parts.append(_run_chunk(model, base, cdict, names, c, sim, sdict, n_jobs, traces[i]))
            if on_chunk is not None:
                on_chunk(i + 1, len(chunks))
    elif backend == "joblib":
        from joblib import Parallel, delayed

        parts = Parallel(n_jobs=n_jobs)(
            delayed(_run_chunk)(model, base, cdict, names, c, sim, sdict, 1, traces[i])
            for i, c in enumerate(chunks)
        )
    else:
        parts, resources = _run_dask(scheduler, n_jobs, chunks, (model, base, cdict, names),
                                     (sim, sdict), traces, on_chunk)  # fmt: skip
    M = np.vstack([p[0] for p in parts])
    passed = np.concatenate([p[1] for p in parts])
    unstable = np.concatenate([p[2] for p in parts])
    metrics = {k: M[:, j] for j, k in enumerate(SUMMARY_KEYS)}
    return MonteCarloResult(
        n=n,
        distribution={k: summarize(v) for k, v in metrics.items()},
        fraction_meeting_specs=float(passed.mean()),
        parameters=names,
        perturb=perturb,
        seed=seed,
        samples=values,
        metrics=metrics,
        passed=passed,
        unstable=unstable,
        backend=backend,
        traces=None if keep_traces is None else os.path.abspath(os.fspath(keep_traces)),
        resources=resources,
    )
