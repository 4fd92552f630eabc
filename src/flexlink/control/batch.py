"""Step metrics of many closed loops at once: the batch path of the design search and
the Monte Carlo study.

Each case is a plant and a design; the design becomes its controller
(:meth:`StateFeedback.controller`, the same object :func:`step_response` runs), the
closed loops are stacked (:func:`flexlink.sim.closed_loop.closed_loop_arrays`: one
controller on many plants in one call), stepped together by
:func:`flexlink.sim.batch.batch_step` and measured by
:func:`flexlink.metrics.step_metrics_batch` chunk by chunk. A shaped reference is
handled by superposing the step response delayed by each impulse time (rounded to the
grid), which is what the sampled reference does in :mod:`flexlink.sim` as well.

Loops that are not linear time-invariant at the grid (``delay``, ``vmax`` or
``sample_rate`` in the options) run one at a time through :func:`step_response`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense
from ..metrics import METRIC_KEYS, step_metrics_batch
from ..sim.options import StepOptions
from .simulate import deflection_output, hub_output

__all__ = ["closed_loop_metrics", "closed_loop_stack"]


def _rows(plant: LinearModel) -> tuple[int, int | None]:
    ih = plant.output_index(hub_output(plant))
    an = deflection_output(plant)
    return ih, (plant.output_index(an) if an else None)


def closed_loop_stack(
    plants: Sequence[LinearModel], controllers: Sequence[Any]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stacked closed loops ``(A, B, C, D)`` with outputs ``[θ, α, V]``, and a stability mask.

    Every design becomes its controller object; one design on plants of one shape is
    closed in one vectorised call.
    """
    from ..sim.closed_loop import closed_loop_arrays, closed_loop_matrices

    same = all(c is controllers[0] for c in controllers)
    shapes = {(as_dense(p.A).shape, as_dense(p.C).shape) for p in plants}
    p0 = plants[0]
    if same and len(shapes) == 1:
        for p in plants[1:]:
            controllers[0].check_plant(p)
        A, B, C, D = closed_loop_arrays(
            *(np.stack([as_dense(getattr(p, k)) for p in plants]) for k in "ABCD"),
            controllers[0].controller(p0),
        )
    else:
        parts = [
            closed_loop_matrices(p, c.controller(p))
            for p, c in zip(plants, controllers, strict=True)
        ]
        A, B, C, D = (np.stack([pt[k] for pt in parts]) for k in range(4))
    ih, ia = _rows(p0)
    rows = [ih, ia if ia is not None else ih, p0.n_outputs]
    Cs, Ds = C[:, rows], D[:, rows]
    if ia is None:
        Cs[:, 1] = 0.0
        Ds[:, 1] = 0.0
    ok = np.max(np.linalg.eigvals(A).real, axis=-1) < 0
    return A, B, Cs, Ds, ok


def _shape_block(Y: np.ndarray, shapers: Sequence[Any], dt: float) -> np.ndarray:
    """Superpose delayed step responses, row by row (each case its own shaper or None)."""
    if all(s is None for s in shapers):
        return Y
    out = Y.copy()
    T = Y.shape[1]
    for i, sh in enumerate(shapers):
        if sh is None:
            continue
        row = np.zeros_like(Y[i])
        for a, ti in zip(sh.amplitudes, sh.times, strict=True):
            d = int(round(ti / dt))
            if d < T:
                row[d:] += a * Y[i, : T - d]
        out[i] = row
    return out


def _nan_metrics(n: int) -> dict[str, np.ndarray]:
    out = {k: np.full(n, np.nan) for k in METRIC_KEYS}
    out["flag_unstable"] = np.ones(n, bool)
    return out


def closed_loop_metrics(
    plants: Sequence[LinearModel] | LinearModel,
    controllers: Sequence[Any] | Any,
    options: StepOptions | None = None,
    *,
    n_jobs: int = 1,
) -> dict[str, np.ndarray]:
    """Step metrics of every plant/design pair, keys as :func:`flexlink.metrics.step_metrics_batch`.

    ``n_jobs`` threads share the chunks (numpy releases the GIL in its kernels); the
    numbers do not depend on it.

    One of ``plants``/``controllers`` may be a single object (broadcast). Unstable
    closed loops give NaN metrics (and ``flag_unstable``). The numbers equal
    :func:`step_response` one case at a time.
    """
    from ..sim.batch import batch_step

    o = options if options is not None else StepOptions()
    if isinstance(plants, LinearModel):
        plants = [plants] * len(controllers)
    if not isinstance(controllers, Sequence):
        controllers = [controllers] * len(plants)
    N = len(plants)
    if o.delay or o.vmax is not None or o.sample_rate is not None:
        same = all(c is controllers[0] for c in controllers)
        shapes = {(as_dense(p.A).shape, as_dense(p.C).shape) for p in plants}
        if same and len(shapes) == 1 and controllers[0].shaper is None:
            return _stepped_batch(plants, controllers[0], o, n_jobs)
        return _one_at_a_time(plants, controllers, o)
    A, B, C, D, ok = closed_loop_stack(plants, controllers)
    out = _nan_metrics(N)
    out["flag_unstable"] = ~ok
    idx = np.nonzero(ok)[0]
    if idx.size == 0:
        return out
    shapers = [controllers[i].shaper for i in idx]

    def reduce(t: np.ndarray, Y: np.ndarray, sl: slice) -> dict[str, np.ndarray]:
        Y = _shape_block(Y, shapers[sl], o.dt)
        return step_metrics_batch(t, Y[:, :, 0], target=o.target, alpha=Y[:, :, 1], u=Y[:, :, 2])

    res = batch_step(
        A[idx],
        B[idx],
        C[idx],
        D[idx],
        amplitude=o.target,
        t_end=o.t_end,
        dt=o.dt,
        reduce=reduce,
        n_jobs=n_jobs,
    )
    for k, v in res.items():
        if k not in out:
            out[k] = np.zeros(N, bool) if v.dtype == bool else np.full(N, np.nan)
        out[k][idx] = v
    return out


def _stepped_batch(
    plants: Sequence[LinearModel], design: Any, o: StepOptions, n_jobs: int = 1
) -> dict[str, np.ndarray]:
    """Delay, saturation or sampling: the stepped loop vectorised over the plants."""
    from ..sim.batch import batch_loop

    for p in plants:
        design.check_plant(p)
    p0 = plants[0]
    ctrl = design.controller(p0)
    N = len(plants)
    out = _nan_metrics(N)
    ev = np.stack([design.closed_loop_eigenvalues(p) for p in plants])
    ok = np.max(ev.real, axis=1) < 0
    out["flag_unstable"] = ~ok
    idx = np.nonzero(ok)[0]
    if idx.size == 0:
        return out
    ih, ia = _rows(p0)
    pn = p0.n_outputs

    def reduce(t: np.ndarray, Y: np.ndarray, sl: slice) -> dict[str, np.ndarray]:
        alpha = Y[:, :, ia] if ia is not None else np.zeros_like(Y[:, :, ih])
        return step_metrics_batch(t, Y[:, :, ih], target=o.target, alpha=alpha, u=Y[:, :, pn:])

    stack = [np.stack([as_dense(getattr(plants[i], k)) for i in idx]) for k in "ABCD"]
    res = batch_loop(*stack, ctrl, o, reduce=reduce, n_jobs=n_jobs)
    for k, v in res.items():
        if k not in out:
            out[k] = np.zeros(N, bool) if v.dtype == bool else np.full(N, np.nan)
        out[k][idx] = v
    return out


def _one_at_a_time(
    plants: Sequence[LinearModel], controllers: Sequence[Any], o: StepOptions
) -> dict[str, np.ndarray]:
    from .simulate import step_response

    N = len(plants)
    out = _nan_metrics(N)
    for i, (p, c) in enumerate(zip(plants, controllers, strict=True)):
        stable = np.max(c.closed_loop_eigenvalues(p).real) < 0
        out["flag_unstable"][i] = not stable
        if not stable:
            continue
        _, m = step_response(p, c, o)
        for k, v in m.to_dict().items():
            if k != "flags":
                out[k][i] = v
    return out
