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

import os
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import ShapeError
from .linear import SimulationError, time_grid

__all__ = ["batch_discretize", "batch_step", "batch_loop", "stack_systems", "expm_stack"]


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


#: Padé 13 coefficients and the scaling threshold of Higham (2005), as scipy.linalg.expm
_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
           1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
           33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0)  # fmt: skip
_THETA13 = 5.371920351148152


def expm_stack(M: np.ndarray) -> np.ndarray:
    """``expm`` of every matrix of a stack ``(N, k, k)``: scaling and squaring with the
    degree-13 Padé approximant (Higham 2005, the algorithm of :func:`scipy.linalg.expm`),
    vectorised over the stack (one batched ``matmul``/``solve`` per step instead of one
    call per matrix).

    Examples
    --------
    >>> import numpy as np, scipy.linalg
    >>> M = np.array([[[0.0, 1.0], [-4.0, -0.4]], [[-30.0, 2.0], [0.0, 7.0]]])
    >>> bool(np.allclose(expm_stack(M), scipy.linalg.expm(M), rtol=1e-12, atol=0))
    True
    """
    M = np.asarray(M, dtype=float)
    N, k, _ = M.shape
    if N == 0:
        return M.copy()
    norm = np.abs(M).sum(axis=1).max(axis=1)  # 1-norm of each matrix
    with np.errstate(divide="ignore"):
        s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / _THETA13))).astype(int)
    A = M * (2.0**-s)[:, None, None]
    b = _PADE13
    eye = np.eye(k)
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4
             + b[3] * A2 + b[1] * eye)  # fmt: skip
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    R = np.linalg.solve(V - U, V + U)
    for j in range(int(s.max())):
        sel = s > j
        if sel.all():
            R = R @ R
        else:
            R[sel] = R[sel] @ R[sel]
    return R


def batch_discretize(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH of every system: ``Phi (N,n,n)``, ``Gamma (N,n,m)`` by one stacked ``expm``."""
    N, n, _ = A.shape
    m = B.shape[2]
    M = np.zeros((N, n + m, n + m))
    M[:, :n, :n] = A * dt
    M[:, :n, n:] = B * dt
    E = expm_stack(M)
    return E[:, :n, :n], E[:, :n, n:]


def _run_chunk(
    Phi: np.ndarray,
    Gam: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    amp: np.ndarray,
    x0: np.ndarray | None,
    T: int,
    block: int = 64,
) -> np.ndarray:
    """Advance a chunk under a constant input; return Y of shape (Nc, T, p).

    Blocked propagation: with ``P_j = Phi^j`` and ``S_j = sum_{i<j} Phi^i g`` for
    ``j < b`` (computed once), a block of ``b`` samples from the state ``x_k`` is
    ``y_{k+j} = C P_j x_k + C S_j + D r`` — one batched ``matmul`` per block instead of
    ``2 n`` vector operations per sample (the same recursion, reordered).
    """
    Nc, n, _ = Phi.shape
    p = C.shape[1]
    b = int(max(1, min(block, T)))
    g = Gam[:, :, 0] * amp[:, None]  # (Nc, n)
    yconst = D[:, :, 0] * amp[:, None]  # (Nc, p)
    P = np.empty((Nc, b + 1, n, n))
    S = np.empty((Nc, b + 1, n))
    P[:, 0] = np.eye(n)
    S[:, 0] = 0.0
    for j in range(b):
        P[:, j + 1] = Phi @ P[:, j]
        S[:, j + 1] = np.einsum("cij,cj->ci", Phi, S[:, j]) + g
    CP = (C[:, None] @ P[:, :b]).reshape(Nc, b * p, n)  # (Nc, b p, n)
    CS = np.einsum("cpi,cji->cjp", C, S[:, :b]) + yconst[:, None, :]  # (Nc, b, p)
    Pb, Sb = P[:, b], S[:, b]
    x = np.zeros((Nc, n)) if x0 is None else np.array(x0, dtype=float)
    Y = np.empty((Nc, T, p))
    for k0 in range(0, T, b):
        m = min(b, T - k0)
        blk = (CP @ x[:, :, None]).reshape(Nc, b, p)
        Y[:, k0 : k0 + m] = blk[:, :m] + CS[:, :m]
        x = np.einsum("cij,cj->ci", Pb, x) + Sb
    return Y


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

    parts = _map(work, slices, n_jobs)
    if reduce is None:
        return np.concatenate(parts, axis=0)
    keys = parts[0].keys()
    return {k: np.concatenate([np.asarray(pt[k]) for pt in parts]) for k in keys}


def _map(work: Callable[[slice], Any], slices: list[slice], n_jobs: int) -> list[Any]:
    """``[work(sl) for sl in slices]``, in ``n_jobs`` threads when asked (order kept)."""
    if n_jobs == 1 or len(slices) < 2:
        return [work(sl) for sl in slices]
    from concurrent.futures import ThreadPoolExecutor

    workers = (os.cpu_count() or 1) if n_jobs < 0 else int(n_jobs)
    with ThreadPoolExecutor(max_workers=max(1, workers)) as ex:
        return list(ex.map(work, slices))


def batch_loop(
    A: Any,
    B: Any,
    C: Any,
    D: Any,
    controller: Any,
    options: Any = None,
    *,
    amplitude: Any = None,
    reduce: Callable[[np.ndarray, np.ndarray, slice], dict[str, np.ndarray]] | None = None,
    max_bytes: float = 4e8,
    n_jobs: int = 1,
) -> Any:
    """Step responses of many plants under one :class:`LinearController` with delay,
    saturation or sampling: the stepped loop of :func:`flexlink.sim.simulate_loop`,
    vectorised over the plants (the batch on the fast axis).

    Parameters
    ----------
    A, B, C, D : array_like
        Plant matrices stacked ``(N, n, n)``, ``(N, n, m)``, ``(N, p, n)``, ``(N, p, m)``.
    controller : LinearController
        One controller for every plant (one reference channel).
    options : StepOptions
        ``t_end``, ``dt``, ``delay``, ``vmax``, ``sample_rate`` as in ``simulate_loop``.
    amplitude : float or array_like (N,), optional
        Step of the reference at ``t = 0`` (default ``options.target``).
    reduce : callable, optional
        As :func:`batch_step`; ``Y`` holds the plant outputs then the applied inputs.
    n_jobs : int, default 1
        Chunks run in this many threads.

    Returns
    -------
    ndarray (N, T, p + m) or dict
        Outputs ``[y; u]`` on the grid (``u`` the applied input), or the reduced results.
        Equal to :func:`flexlink.sim.simulate_loop` one plant at a time.
    """
    from .closed_loop import _sample_ratio
    from .linear import delay_samples
    from .options import StepOptions

    o = options if options is not None else StepOptions()
    A_, B_ = np.asarray(A, float), np.asarray(B, float)
    N, n, m = B_.shape
    C_ = np.broadcast_to(np.asarray(C, float), (N,) + np.shape(C)[-2:])
    D_ = np.broadcast_to(np.asarray(D, float), (N,) + np.shape(D)[-2:])
    p = C_.shape[1]
    c = controller
    if (c.n_x, c.n_y, c.n_u, c.n_ref) != (n, p, m, 1):
        raise ShapeError(
            f"controller interface (n_x={c.n_x}, n_y={c.n_y}, n_u={c.n_u}, n_ref={c.n_ref}) "
            f"does not match the plants (n={n}, p={p}, m={m}, one reference)"
        )
    dt = o.dt
    t = time_grid(o.t_end, dt)
    T = t.size
    d = delay_samples(o.delay, dt)
    if o.sample_rate is not None:
        ratio = _sample_ratio(o.sample_rate, dt)
    elif c.dt is not None:
        ratio = _sample_ratio(1.0 / c.dt, dt)
    else:
        ratio = 1
    cd = c.discretize(ratio * dt) if c.n_c else c
    ulim = o.vmax if cd.u_limit is None else cd.u_limit
    amp = np.broadcast_to(
        np.asarray(o.target if amplitude is None else amplitude, float), (N,)
    ).astype(float)
    Phi, Gam = batch_discretize(A_, B_, dt)
    chunk = int(max(1, min(N, max_bytes // (T * (n + p + 2 * m) * 8))))
    slices = [slice(i, min(i + chunk, N)) for i in range(0, N, chunk)]

    def work(sl: slice) -> Any:
        with np.errstate(over="ignore", invalid="ignore"):  # an unstable loop diverges to inf
            Y = _loop_chunk(
                Phi[sl], Gam[sl], C_[sl], D_[sl], cd, amp[sl], T, ratio, d, o.vmax, ulim
            )
        return Y if reduce is None else reduce(t, Y, sl)

    parts = _map(work, slices, n_jobs)
    if reduce is None:
        return np.concatenate(parts, axis=0)
    return {k: np.concatenate([np.asarray(pt[k]) for pt in parts]) for k in parts[0]}


def _matvec(M: np.ndarray, v: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out[i, c] = sum_j M[i, j, c] v[j, c]`` (batch last), or a shared ``M (i, j)``."""
    if M.ndim == 2:
        np.matmul(M, v, out=out)
        return out
    np.multiply(M[:, 0], v[0], out=out)
    for j in range(1, v.shape[0]):
        out += M[:, j] * v[j]
    return out


def _loop_chunk(
    Phi: np.ndarray,
    Gam: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    c: Any,
    amp: np.ndarray,
    T: int,
    ratio: int,
    d: int,
    vmax: float | None,
    ulim: float | None,
) -> np.ndarray:
    """The stepped loop of one chunk (same order of operations as ``simulate_loop``).

    Only the state and the applied input are advanced per sample; the outputs
    ``y = C x + D u`` are formed once at the end from the stored states (unless the
    controller reads ``y``).
    """
    Nc, n, _ = Phi.shape
    m = Gam.shape[2]
    p = C.shape[1]
    PhiT = np.ascontiguousarray(Phi.transpose(1, 2, 0))
    GamT = np.ascontiguousarray(Gam.transpose(1, 2, 0))
    CT = np.ascontiguousarray(C.transpose(1, 2, 0))
    DT = np.ascontiguousarray(D.transpose(1, 2, 0))
    hasD = bool(np.any(D))
    nc = c.n_c
    use_y = bool(np.any(c.D_y)) or bool(np.any(c.B_y))
    r = amp[None, :]  # (1, Nc): the reference on every sample (a step at t = 0)
    Dr_r = c.D_r @ r  # constant part of the command
    Br_r = c.B_r @ r if nc else None
    x = np.zeros((n, Nc))
    xc = np.repeat(c.x0[:, None], Nc, axis=1) if nc else np.zeros((0, Nc))
    u_hold = np.zeros((m, Nc))
    zero_u = np.zeros((m, Nc))
    hist = np.zeros((d + 1, m, Nc))  # ring buffer of the saturated command
    X = np.empty((T, n, Nc))
    U = np.empty((T, m, Nc))
    tx, tg, cmd = np.empty((n, Nc)), np.empty((n, Nc)), np.empty((m, Nc))
    ty = np.empty((p, Nc))
    for k in range(T):
        X[k] = x
        if k % ratio == 0:
            np.matmul(c.D_x, x, out=cmd)
            cmd += Dr_r
            ym = None
            if use_y:
                ym = _matvec(CT, x, ty).copy()
                if hasD and k:
                    ym += _matvec(DT, U[k - 1], np.empty((p, Nc)))
                cmd += c.D_y @ ym
            if nc:
                cmd += c.C @ xc
            u_hold = cmd.copy() if vmax is None else np.clip(cmd, -vmax, vmax)
            if nc:
                ufb = cmd if ulim is None else np.clip(cmd, -ulim, ulim)
                w = Br_r + c.B_x @ x + c.B_u @ ufb
                if use_y:
                    w += c.B_y @ ym
                xc = c.A @ xc + w
        hist[k % (d + 1)] = u_hold
        u = hist[(k - d) % (d + 1)] if k >= d else zero_u
        U[k] = u
        xn = _matvec(PhiT, x, tx)
        xn += _matvec(GamT, u, tg)
        x, tx = xn, x
    Y = np.empty((Nc, T, p + m))
    Y[:, :, :p] = np.einsum("pic,tic->ctp", CT, X, optimize=True)
    if hasD:
        Y[:, :, :p] += np.einsum("pjc,tjc->ctp", DT, U, optimize=True)
    Y[:, :, p:] = U.transpose(2, 0, 1)
    return Y
