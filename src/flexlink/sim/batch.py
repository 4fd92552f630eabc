"""Vectorised step responses of many linear systems at once (Monte Carlo).

Each system ``dx/dt = A_i x + B_i r``, ``y = C_i x + D_i r`` (one input, the
reference) is discretised exactly by ZOH — one batched :func:`scipy.linalg.expm`
on the stacked augmented matrices — and all systems are advanced together on the
grid, the batch as the fast (last) array axis. Results are produced chunk by chunk
and can be reduced (e.g. to step metrics with :func:`flexlink.metrics.step_metrics_batch`)
so that not every trajectory is kept. The closed loops of many plants under one
controller come from :func:`flexlink.sim.closed_loop.closed_loop_arrays`.

Examples
--------
>>> import numpy as np
>>> A = np.array([[[-1.0]], [[-2.0]]]); B = -A; C = np.ones((1, 1))
>>> Y = batch_step(A, B, C, t_end=1.0, dt=0.5)
>>> Y.shape
(2, 3, 1)
>>> bool(np.allclose(Y[1, :, 0], 1 - np.exp(-2 * np.array([0, 0.5, 1.0]))))
True
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.linalg

from ..errors import ShapeError
from .linear import SimulationError, time_grid

__all__ = ["batch_discretize", "batch_step", "stack_systems"]


def stack_systems(
    A: Any, B: Any = None, C: Any = None, D: Any = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Normalise batch input to arrays ``A (N,n,n), B (N,n,1), C (N,p,n), D (N,p,1)``.

    ``A`` may be a list of ``(A, B, C, D)`` tuples (``D`` may be omitted or None),
    or a stacked array with ``B``, ``C``, ``D`` stacked or shared (2-D).
    """
    if B is None and isinstance(A, list | tuple):
        rows = list(A)
        if not rows:
            raise ShapeError("batch of systems is empty")
        A_ = np.stack([np.asarray(r[0], float) for r in rows])
        B_ = np.stack([np.asarray(r[1], float).reshape(A_.shape[1], -1) for r in rows])
        C_ = np.stack([np.asarray(r[2], float).reshape(-1, A_.shape[1]) for r in rows])
        D_ = np.stack(
            [
                np.zeros((C_.shape[1], B_.shape[2]))
                if len(r) < 4 or r[3] is None
                else np.asarray(r[3], float).reshape(C_.shape[1], B_.shape[2])
                for r in rows
            ]
        )
    else:
        A_ = np.asarray(A, float)
        if A_.ndim == 2:
            A_ = A_[None]
        N, n = A_.shape[0], A_.shape[1]
        if B is None or C is None:
            raise ShapeError("batch_step needs B and C (or a list of (A, B, C, D) tuples)")
        B_ = np.asarray(B, float)
        B_ = np.broadcast_to(
            B_.reshape(n, -1) if B_.ndim < 3 else B_,
            (N, n, B_.shape[-1] if B_.ndim == 3 else B_.reshape(n, -1).shape[1]),
        )
        C_ = np.asarray(C, float)
        if C_.ndim == 1:
            C_ = C_[None, :]
        C_ = np.broadcast_to(C_, (N,) + C_.shape[-2:])
        D_ = np.zeros((N, C_.shape[1], B_.shape[2])) if D is None else np.asarray(D, float)
        if D_.ndim < 3:
            D_ = D_.reshape(C_.shape[1], B_.shape[2])
        D_ = np.broadcast_to(D_, (N, C_.shape[1], B_.shape[2]))
    N, n = A_.shape[0], A_.shape[1]
    if A_.shape != (N, n, n):
        raise ShapeError(f"batch A must have shape (N, n, n); got {A_.shape}")
    if B_.shape[:2] != (N, n) or B_.shape[2] != 1:
        raise ShapeError(
            f"batch B must have shape (N, {n}, 1) (one reference input); got {B_.shape}"
        )
    if C_.shape[0] != N or C_.shape[2] != n:
        raise ShapeError(f"batch C must have shape (N, p, {n}); got {C_.shape}")
    for nm, M in (("A", A_), ("B", B_), ("C", C_), ("D", D_)):
        if not np.all(np.isfinite(M)):
            bad = int(np.nonzero(~np.all(np.isfinite(M.reshape(N, -1)), axis=1))[0][0])
            raise ShapeError(f"batch {nm} of system {bad} is not finite")
    return A_, B_, C_, D_


def batch_discretize(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH of every system: ``Phi (N,n,n)``, ``Gamma (N,n,m)`` by one stacked ``expm``."""
    N, n, _ = A.shape
    m = B.shape[2]
    M = np.zeros((N, n + m, n + m))
    M[:, :n, :n] = A * dt
    M[:, :n, n:] = B * dt
    E = scipy.linalg.expm(M)
    return E[:, :n, :n], E[:, :n, n:]


def _run_chunk(
    Phi: np.ndarray,
    Gam: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    amp: np.ndarray,
    x0: np.ndarray | None,
    T: int,
) -> np.ndarray:
    """Advance a chunk; return Y of shape (Nc, T, p)."""
    Nc, n, _ = Phi.shape
    p = C.shape[1]
    PhiT = np.ascontiguousarray(Phi.transpose(1, 2, 0))  # (n, n, Nc): batch on the fast axis
    CT = np.ascontiguousarray(C.transpose(1, 2, 0))  # (p, n, Nc)
    g = np.ascontiguousarray((Gam[:, :, 0] * amp[:, None]).T)  # (n, Nc)
    yconst = (D[:, :, 0] * amp[:, None]).T  # (p, Nc)
    x = np.zeros((n, Nc)) if x0 is None else np.ascontiguousarray(x0.T)
    Y = np.empty((T, p, Nc))
    tmp = np.empty((n, Nc))
    ytmp = np.empty((p, Nc))
    for k in range(T):
        # y = C x + D r
        np.multiply(CT[:, 0], x[0], out=ytmp)
        for j in range(1, n):
            ytmp += CT[:, j] * x[j]
        np.add(ytmp, yconst, out=Y[k])
        if k == T - 1:
            break
        # x = Phi x + Gamma r
        np.multiply(PhiT[:, 0], x[0], out=tmp)
        for j in range(1, n):
            tmp += PhiT[:, j] * x[j]
        tmp += g
        x, tmp = tmp, x
    return np.ascontiguousarray(Y.transpose(2, 0, 1))


def batch_step(
    A: Any,
    B: Any = None,
    C: Any = None,
    D: Any = None,
    *,
    amplitude: Any = 1.0,
    t_end: float = 5.0,
    dt: float = 1e-3,
    x0: Any = None,
    reduce: Callable[[np.ndarray, np.ndarray, slice], dict[str, np.ndarray]] | None = None,
    chunk: int | None = None,
    max_bytes: float = 1.2e8,
    n_jobs: int = 1,
) -> Any:
    """Step responses of many systems on the grid ``0, dt, ..., t_end``.

    Parameters
    ----------
    A, B, C, D
        Stacked arrays ``(N,n,n)``, ``(N,n,1)``, ``(N,p,n)``, ``(N,p,1)`` (``B``, ``C``,
        ``D`` may be shared 2-D arrays), or a list of ``(A, B, C, D)`` tuples as ``A``.
        All systems must have the same number of states and outputs.
    amplitude : float or array_like (N,), default 1.0
        Step size of the input at ``t = 0`` (on the grid, so ZOH is exact).
    x0 : array_like (N, n) or (n,), optional
        Initial states (default zero).
    reduce : callable, optional
        ``reduce(t, Y_chunk, slice) -> dict of arrays (Nc,)``; results are concatenated
        over chunks and returned instead of the trajectories.
    chunk : int, optional
        Systems per chunk (default: as many as fit in ``max_bytes`` of outputs).
    n_jobs : int, default 1
        Chunks run in this many threads (numpy releases the GIL in the kernels).

    Returns
    -------
    ndarray (N, T, p) or dict
        The outputs, or the concatenated ``reduce`` results.
    """
    A_, B_, C_, D_ = stack_systems(A, B, C, D)
    N, n, _ = A_.shape
    p = C_.shape[1]
    t = time_grid(t_end, dt)
    T = t.size
    amp = np.broadcast_to(np.asarray(amplitude, float), (N,)).astype(float)
    if not np.all(np.isfinite(amp)):
        raise SimulationError("step amplitude must be finite")
    X0 = None
    if x0 is not None:
        X0 = np.broadcast_to(np.asarray(x0, float), (N, n)).astype(float)
    Phi, Gam = batch_discretize(A_, B_, dt)
    if chunk is None:
        chunk = max(1, int(max_bytes // (T * (p + n) * 8 * 3)))
    chunk = int(max(1, min(chunk, N)))
    slices = [slice(i, min(i + chunk, N)) for i in range(0, N, chunk)]

    def work(sl: slice) -> Any:
        Y = _run_chunk(Phi[sl], Gam[sl], C_[sl], D_[sl], amp[sl], None if X0 is None else X0[sl], T)
        return Y if reduce is None else reduce(t, Y, sl)

    if n_jobs != 1 and len(slices) > 1:
        from joblib import Parallel, delayed

        parts = Parallel(n_jobs=n_jobs, prefer="threads")(delayed(work)(sl) for sl in slices)
    else:
        parts = [work(sl) for sl in slices]
    if reduce is None:
        return np.concatenate(parts, axis=0)
    keys = parts[0].keys()
    return {k: np.concatenate([np.asarray(pt[k]) for pt in parts]) for k in keys}
