"""Step metrics of many closed loops at once, through :func:`flexlink.sim.batch.batch_step`.

Used by the automatic design (many gains on one plant) and by the Monte Carlo study
(one gain on many plants). Each closed loop is :meth:`StateFeedback.closed_loop`
(reference as input; outputs θ, α and the voltage); a shaped reference is handled
by superposing the step response delayed by each impulse time (rounded to the
grid), which is what the sampled reference does in :mod:`flexlink.sim` as well.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..bondgraph.linear import LinearModel, as_dense
from .simulate import deflection_output, hub_output

__all__ = ["batch_step_metrics", "closed_loop_stack", "METRIC_KEYS"]

METRIC_KEYS: tuple[str, ...] = (
    "rise_time",
    "settling_time",
    "overshoot_pct",
    "steady_state_error_pct",
    "max_deflection_deg",
    "peak_voltage",
)


def closed_loop_stack(
    plants: Sequence[LinearModel], controllers: Sequence[Any]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stacked closed loops ``(A, B, C, D)`` with outputs ``[θ, α, V]``, and a stability mask."""
    As, Bs, Cs, Ds, ok = [], [], [], [], []
    for p, c in zip(plants, controllers, strict=True):
        cl = c.closed_loop(p)
        ih = cl.output_index(hub_output(p))
        an = deflection_output(p)
        rows = [ih, cl.output_index(an) if an else ih, cl.n_outputs - 1]
        A = as_dense(cl.A)
        C = as_dense(cl.C)[rows]
        D = as_dense(cl.D)[rows]
        if an is None:
            C[1] = 0.0
            D[1] = 0.0
        As.append(A)
        Bs.append(as_dense(cl.B))
        Cs.append(C)
        Ds.append(D)
        ok.append(bool(np.max(np.linalg.eigvals(A).real) < 0))
    return np.stack(As), np.stack(Bs), np.stack(Cs), np.stack(Ds), np.array(ok)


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


def _metrics_block(t: np.ndarray, Y: np.ndarray, target: float) -> np.ndarray:
    """Metrics of a block of trajectories Y (Nc, T, 3) -> (Nc, len(METRIC_KEYS))."""
    from ..metrics import step_metrics_batch

    d = step_metrics_batch(t, Y[:, :, 0], target=target, alpha=Y[:, :, 1], u=Y[:, :, 2])
    return np.column_stack([np.asarray(d[k], float) for k in METRIC_KEYS])


def batch_step_metrics(
    plants: Sequence[LinearModel] | LinearModel,
    controllers: Sequence[Any] | Any,
    *,
    target_deg: float = 80.0,
    t_end: float = 5.0,
    dt: float = 1e-3,
    **_: Any,
) -> np.ndarray:
    """Step metrics (rows: cases; columns: :data:`METRIC_KEYS`) of every plant/controller pair.

    One of ``plants``/``controllers`` may be a single object (broadcast). All controllers
    of one call must have the same closed-loop state count; each may have its own
    shaper. Unstable closed loops give NaN rows.
    """
    from ..sim.batch import batch_step

    if isinstance(plants, LinearModel):
        plants = [plants] * len(controllers)
    if not isinstance(controllers, Sequence):
        controllers = [controllers] * len(plants)
    A, B, C, D, ok = closed_loop_stack(plants, controllers)
    out = np.full((len(plants), len(METRIC_KEYS)), np.nan)
    idx = np.nonzero(ok)[0]
    if idx.size == 0:
        return out
    target = float(np.deg2rad(target_deg))

    shapers = [controllers[i].shaper for i in idx]

    def reduce(t: np.ndarray, Y: np.ndarray, sl: slice) -> dict[str, np.ndarray]:
        return {"m": _metrics_block(t, _shape_block(Y, shapers[sl], dt), target)}

    res = batch_step(
        A[idx], B[idx], C[idx], D[idx], amplitude=target, t_end=t_end, dt=dt, reduce=reduce
    )
    out[idx] = res["m"]
    return out
