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
``sample_rate`` in the options) are stepped together by
:func:`flexlink.sim.batch.batch_loop` (one design on plants of one shape), else one
at a time through :func:`step_response`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense
from ..metrics import METRIC_KEYS, SUMMARY_KEYS, step_metrics_batch
from ..sim.options import StepOptions
from .simulate import deflection_output, hub_output

__all__ = ["closed_loop_metrics", "closed_loop_stack", "stack_metrics"]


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
    keys: Sequence[str] | None = None,
) -> dict[str, np.ndarray]:
    """Step metrics of every plant/design pair, keys as :func:`flexlink.metrics.step_metrics_batch`.

    ``n_jobs`` threads share the chunks (numpy releases the GIL in its kernels); the
    numbers do not depend on it.

    One of ``plants``/``controllers`` may be a single object (broadcast). Unstable
    closed loops give NaN metrics (and ``flag_unstable``). The numbers equal
    :func:`step_response` one case at a time. ``keys`` (default all of
    :data:`~flexlink.metrics.METRIC_KEYS`) limits the metrics returned (the flags are
    always there); asking only for :data:`~flexlink.metrics.SUMMARY_KEYS` lets one
    design on many plants stop each simulation where its tail provably cannot change
    them (:func:`stack_metrics`).
    """
    o = options if options is not None else StepOptions()
    if isinstance(plants, LinearModel):
        plants = [plants] * len(controllers)
    if not isinstance(controllers, Sequence):
        controllers = [controllers] * len(plants)
    same = all(c is controllers[0] for c in controllers)
    shapes = {(as_dense(p.A).shape, as_dense(p.C).shape) for p in plants}
    if same and len(shapes) == 1:
        for p in plants[1:]:
            controllers[0].check_plant(p)
        stack = [np.stack([as_dense(getattr(p, k)) for p in plants]) for k in "ABCD"]
        return stack_metrics(plants[0], *stack, controllers[0], o, n_jobs=n_jobs, keys=keys)
    if o.delay or o.vmax is not None or o.sample_rate is not None:
        return _select(_one_at_a_time(plants, controllers, o), keys)
    A, B, C, D, ok = closed_loop_stack(plants, controllers)
    shapers = [c.shaper for c in controllers]
    return _select(_continuous(A, B, C, D, ok, shapers, o, n_jobs), keys)


def _select(out: dict[str, np.ndarray], keys: Sequence[str] | None) -> dict[str, np.ndarray]:
    if keys is None:
        return out
    bad = [k for k in keys if k not in METRIC_KEYS]
    if bad:
        raise ValueError(f"unknown metric {bad[0]!r}; choose among {list(METRIC_KEYS)}")
    return {k: v for k, v in out.items() if k in keys or k.startswith("flag_")}


def stack_metrics(
    template: LinearModel,
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    design: Any,
    options: StepOptions | None = None,
    *,
    n_jobs: int = 1,
    keys: Sequence[str] | None = None,
) -> dict[str, np.ndarray]:
    """Step metrics of one design on stacked plant matrices ``A (N, n, n)``, ...

    ``template`` gives the states, inputs and outputs shared by every plant (e.g. the
    nominal model of a Monte Carlo study whose samples come from
    :meth:`flexlink.models.base.Model.linearize_many`). The numbers equal
    :func:`closed_loop_metrics` on the plants one by one.

    When only :data:`~flexlink.metrics.SUMMARY_KEYS` are asked for, a continuous loop
    without shaping is simulated only until a rigorous Lyapunov bound on the rest of
    its response (:func:`flexlink.sim.batch.step_tail_bounds`) shows that no later
    sample can change any of them (settled inside the band, below the peak, the
    deflection and the voltage extremes); cases without such a proof run to the end.
    """
    o = options if options is not None else StepOptions()
    design.check_plant(template)
    A, B, C, D = (np.asarray(M, dtype=float) for M in (A, B, C, D))
    if o.delay or o.vmax is not None or o.sample_rate is not None:
        if design.shaper is None:
            return _select(_stepped_batch(template, (A, B, C, D), design, o, n_jobs, keys), keys)
        plants = [template.replace(A=A[i], B=B[i], C=C[i], D=D[i]) for i in range(A.shape[0])]
        return _select(_one_at_a_time(plants, [design] * len(plants), o), keys)
    from ..sim.closed_loop import closed_loop_arrays

    Acl, Bcl, Ccl, Dcl = closed_loop_arrays(A, B, C, D, design.controller(template))
    ih, ia = _rows(template)
    rows = [ih, ia if ia is not None else ih, template.n_outputs]
    Cs, Ds = Ccl[:, rows], Dcl[:, rows]
    if ia is None:
        Cs[:, 1] = 0.0
        Ds[:, 1] = 0.0
    ok = np.max(np.linalg.eigvals(Acl).real, axis=-1) < 0
    if (
        keys is not None
        and set(keys) <= set(SUMMARY_KEYS)
        and design.shaper is None
        and Acl.shape[1] <= _TAIL_MAX_STATES
    ):
        from ..sim.batch import batch_discretize

        Phi, Gam = batch_discretize(Acl, Bcl, o.dt)
        return _select(_truncated(Phi, Gam, Cs, Ds, ok, o, n_jobs), keys)
    return _select(_continuous(Acl, Bcl, Cs, Ds, ok, [design.shaper] * len(ok), o, n_jobs), keys)


def _continuous(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, ok: np.ndarray,
    shapers: Sequence[Any], o: StepOptions, n_jobs: int,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Every stable closed loop simulated over the whole horizon, then measured."""
    from ..sim.batch import batch_step

    N = len(ok)
    out = _nan_metrics(N)
    out["flag_unstable"] = ~ok
    idx = np.nonzero(ok)[0]
    if idx.size == 0:
        return out
    shapers = [shapers[i] for i in idx]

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
    _scatter(out, res, idx)
    return out


def _scatter(out: dict[str, np.ndarray], res: dict[str, np.ndarray], idx: np.ndarray) -> None:
    N = len(out["flag_unstable"])
    for k, v in res.items():
        if k not in out:
            out[k] = np.zeros(N, bool) if v.dtype == bool else np.full(N, np.nan)
        out[k][idx] = v


#: the tail bound solves an n^2 x n^2 Lyapunov system per loop: small loops only
_TAIL_MAX_STATES = 12
#: loops per group whose tail bounds are formed together (threads share the groups)
_TAIL_GROUP = 500


def _truncated(
    Phi: np.ndarray, Gam: np.ndarray, C: np.ndarray, D: np.ndarray, ok: np.ndarray,
    o: StepOptions, n_jobs: int, lift: int = 1, z0: np.ndarray | None = None,
    tail_ops: dict[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:  # fmt: skip
    """The summary metrics, each loop simulated only as far as they can still change.

    ``Phi``, ``Gam``, ``C``, ``D``: the loops discretised on the grid, or lifted to
    ``lift`` grid samples per step (a sampled controller, :func:`flexlink.sim.batch.lifted_loop`);
    ``z0`` their initial states (default zero); ``tail_ops`` their
    :func:`flexlink.sim.batch.tail_operators` if already formed."""
    from ..sim.batch import _map

    N = len(ok)
    out = _nan_metrics(N)
    out["flag_unstable"] = ~ok
    idx = np.nonzero(ok)[0]
    if idx.size == 0:
        return out
    Phi, Gam = Phi[idx], Gam[idx]
    groups = [slice(g0, min(g0 + _TAIL_GROUP, idx.size)) for g0 in range(0, idx.size, _TAIL_GROUP)]

    def group(g: slice) -> list[tuple[np.ndarray, dict[str, np.ndarray]]]:
        x0 = None if z0 is None else z0[idx[g]]
        tops = None if tail_ops is None else {k: v[idx[g]] for k, v in tail_ops.items()}
        return _truncated_group(Phi[g], Gam[g], C[idx[g]], D[idx[g]], o, g.start, lift, x0,
                                tail_ops=tops)  # fmt: skip

    for parts in _map(group, groups, n_jobs):  # type: ignore[arg-type]
        for sel, m in parts:
            _scatter(out, m, idx[sel])
    return out


def _truncated_group(
    Phi: np.ndarray, Gam: np.ndarray, Cs: np.ndarray, Ds: np.ndarray, o: StepOptions,
    offset: int, lift: int = 1, z0: np.ndarray | None = None, prefix: np.ndarray | None = None,
    tail_ops: dict[str, np.ndarray] | None = None,
) -> list[tuple[np.ndarray, dict[str, np.ndarray]]]:  # fmt: skip
    """One group of loops: tail bounds, a horizon per loop, the windows simulated in
    blocks of similar length, longer windows where the bound is not yet conclusive.

    ``prefix`` ``(n, K, 3)``: the first ``K`` grid samples already simulated (a saturated
    start); the loops then run linearly from the states ``z0`` at sample ``K``."""
    from ..sim.batch import step_tail_bounds
    from ..sim.linear import time_grid

    t = time_grid(o.t_end, o.dt)
    T = t.size
    K = 0 if prefix is None else prefix.shape[1]
    n = Phi.shape[0]
    amp = np.full(n, float(o.target))
    tb = step_tail_bounds(Phi, Gam, Cs, Ds, amp, T - K, block=_BLOCK, x0=z0, lift=lift,
                          ops=tail_ops)  # fmt: skip
    bound, y_inf, starts = tb["bound"], tb["y_inf"], tb["starts"] + K
    ops = (tb["P"], tb["S"], tb["CPT"], tb["CS"], tb["states"])
    if prefix is not None:
        y0 = prefix[:, 0, 0]
    elif z0 is not None:
        y0 = np.einsum("ci,ci->c", Cs[:, 0], z0) + Ds[:, 0, 0] * amp
    else:
        y0 = Ds[:, 0, 0] * amp
    # first guess: the first block start after which every sample is inside the band
    step_lo = np.abs(y_inf[:, 0] - y0) - bound[:, -1, 0]
    settle = bound[:, :, 0] + bound[:, -1:, 0] < _THR * step_lo[:, None] * (1 - 1e-9)
    need = _horizon(settle, starts, T)
    done: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
    todo = np.arange(n)
    work = [np.empty(0)]  # the windows' outputs, one buffer (no fresh memory per window)
    for attempt in range(_ATTEMPTS):
        if todo.size == 0:
            break
        if attempt == _ATTEMPTS - 1:
            need[todo] = T  # still no proof: the whole horizon
        redo = []
        order = todo[np.argsort(need[todo], kind="stable")]
        for sel in _similar_windows(order, need[order]):
            pre = None if prefix is None else prefix[sel]
            ok, m = _window(Phi[sel], Gam[sel], Cs[sel], Ds[sel], amp[sel], t,
                            int(need[sel].max()), bound[sel], y_inf[sel], starts,
                            tuple(a[sel] for a in ops), need, sel, lift, pre, work)  # fmt: skip
            done.append((sel[ok] + offset, {k: v[ok] for k, v in m.items()}))
            redo.append(sel[~ok])
        todo = np.concatenate(redo) if redo else np.zeros(0, int)
    return done


def _window(
    Phi: np.ndarray, Gam: np.ndarray, Cs: np.ndarray, Ds: np.ndarray, amp: np.ndarray,
    t: np.ndarray, To: int, bound: np.ndarray, y_inf: np.ndarray, starts: np.ndarray,
    ops: tuple[np.ndarray, ...], need: np.ndarray, sel: np.ndarray, lift: int = 1,
    prefix: np.ndarray | None = None, work: list[np.ndarray] | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:  # fmt: skip
    """Simulate and measure the first ``To`` samples of some loops; which are proved
    (``need`` is updated for the others). A loop whose only open question is a peak
    after the window (a response that approaches its final value from below) has the
    rest of its first output scanned for the overshoot alone. ``ops``: the block
    operators ``(P, S, CPT, CS)`` and the states at the block starts
    (:func:`flexlink.sim.batch.step_tail_bounds`)."""
    from ..sim.batch import _run_chunk

    T = t.size
    K = 0 if prefix is None else prefix.shape[1]
    xs = ops[4]
    Y, y_last = _run_chunk(Phi, Gam, Cs, Ds, amp, None, T - K, _BLOCK, T_out=To - K,
                           ops=ops[:4], states=xs, lift=lift, head=prefix, work=work)  # fmt: skip
    m = step_metrics_batch(
        t[:To], Y[:, :, 0], target=float(amp[0]), alpha=Y[:, :, 1], u=Y[:, :, 2],
        final_value=y_last[:, 0], keys=_WINDOW_KEYS,
    )  # fmt: skip
    if To >= T:
        return np.ones(len(Y), bool), m
    req_all, req_rest = _tail_horizon(Y, y_last, bound, y_inf, m, starts, T)
    ok = req_all <= To
    pk = ~ok & (req_rest <= To)
    if pk.any():
        # the rest of the hub angle only (no window again): its extremes give the
        # overshoot. S = (y - y0) sgn / |step| is monotone in y, so its maximum is that
        # of y (or of -y), computed as step_metrics_batch does
        hi, lo = _run_chunk(Phi[pk], Gam[pk], Cs[pk], Ds[pk], amp[pk], None, T - K, _BLOCK,
                            T_out=To - K, ops=tuple(a[pk] for a in ops[:4]),
                            tail_extremes=True, states=xs[pk], lift=lift, window=False)[2]  # fmt: skip
        y0 = Y[pk, 0, 0]
        step = y_last[pk, 0] - y0
        fac = np.where(step >= 0, 1.0, -1.0) / np.where(step == 0, 1.0, np.abs(step))
        s_tail = np.where(fac > 0, (hi - y0) * fac, (lo - y0) * fac)
        s_win = (m["peak_value"][pk] - y0) * fac
        m["overshoot_pct"][pk] = 100.0 * np.maximum(np.maximum(s_win, s_tail) - 1.0, 0.0)
        ok |= pk
    grow = ~ok & (req_rest > To)
    need[sel[grow]] = np.maximum(req_rest[grow], To + 1)
    return ok, m


#: what a window measures: the summary, and the peak for a scanned rest
_WINDOW_KEYS = (*SUMMARY_KEYS, "peak_value")
#: windows tried per loop (each as long as the last one's bound asks), the last one whole
_ATTEMPTS = 5


def _similar_windows(order: np.ndarray, need: np.ndarray) -> list[np.ndarray]:
    """Cut loops sorted by window length into chunks of similar length (within 25 %)
    and of about :data:`_WINDOW_VALUES` output values each."""
    out = []
    i = 0
    while i < order.size:
        j = int(np.searchsorted(need, need[i] * 1.25, side="right"))
        per = max(1, int(_WINDOW_VALUES // (3 * max(1, int(need[i])))))
        j = max(i + 1, min(j, i + per))
        out.append(order[i:j])
        i = j
    return out


#: samples per block of the propagation (and of the tail bounds)
_BLOCK = 64
#: the settling band of step_response's metrics (step_metrics_batch's default)
_THR = 0.02
#: output values per simulated window chunk (cache-sized)
_WINDOW_VALUES = 7.5e5


def _horizon(cond: np.ndarray, starts: np.ndarray, T: int) -> np.ndarray:
    """Samples to simulate: up to the first block start from which ``cond`` holds at
    every later block start (the whole horizon ``T`` if it never does)."""
    tail = np.flip(np.logical_and.accumulate(np.flip(cond, 1), axis=1), 1)
    k = np.argmax(tail, axis=1)
    return np.where(tail.any(axis=1), np.minimum(starts[k] + 1, T), T)


def _tail_horizon(
    Y: np.ndarray, y_last: np.ndarray, bound: np.ndarray, y_inf: np.ndarray,
    m: dict[str, np.ndarray], starts: np.ndarray, T: int,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Samples after which no later sample can change a summary metric (per loop),
    from the window's values and the tail bounds (``bound[:, s]`` bounds
    ``|y_j - y_inf|`` for every ``j >= starts[s]``); ``T`` where nothing is proved.
    Returned twice: for every summary metric, and for all but the overshoot."""
    y = Y[:, :, 0]
    y0, yf = y[:, 0], y_last[:, 0]
    step = yf - y0
    sgn = np.where(step >= 0, 1.0, -1.0)
    b0, b1, b2 = bound[:, :, 0], bound[:, :, 1], bound[:, :, 2]
    # settled: |y_j - yf| <= |y_j - y_inf| + |yf - y_inf| stays inside the band
    cond = (b0 + b0[:, -1:]) < _THR * np.abs(step)[:, None] * (1 - 1e-9)
    # the peak in the step direction (overshoot) is in the window (the peak value is
    # where (y - y0) sgn is largest)
    smax = (m["peak_value"] - y0) * sgn
    peak = ((y_inf[:, 0] - y0) * sgn)[:, None] + b0 < (smax * (1 - 1e-12))[:, None]
    # the deflection's signed extremum cannot change (metrics.signed_extremum's tie rule)
    # (|max_deflection| <= the largest swing either way: a safe stand-in for it)
    big = np.deg2rad(np.abs(m["max_deflection_deg"]))
    ta = np.abs(y_inf[:, 1])[:, None] + b1
    cond &= (ta == 0) | (ta < (big * (1 - 2e-3))[:, None])
    # the voltage peak
    tu = np.abs(y_inf[:, 2])[:, None] + b2
    cond &= (tu == 0) | (tu < (m["peak_voltage"] * (1 - 1e-12))[:, None])
    bad = ~np.isfinite(m["rise_time"]) | ~np.isfinite(m["settling_time"])
    bad |= m["flag_zero_step"] | m["flag_nonfinite"] | m["flag_not_settled"]
    req_all = np.where(bad, T, _horizon(cond & peak, starts, T))
    return req_all, np.where(bad, T, _horizon(cond, starts, T))


def _stepped_batch(
    p0: LinearModel,
    stack: tuple[np.ndarray, ...],
    design: Any,
    o: StepOptions,
    n_jobs: int = 1,
    keys: Sequence[str] | None = None,
) -> dict[str, np.ndarray]:
    """Delay, saturation or sampling: the stepped loop vectorised over the plants
    (``stack`` = the plants' ``(A, B, C, D)`` stacked; ``p0`` names their signals).

    A loop is unstable (NaN metrics, ``flag_unstable``) when its continuous loop is or
    when the loop simulated — the plant ZOH on the grid, the command delayed and sampled
    (:func:`flexlink.sim.batch.lifted_loop`, saturation aside) — is. For the summary
    metrics, the linear loop lifted to the controller period goes through the truncated
    path (:func:`_truncated`); with saturation, each loop is stepped only until a tail
    bound proves its command can never reach the limit again, and continues linearly
    from there (:func:`_saturated`). The numbers equal ``step_response`` one plant at a
    time."""
    from ..sim.batch import batch_discretize, batch_loop, lifted_loop, loop_setup
    from ..sim.closed_loop import closed_loop_arrays

    ctrl = design.controller(p0)
    A, B, C, D = stack
    N = A.shape[0]
    out = _nan_metrics(N)
    # stability of the continuous loop, as design.closed_loop_eigenvalues(plant)
    Acl = closed_loop_arrays(A, B, C, D, ctrl)[0]
    ok = np.max(np.linalg.eigvals(Acl).real, axis=-1) < 0
    ih, ia = _rows(p0)
    pn = p0.n_outputs
    cd, ratio, d, ulim = loop_setup(ctrl, o)
    idx = np.nonzero(ok)[0]
    if idx.size == 0:
        out["flag_unstable"] = ~ok
        return out
    Phi, Gam = batch_discretize(A[idx], B[idx], o.dt)
    M, g, H, h, probe = lifted_loop(Phi, Gam, C[idx], D[idx], cd, ratio, d, [ih, ia])
    summary = keys is not None and set(keys) <= set(SUMMARY_KEYS) and design.shaper is None
    fast = summary and probe.nz <= _TAIL_MAX_STATES and probe.m == 1
    with np.errstate(all="ignore"):
        # the truncated path's tail bounds use the eigenvectors too: one decomposition
        mu, V = np.linalg.eig(M) if fast else (np.linalg.eigvals(M), None)
        stable = np.max(np.abs(mu), axis=-1) < 1
    # a loop whose linear part diverges: no numbers (saturated, it chatters at the limit)
    ok[idx[~stable]] = False
    out["flag_unstable"] = ~ok
    keep = np.nonzero(stable)[0]
    idx = idx[keep]
    if idx.size == 0:
        return out
    if fast:
        from ..sim.batch import tail_operators

        M, g, H, h, Phi, Gam = M[keep], g[keep], H[keep], h[keep], Phi[keep], Gam[keep]
        tops = tail_operators(M, g, H, h, np.full(idx.size, float(o.target)),
                              eig=(mu[keep], V[keep]))  # fmt: skip
        z0 = None
        if probe.nc and np.any(cd.x0):
            z0 = np.zeros((idx.size, probe.nz))
            z0[:, probe.n : probe.n + probe.nc] = cd.x0
        lims = [o.vmax] + ([ulim] if probe.nc else [])
        lims = [float(v) for v in lims if v is not None]
        if not lims:
            res = _truncated(M, g, H, h, np.ones(idx.size, bool), o, n_jobs, ratio, z0, tops)
        else:
            plant = (Phi, Gam, C[idx], D[idx])
            res = _saturated(plant, (M, g, H, h), tops, cd, (ratio, d, o.vmax, ulim),
                             min(lims), [ih, ia], o, n_jobs)  # fmt: skip
        res.pop("flag_unstable", None)
        _scatter(out, res, idx)
        return out

    def reduce(t: np.ndarray, Y: np.ndarray, sl: slice) -> dict[str, np.ndarray]:
        alpha = Y[:, :, ia] if ia is not None else np.zeros_like(Y[:, :, ih])
        return step_metrics_batch(
            t, Y[:, :, ih], target=o.target, alpha=alpha, u=Y[:, :, pn:], keys=keys
        )

    res = batch_loop(A[idx], B[idx], C[idx], D[idx], ctrl, o, reduce=reduce, n_jobs=n_jobs)
    _scatter(out, res, idx)
    return out


#: grid samples between two checks that a saturated loop has become linear for good
_SAT_CHECK = 32
#: loops stepped together through the saturated start (threads share the groups)
_SAT_GROUP = 500
#: the loops proved linear go through the truncated path together at the first check
#: after each multiple of this many grid samples: a loop's release depends on the loop
#: alone (the numbers do not depend on the chunks or groups), and few calls are made
_SAT_RELEASE = 128


def _saturated(
    plant: tuple[np.ndarray, ...], lifted: tuple[np.ndarray, ...],
    tail_ops: dict[str, np.ndarray], cd: Any,
    loop: tuple[int, int, float | None, float | None], lim: float, rows: list[int | None],
    o: StepOptions, n_jobs: int,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Summary metrics of saturated loops: stepped (:class:`flexlink.sim.batch.SteppedLoop`)
    until the tail bound of the linear loop from the current state (lifted,
    :func:`flexlink.sim.batch.tail_bound`) shows the command stays below ``lim`` forever —
    from then on the saturated loop *is* the linear one — then the truncated linear path
    from that state with the stepped samples as its prefix. Loops never proved linear are
    stepped to the end. ``tail_ops``: :func:`flexlink.sim.batch.tail_operators` of the
    lifted loops."""
    from ..sim.batch import _map

    N = plant[0].shape[0]
    out = _nan_metrics(N)
    out["flag_unstable"][:] = False
    groups = [slice(g0, min(g0 + _SAT_GROUP, N)) for g0 in range(0, N, _SAT_GROUP)]

    def group(g: slice) -> list[tuple[np.ndarray, dict[str, np.ndarray]]]:
        return _saturated_group(tuple(a[g] for a in plant), tuple(a[g] for a in lifted),
                                {k: v[g] for k, v in tail_ops.items()}, cd, loop, lim, rows,
                                o, g.start)  # fmt: skip

    for parts in _map(group, groups, n_jobs):  # type: ignore[arg-type]
        for sel, m in parts:
            _scatter(out, m, sel)
    return out


def _saturated_group(
    plant: tuple[np.ndarray, ...], lifted: tuple[np.ndarray, ...],
    ops: dict[str, np.ndarray], cd: Any,
    loop: tuple[int, int, float | None, float | None], lim: float, rows: list[int | None],
    o: StepOptions, offset: int,
) -> list[tuple[np.ndarray, dict[str, np.ndarray]]]:  # fmt: skip
    from ..sim.batch import SteppedLoop, tail_bound
    from ..sim.linear import time_grid

    ratio, d, vmax, ulim = loop
    Phi, Gam, C, D = plant
    M, g, H, h = lifted
    t = time_grid(o.t_end, o.dt)
    T = t.size
    n = Phi.shape[0]
    amp = np.full(n, float(o.target))
    with np.errstate(over="ignore", invalid="ignore"):
        sl = SteppedLoop(Phi, Gam, C, D, cd, amp, ratio, d, vmax, ulim)
        every = ratio * -(-_SAT_CHECK // ratio)
        active = np.arange(n)
        blocks: list[tuple[np.ndarray, np.ndarray]] = []  # (plants, outputs (3, len, .))
        done: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        proved = np.zeros(n, bool)
        k = 0
        while active.size:
            k1 = min(T, k + every)
            X = np.empty((k1 - k, sl.n, active.size))
            U = np.empty((k1 - k, sl.m, active.size))
            sl.run(k1, X, U)
            blocks.append((active, sl.outputs(X, U, rows)))
            k = k1
            if k >= T:
                Y = _gather(blocks, active)
                m = step_metrics_batch(t, Y[:, :, 0], target=o.target, alpha=Y[:, :, 1],
                                       u=Y[:, :, 2], keys=SUMMARY_KEYS)  # fmt: skip
                done.append((active + offset, m))
                break
            z = sl.state()
            new = proved[active]
            ask = np.nonzero(~new)[0]  # the bound only for loops not yet proved
            sub = {key: v[active[ask]] for key, v in ops.items()}
            b, y_inf = tail_bound(sub, z[ask, None, :], ratio)
            new[ask] = np.abs(y_inf[:, 2]) + b[:, 0, 2] < lim * (1 - 1e-9)
            proved[active] = new
            # a proved loop is still exact stepped: released at the epoch's first check
            if new.any() and (k - every) // _SAT_RELEASE < k // _SAT_RELEASE:
                rel = active[new]
                pre = _gather(blocks, rel)
                rel_ops = {key: v[rel] for key, v in ops.items()}
                for sel, m in _truncated_group(M[rel], g[rel], H[rel], h[rel], o, 0, ratio,
                                               z[new], pre, rel_ops):  # fmt: skip
                    done.append((rel[sel] + offset, m))
                sl.keep(~new)
                active = active[~new]
    return done


def _gather(blocks: list[tuple[np.ndarray, np.ndarray]], cols: np.ndarray) -> np.ndarray:
    """The stepped outputs of the loops ``cols`` so far: ``(len(cols), K, 3)``."""
    parts = [Y[:, :, np.searchsorted(act, cols)] for act, Y in blocks]
    return np.ascontiguousarray(np.concatenate(parts, axis=1).transpose(2, 1, 0))


def _stepped_stable(p: LinearModel, ctrl: Any, o: StepOptions) -> np.ndarray:
    """Whether the linear part of the stepped loop of ``p`` under ``ctrl`` (the plant ZOH
    on the grid, the command delayed and sampled; :func:`flexlink.sim.batch.lifted_loop`)
    is stable: its period map has every eigenvalue inside the unit circle."""
    from ..sim.batch import batch_discretize, lifted_loop, loop_setup

    ih, ia = _rows(p)
    cd, ratio, d, _ = loop_setup(ctrl, o)
    A, B, C, D = (as_dense(getattr(p, k))[None] for k in "ABCD")
    Phi, Gam = batch_discretize(A, B, o.dt)
    M = lifted_loop(Phi, Gam, C, D, cd, ratio, d, [ih, ia])[0]
    with np.errstate(all="ignore"):
        return np.max(np.abs(np.linalg.eigvals(M)), axis=-1) < 1


def _one_at_a_time(
    plants: Sequence[LinearModel], controllers: Sequence[Any], o: StepOptions
) -> dict[str, np.ndarray]:
    from .simulate import step_response

    N = len(plants)
    out = _nan_metrics(N)
    for i, (p, c) in enumerate(zip(plants, controllers, strict=True)):
        stable = np.max(c.closed_loop_eigenvalues(p).real) < 0
        if stable and (o.delay or o.vmax is not None or o.sample_rate is not None):
            stable = bool(_stepped_stable(p, c.controller(p), o)[0])
        out["flag_unstable"][i] = not stable
        if not stable:
            continue
        _, m = step_response(p, c, o)
        for k, v in m.to_dict().items():
            if k != "flags":
                out[k][i] = v
    return out
