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

import math
from collections.abc import Mapping, Sequence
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
    backend: str = "vectorized"

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"n": self.n}
        d.update(self.distribution)
        d["fraction_meeting_specs"] = self.fraction_meeting_specs
        d["parameters"] = list(self.parameters)
        d["perturb"] = self.perturb
        d["seed"] = self.seed
        d["backend"] = self.backend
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
) -> tuple[np.ndarray, np.ndarray]:
    """Metrics (k x len(SUMMARY_KEYS)) and pass flags for a block of samples."""
    from ..models.registry import load_model
    from .batch import closed_loop_metrics
    from .controller import controller_from_dict

    ctrl = controller_from_dict(controller)
    sp = Specs.from_dict(specs)
    plants = []
    for row in values:
        over = {**base_overrides, **{k: float(v) for k, v in zip(names, row, strict=True)}}
        plants.append(load_model(model, over).linearize().dense())
    d = closed_loop_metrics(plants, ctrl, options, n_jobs=n_jobs)
    M = np.column_stack([d[k] for k in SUMMARY_KEYS])
    return M, sp.passed_many({k: d[k] for k in SUMMARY_KEYS})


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
        (each pays the start-up: slower on two cores). ``"auto"`` (default): vectorized.
        ``"dask"`` is selected when ``scheduler`` is given. The numbers are identical.
    n_jobs : int
        Threads for ``vectorized``, processes for ``joblib``.
    scheduler : str, optional
        Address of a ``dask.distributed`` scheduler (needs the ``distributed`` extra).
    chunk_size : int
        Samples per task.
    """
    specs = specs or Specs()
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
    if backend == "vectorized":
        parts = [_run_chunk(model, base, cdict, names, c, sim, sdict, n_jobs) for c in chunks]
    elif backend == "joblib":
        from joblib import Parallel, delayed

        parts = Parallel(n_jobs=n_jobs)(
            delayed(_run_chunk)(model, base, cdict, names, c, sim, sdict) for c in chunks
        )
    else:
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise DesignError(
                "--scheduler needs dask.distributed, which is not installed; "
                "install the extra: pip install 'flexlink[distributed]'"
            ) from exc
        if not scheduler:
            raise DesignError("backend 'dask' needs a scheduler address")
        try:
            client = Client(scheduler, timeout="10s")
        except OSError as exc:
            raise DesignError(f"cannot reach dask scheduler {scheduler!r}: {exc}") from exc
        try:
            futs = [
                client.submit(_run_chunk, model, base, cdict, names, c, sim, sdict, pure=False)
                for c in chunks
            ]
            parts = client.gather(futs)
        finally:
            client.close()
    M = np.vstack([p[0] for p in parts])
    passed = np.concatenate([p[1] for p in parts])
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
        backend=backend,
    )
