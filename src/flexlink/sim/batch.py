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

__all__ = [
    "batch_discretize",
    "batch_step",
    "batch_loop",
    "stack_systems",
    "expm_stack",
    "step_tail_bounds",
    "tail_operators",
    "tail_bound",
    "SteppedLoop",
    "lifted_loop",
    "loop_setup",
]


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


def _block_operators(Phi: np.ndarray, g: np.ndarray, b: int) -> tuple[np.ndarray, np.ndarray]:
    """``P_j = Phi^j`` and ``S_j = sum_{i<j} Phi^i g`` for ``j = 0..b`` (stacked, ``(Nc, b +
    1, n, n)`` and ``(Nc, b + 1, n)``; views of arrays holding ``[P_0 P_1 ...]`` side by
    side, the layout :func:`output_operators` reads)."""
    Nc, n, _ = Phi.shape
    PH = np.empty((Nc, n, b + 1, n))  # PH[:, :, j] = P_j
    SH = np.empty((Nc, n, b + 1))  # SH[:, :, j] = S_j
    PH[:, :, 0] = np.eye(n)
    SH[:, :, 0] = 0.0
    PH[:, :, 1] = Phi
    SH[:, :, 1] = g
    # doubling: P_{k+j} = P_k P_j, S_{k+j} = S_k + P_k S_j (j <= k), one matmul per system
    k = 1
    while k < b:
        j = min(k, b - k)
        Pk = PH[:, :, k]
        PH[:, :, k + 1 : k + j + 1] = (Pk @ PH[:, :, 1 : j + 1].reshape(Nc, n, j * n)).reshape(
            Nc, n, j, n
        )
        SH[:, :, k + 1 : k + j + 1] = Pk @ SH[:, :, 1 : j + 1] + SH[:, :, k : k + 1]
        k += j
    return PH.transpose(0, 2, 1, 3), SH.transpose(0, 2, 1)


#: blocks of outputs formed per matmul (bounds the temporaries)
_OUT_BLOCKS = 16
#: output values per piece of a scan for extremes (fits the cache)
_SCAN_VALUES = 1 << 17


def _steps_per_block(block: int, T: int, lift: int) -> int:
    """Steps of a (lifted) system per block of the propagation over ``T`` grid samples."""
    return int(max(1, min(block, -(-T // lift))))


def _run_chunk(
    Phi: np.ndarray,
    Gam: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    amp: np.ndarray,
    x0: np.ndarray | None,
    T: int,
    block: int = 64,
    T_out: int | None = None,
    ops: tuple[np.ndarray, ...] | None = None,
    tail_extremes: bool = False,
    states: np.ndarray | None = None,
    lift: int = 1,
    window: bool = True,
    head: np.ndarray | None = None,
    work: list[np.ndarray] | None = None,
) -> Any:
    """Advance a chunk under a constant input; return Y of shape (Nc, T, p).

    Blocked propagation: with ``P_j = Phi^j`` and ``S_j = sum_{i<j} Phi^i g`` for
    ``j < b`` (computed once), a block of ``b`` samples from the state ``x_k`` is
    ``y_{k+j} = C P_j x_k + C S_j + D r``: the states at the block starts by the
    recursion, then the outputs of a few blocks per batched ``matmul`` instead of ``2 n``
    vector operations per sample (the same recursion, reordered).

    With ``T_out < T``, only the first ``T_out`` outputs are formed (the state still
    runs to the end) and ``(Y, y_last)`` is returned, ``y_last`` the output at ``T - 1``.
    ``ops`` are the block operators ``(P, S)`` if already formed (:func:`step_tail_bounds`),
    or ``(P, S, CPT, CS)`` with those of the outputs (:func:`output_operators`).
    ``tail_extremes`` adds ``(max, min)`` of the first output over samples ``T_out..T-1``
    (only that output is formed there): ``(Y, y_last, (max, min))``. ``states`` are the
    states at every block start if already known (``(Nc, n_blocks, n)``, from
    :func:`step_tail_bounds`): the recursion is then not run again.

    ``lift > 1``: a system lifted to a period of ``lift`` grid samples (a sampled
    controller, :func:`lifted_loop`): each step of ``Phi`` outputs ``lift`` grid samples
    (``C``, ``D`` hold ``lift`` blocks of ``p`` rows, sub-sample major); ``T``, ``T_out``
    and the returned arrays are on the grid. ``window=False`` skips the outputs of the
    first ``T_out`` samples (``Y`` is then empty; with ``tail_extremes``, only the rest).
    ``head`` ``(Nc, K, p)``: outputs placed before the window in ``Y`` (``K + T_out``
    samples; e.g. a stepped start the system continues from). ``work``: ``[buffer]``, a
    flat buffer reused for ``Y`` from call to call (replaced by a larger one when too
    small; ``Y`` is then a view of it, valid until the next call).
    """
    Nc, n, _ = Phi.shape
    lp = C.shape[1]
    p = lp // lift
    b = _steps_per_block(block, T, lift)
    B = b * lift  # grid samples per block
    if ops is None:
        ops = _block_operators(Phi, Gam[:, :, 0] * amp[:, None], b)
    P, S = ops[0], ops[1]
    CPT, CS = ops[2:] if len(ops) == 4 else output_operators(P, S, C, D, amp, b)
    nblk = -(-T // B)
    if states is None:
        states = _block_states(P[:, b], S[:, b], x0, Nc, n, nblk)
    To = T if T_out is None else int(min(T_out, T))
    nbw = -(-To // B) if window else 0
    # the window's outputs written in place, whole blocks (Y is a view of its first To)
    K = 0 if head is None else head.shape[1]
    shape = (Nc, K + nbw * B, p)
    if work is None:
        Yb = np.empty(shape)
    else:
        size = shape[0] * shape[1] * shape[2]
        if work[0].size < size:
            work[0] = np.empty(size + size // 4)
        Yb = work[0][:size].reshape(shape)
    if K:
        Yb[:, :K] = head
    Yv = Yb[:, K:].reshape(Nc, nbw, B * p)
    for i0 in range(0, nbw, _OUT_BLOCKS):
        i1 = min(nbw, i0 + _OUT_BLOCKS)
        np.matmul(states[:, i0:i1], CPT, out=Yv[:, i0:i1])
        Yv[:, i0:i1] += CS[:, None, :]
    Y = Yb[:, : K + (To if window else 0)]
    m = T - (nblk - 1) * B  # samples of the last block
    cols = slice((m - 1) * p, m * p)
    y_last = (states[:, nblk - 1 : nblk] @ CPT[:, :, cols])[:, 0] + CS[:, cols]
    if T_out is None:
        return Y
    if not tail_extremes:
        return Y, y_last
    # the first output over samples To..T-1 only
    hi, lo = np.full(Nc, -np.inf), np.full(Nc, np.inf)
    CPT0, CS0 = np.ascontiguousarray(CPT[:, :, ::p]), CS[:, None, ::p]
    # a few blocks at a time into one cache-sized buffer (no new memory per block)
    nb = max(1, min(nblk, _SCAN_VALUES // (Nc * B)))
    buf = np.empty((Nc, nb, B))
    for i0 in range(To // B, nblk if To < T else 0, nb):
        i1 = min(nblk, i0 + nb)
        y0 = buf[:, : i1 - i0]
        np.matmul(states[:, i0:i1], CPT0, out=y0)
        y0 += CS0
        y0 = y0.reshape(Nc, -1)[:, max(0, To - i0 * B) : T - i0 * B]
        np.maximum(hi, y0.max(axis=1), out=hi)
        np.minimum(lo, y0.min(axis=1), out=lo)
    return Y, y_last, (hi, lo)


def output_operators(
    P: np.ndarray, S: np.ndarray, C: np.ndarray, D: np.ndarray, amp: np.ndarray, b: int
) -> tuple[np.ndarray, np.ndarray]:
    """The outputs of a block of ``b`` steps from its start state ``x``:
    ``y = x CPT + CS``, ``CPT (Nc, n, b q)`` and ``CS (Nc, b q)`` with column ``j q + i``
    the output ``i`` of step ``j`` (``C P_j``, ``C S_j + D amp``; ``q`` rows of ``C``), from
    the block operators ``P``, ``S`` of :func:`_block_operators`."""
    Nc, lp, n = C.shape
    CPT = np.matmul(C, P[:, :b].transpose(0, 2, 1, 3).reshape(Nc, n, b * n))
    CPT = CPT.reshape(Nc, lp, b, n).transpose(0, 3, 2, 1).reshape(Nc, n, b * lp)
    CS = (S[:, :b] @ C.transpose(0, 2, 1)).reshape(Nc, b * lp)
    CS += np.tile(D[:, :, 0] * amp[:, None], b)
    return CPT, CS


def _block_states(
    Pb: np.ndarray, Sb: np.ndarray, x0: np.ndarray | None, Nc: int, n: int, nblk: int
) -> np.ndarray:
    """The states at the start of each of ``nblk`` blocks, ``(Nc, nblk, n)``: ``x`` then
    ``Pb x + Sb`` block after block."""
    # the systems on the last axis (:func:`_matvec`)
    PbT = np.ascontiguousarray(Pb.transpose(1, 2, 0))
    SbT = np.ascontiguousarray(Sb.T)
    xs = np.empty((nblk, n, Nc))
    xs[0] = 0.0 if x0 is None else np.asarray(x0, dtype=float).T
    for i in range(nblk - 1):
        _matvec(PbT, xs[i], xs[i + 1])
        xs[i + 1] += SbT
    return np.ascontiguousarray(xs.transpose(2, 0, 1))


def step_tail_bounds(
    Phi: np.ndarray, Gam: np.ndarray, C: np.ndarray, D: np.ndarray, amp: np.ndarray,
    T: int, block: int = 64, x0: np.ndarray | None = None, lift: int = 1,
    ops: dict[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Rigorous bounds on the tail of each step response (stable ``Phi`` only).

    With ``P`` solving the discrete Lyapunov equation ``P - Phi^T P Phi = I``, the
    norm ``|z|_P = sqrt(z^T P z)`` of the state's distance ``z_k = x_k - x_inf`` to its
    final value never grows, so for every ``j >= k``
    ``|y_{p,j} - y_inf,p| <= w_p |z_k|_P`` with ``w_p = sqrt(c_p^T P^-1 c_p)``. Where
    ``Phi = V diag(mu) V^-1`` with a well-conditioned ``V`` (cond < 1e8), the modal bound
    ``sum_i |c_p^T v_i| |(V^-1 z_k)_i|`` (each mode's magnitude only decays) is used
    when smaller.

    ``x0`` starts the response from a state other than zero; ``lift`` is as in
    :func:`_run_chunk` (a system lifted to ``lift`` grid samples per step): the bounds are
    then on the grid (the largest over the sub-samples, plus the rounding difference of
    their final values). ``ops``: :func:`tail_operators` of these systems if already formed.

    Returns
    -------
    dict
        ``starts`` (block start indices on the grid), ``bound`` ``(N, n_blocks, p)`` (the
        bound on ``|y_j - y_inf|`` for all ``j >= starts[i]``), ``y_inf`` ``(N, p)``;
        ``bound`` is ``inf`` where ``P`` could not be formed (an unstable or
        ill-conditioned system); ``P``, ``S`` the block operators of the propagation
        (``Phi^j`` and the accumulated input for ``j = 0..block``); ``CPT``, ``CS`` those
        of the outputs (:func:`output_operators`); ``states`` the states at the block
        starts ``(N, n_blocks, n)``.
    """
    N, n, _ = Phi.shape
    b = _steps_per_block(block, T, lift)
    if ops is None:
        ops = tail_operators(Phi, Gam, C, D, amp)
    P1, S1 = _block_operators(Phi, Gam[:, :, 0] * amp[:, None], b)
    Pb, Sb = P1[:, b], S1[:, b]
    starts = np.arange(0, T, b * lift)
    xs = _block_states(Pb, Sb, x0, N, n, starts.size)
    bound, y_inf = tail_bound(ops, xs, lift)
    CPT, CS = output_operators(P1, S1, C, D, amp, b)
    return {"starts": starts, "bound": bound, "y_inf": y_inf, "P": P1, "S": S1, "states": xs,
            "CPT": CPT, "CS": CS}  # fmt: skip


def tail_operators(
    Phi: np.ndarray, Gam: np.ndarray, C: np.ndarray, D: np.ndarray, amp: np.ndarray,
    eig: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:  # fmt: skip
    """What :func:`tail_bound` needs of each system (:func:`step_tail_bounds`): the final
    state and output, the Lyapunov matrix and output weights, the modal decomposition
    (``eig``: ``numpy.linalg.eig(Phi)`` if already computed)."""
    N, n, _ = Phi.shape
    g = Gam[:, :, 0] * amp[:, None]
    eye = np.eye(n)
    x_inf = np.linalg.solve(eye - Phi, g[:, :, None])[:, :, 0]
    y_inf = np.einsum("cpi,ci->cp", C, x_inf) + D[:, :, 0] * amp[:, None]
    PhiT = Phi.transpose(0, 2, 1)
    K = np.einsum("cij,ckl->cikjl", PhiT, PhiT).reshape(N, n * n, n * n)
    vecP = np.linalg.solve(
        np.eye(n * n) - K, np.broadcast_to(eye.reshape(-1), (N, n * n))[..., None]
    )
    Pm = vecP.reshape(N, n, n)
    Pm = 0.5 * (Pm + Pm.transpose(0, 2, 1))
    ok = np.all(np.isfinite(Pm.reshape(N, -1)), axis=1)
    Pinv_C = np.linalg.solve(Pm, C.transpose(0, 2, 1))  # (N, n, p)
    w = np.sqrt(np.maximum(np.einsum("cpi,cip->cp", C, Pinv_C), 0.0))
    # positive definite (the Lyapunov solution of a stable Phi) or no bound
    ok &= np.all(np.linalg.eigvalsh(Pm) > 0, axis=1)
    # the modal bound: with Phi = V diag(mu) V^-1 (|mu| < 1),
    # |c^T Phi^j z| <= sum_i |c^T v_i| |(V^-1 z)_i| for every j >= 0 (tighter when V is
    # well conditioned; both bounds hold, the smaller is used)
    mu, V = np.linalg.eig(Phi) if eig is None else eig
    with np.errstate(all="ignore"):
        condV = np.linalg.cond(V)
    modal = np.isfinite(condV) & (condV < 1e8) & np.all(np.abs(mu) < 1, axis=1)
    Vm = np.where(modal[:, None, None], V, np.eye(n))
    return {
        "x_inf": x_inf, "y_inf": y_inf, "P": Pm, "w": w, "ok": ok, "modal": modal,
        "Winv": np.linalg.inv(Vm), "acv": np.abs(C @ Vm), "cnorm": np.linalg.norm(C, axis=2),
    }  # fmt: skip


def tail_bound(
    ops: dict[str, np.ndarray], xs: np.ndarray, lift: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """``(bound, y_inf)``: ``bound[:, i]`` bounds ``|y_j - y_inf|`` for every step ``j``
    from the state ``xs[:, i]`` on (``xs`` ``(N, k, n)``; ``inf`` where no bound is
    known); with ``lift``, folded onto the grid outputs as in :func:`step_tail_bounds`."""
    y_inf = ops["y_inf"]
    Z = xs - ops["x_inf"][:, None, :]  # (N, k, n)
    nz = np.sqrt(np.maximum(((Z @ ops["P"]) * Z).sum(axis=2), 0.0))
    awz = np.abs(Z @ ops["Winv"].transpose(0, 2, 1))  # |V^-1 z| at every state
    mb = awz @ ops["acv"].transpose(0, 2, 1)  # (N, k, p)
    mb += 1e-10 * ops["cnorm"][:, None, :] * np.linalg.norm(Z, axis=2)[:, :, None]  # eig error
    # a margin for rounding in P and in the recursion
    bound = (nz[:, :, None] * ops["w"][:, None, :]) * (1 + 1e-6) + 1e-12 * np.abs(y_inf)[:, None, :]
    bound[~ops["ok"]] = np.inf
    mb = mb * (1 + 1e-6) + 1e-12 * np.abs(y_inf)[:, None, :]
    bound = np.where(ops["modal"][:, None, None], np.minimum(bound, mb), bound)
    if lift == 1:
        return bound, y_inf
    N, k, pl = bound.shape
    p = pl // lift
    y_sub = y_inf.reshape(N, lift, p)
    spread = np.abs(y_sub - y_sub[:, :1]).max(
        axis=1
    )  # sub-samples' final values differ by rounding
    return bound.reshape(N, k, lift, p).max(axis=2) + spread[:, None, :], y_sub[:, 0]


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
    cd, ratio, d, ulim = loop_setup(c, o)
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


def _matvec(
    M: np.ndarray, v: np.ndarray, out: np.ndarray | None = None, tmp: np.ndarray | None = None
) -> np.ndarray:
    """``out[i, c] = sum_j M[i, j, c] v[j, c]`` (batch last), or a shared ``M (i, j)``.

    Multiplies and adds, not einsum or matmul: their vector loops fuse them (FMA) and
    their tails do not, so a system's result would depend on its place in the batch (the
    numbers must not depend on the chunks). ``tmp``: scratch of ``out``'s shape."""
    if out is None:
        out = np.empty((M.shape[0], v.shape[1]))
    if v.shape[0] == 0:
        out[...] = 0.0
        return out
    Mj = M[:, :, None] if M.ndim == 2 else M  # a shared matrix: broadcast over the batch
    np.multiply(Mj[:, 0], v[0], out=out)
    if v.shape[0] > 1:
        tmp = np.empty_like(out) if tmp is None else tmp
        for j in range(1, v.shape[0]):
            np.multiply(Mj[:, j], v[j], out=tmp)
            out += tmp
    return out


class SteppedLoop:
    """The stepped loop of :func:`flexlink.sim.simulate_loop` for many plants under one
    discrete (or static) :class:`LinearController`, the plants on the last (fast) axis.

    Same order of operations as ``simulate_loop``: at every controller instant
    (``k % ratio == 0``) the command is formed from the state (and the measured output
    with the previous applied input), held, clipped to ``±vmax``, and fed back to the
    controller state clipped to ``±ulim``; it reaches the plant ``d`` samples later
    (zero before). The loop's state between two samples is
    ``z = [x; xc; u_hold(k-1), ..., u_hold(k-L)]`` (:meth:`state`), ``L = d`` (``d + 1``
    when the controller reads an output with feedthrough): :meth:`set_state` restarts
    from one, so a run can be split, compacted (:meth:`keep`) or probed
    (:func:`lifted_loop`).
    """

    def __init__(
        self, Phi: np.ndarray, Gam: np.ndarray, C: np.ndarray, D: np.ndarray, c: Any,
        amp: np.ndarray, ratio: int, d: int, vmax: float | None, ulim: float | None,
    ) -> None:  # fmt: skip
        Nc, n, _ = Phi.shape
        self.n, self.m, self.p = n, Gam.shape[2], C.shape[1]
        # x_{k+1} = [Phi Gam] [x_k; u_k], the plants last
        self.PGT = np.ascontiguousarray(np.concatenate([Phi, Gam], axis=2).transpose(1, 2, 0))
        self.CT = np.ascontiguousarray(C.transpose(1, 2, 0))
        self.DT = np.ascontiguousarray(D.transpose(1, 2, 0))
        self.hasD = bool(np.any(D))
        self.c, self.ratio, self.d, self.vmax, self.ulim = c, int(ratio), int(d), vmax, ulim
        self.nc = c.n_c
        self.use_y = bool(np.any(c.D_y)) or bool(np.any(c.B_y))
        self.lag = self.d + (1 if self.use_y and self.hasD else 0)
        self.amp = np.asarray(amp, dtype=float)
        self.x = np.zeros((n, Nc))
        self.xc = np.repeat(c.x0[:, None], Nc, axis=1) if self.nc else np.zeros((0, Nc))
        self.hist = np.zeros((self.d + 1, self.m, Nc))  # ring buffer of the held command
        self.u_hold = np.zeros((self.m, Nc))
        self.k = 0

    @property
    def nz(self) -> int:
        """Size of the loop state :meth:`state`."""
        return self.n + self.nc + self.lag * self.m

    def state(self) -> np.ndarray:
        """The loop state ``z`` (plants first, ``(Nc, nz)``) before sample ``k``."""
        h = [self.hist[(self.k - j) % (self.d + 1)] for j in range(1, self.lag + 1)]
        return np.concatenate([self.x, self.xc, *h], axis=0).T.copy()

    def set_state(self, z: np.ndarray, k: int = 0) -> None:
        """Restart from the loop state ``z`` (``(Nc, nz)``) before sample ``k``
        (a controller instant)."""
        zt = np.asarray(z, dtype=float).T
        n, nc, m = self.n, self.nc, self.m
        self.k = int(k)
        self.x = np.ascontiguousarray(zt[:n])
        self.xc = np.ascontiguousarray(zt[n : n + nc])
        self.hist = np.zeros((self.d + 1, m, zt.shape[1]))
        for j in range(1, self.lag + 1):
            self.hist[(self.k - j) % (self.d + 1)] = zt[n + nc + (j - 1) * m : n + nc + j * m]
        self.u_hold = self.hist[(self.k - 1) % (self.d + 1)].copy()

    def keep(self, cols: np.ndarray) -> None:
        """Keep only the plants ``cols`` (drop the others from the run)."""
        for nm in ("PGT", "CT", "DT", "x", "xc", "hist", "u_hold"):
            setattr(self, nm, np.ascontiguousarray(getattr(self, nm)[..., cols]))
        self.amp = self.amp[cols]

    def run(self, k1: int, X: np.ndarray | None = None, U: np.ndarray | None = None) -> None:
        """Advance to sample ``k1``, storing the states ``X[k - k0]`` (``(., n, Nc)``) and
        the applied inputs ``U[k - k0]`` when given."""
        c, ratio, d, vmax, ulim = self.c, self.ratio, self.d, self.vmax, self.ulim
        nc, Nc = self.nc, self.x.shape[1]
        n, m, p = self.n, self.m, self.p
        r = self.amp[None, :]  # (1, Nc): the reference on every sample (a step at t = 0)
        Dr_r = _matvec(c.D_r, r)  # constant part of the command
        Br_r = _matvec(c.B_r, r) if nc else None
        xc, hist, u_hold = self.xc, self.hist, self.u_hold
        # z = [x; u], advanced by [Phi Gam] z (two buffers)
        z, zn = np.empty((n + m, Nc)), np.empty((n + m, Nc))
        z[:n] = self.x
        cmd, ty = np.empty((m, Nc)), np.empty((p, Nc))
        # the two products of every sample as a multiply and a sum over the middle axis
        # (row after row: a system's result does not depend on its place in the batch)
        Dx = np.ascontiguousarray(c.D_x)[:, :, None]
        tcmd, tz = np.empty((m, n, Nc)), np.empty((n, n + m, Nc))
        k0 = self.k
        for k in range(k0, k1):
            x = z[:n]
            if X is not None:
                X[k - k0] = x
            if k % ratio == 0:
                np.multiply(Dx, x, out=tcmd)
                np.sum(tcmd, axis=1, out=cmd)
                cmd += Dr_r
                ym = None
                if self.use_y:
                    ym = _matvec(self.CT, x, ty).copy()
                    if self.hasD:  # the input applied at k - 1
                        ym += _matvec(self.DT, hist[k % (d + 1)], np.empty((p, Nc)))
                    cmd += _matvec(c.D_y, ym)
                if nc:
                    cmd += _matvec(c.C, xc)
                # the held command, in its slot of the ring buffer (free: read d + 1 ago)
                u_hold = hist[k % (d + 1)]
                if vmax is None:
                    u_hold[...] = cmd
                else:
                    np.clip(cmd, -vmax, vmax, out=u_hold)
                if nc:
                    ufb = cmd if ulim is None else np.clip(cmd, -ulim, ulim)
                    w = Br_r + _matvec(c.B_x, x) + _matvec(c.B_u, ufb)
                    if self.use_y:
                        w += _matvec(c.B_y, ym)
                    xc = _matvec(c.A, xc) + w
            else:
                hist[k % (d + 1)] = u_hold
            z[n:] = hist[(k - d) % (d + 1)]  # zero before the first command arrives
            if U is not None:
                U[k - k0] = z[n:]
            np.multiply(self.PGT, z, out=tz)
            np.sum(tz, axis=1, out=zn[:n])
            z, zn = zn, z
        x = z[:n].copy()
        u_hold = u_hold.copy()
        self.x, self.xc, self.hist, self.u_hold, self.k = x, xc, hist, u_hold, k1

    def outputs(self, X: np.ndarray, U: np.ndarray, rows: list[int | None]) -> np.ndarray:
        """``[y_rows; u]`` from stored ``X (T, n, Nc)``, ``U (T, m, Nc)``: ``(len(rows) + m,
        T, Nc)`` (a ``None`` row is zero); coefficients zero for every plant are skipped."""
        T, Nc = X.shape[0], X.shape[2]
        Yt = np.zeros((len(rows) + self.m, T, Nc))
        for iq, q in enumerate(rows):
            if q is None:
                continue
            for i in range(self.n):
                if np.any(self.CT[q, i]):
                    Yt[iq] += X[:, i, :] * self.CT[q, i]
            if self.hasD:
                for j in range(self.m):
                    if np.any(self.DT[q, j]):
                        Yt[iq] += U[:, j, :] * self.DT[q, j]
        Yt[len(rows) :] = U.transpose(1, 0, 2)
        return Yt


def loop_setup(c: Any, o: Any) -> tuple[Any, int, int, float | None]:
    """The loop ``simulate_loop`` runs for a :class:`LinearController` ``c`` under
    :class:`StepOptions` ``o``: ``(discrete controller, ratio, delay samples, ulim)``
    (``ratio`` grid samples per controller period; ``ulim`` the clip of the command fed
    back to the controller state)."""
    from .closed_loop import _sample_ratio
    from .linear import delay_samples

    d = delay_samples(o.delay, o.dt)
    if o.sample_rate is not None:
        ratio = _sample_ratio(o.sample_rate, o.dt)
    elif c.dt is not None:
        ratio = _sample_ratio(1.0 / c.dt, o.dt)
    else:
        ratio = 1
    cd = c.discretize(ratio * o.dt) if c.n_c else c
    ulim = o.vmax if cd.u_limit is None else cd.u_limit
    return cd, ratio, d, ulim


def lifted_loop(
    Phi: np.ndarray, Gam: np.ndarray, C: np.ndarray, D: np.ndarray, c: Any, ratio: int,
    d: int, rows: list[int | None],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, SteppedLoop]:  # fmt: skip
    """The linear stepped loop (no saturation) lifted to the controller period: one
    period maps the loop state ``z`` (:class:`SteppedLoop`) to ``M z + g r`` and its
    ``ratio`` grid samples output ``[y_rows; u]_i = H_i z + h_i r`` — the exact
    discretisation at the controller rate of the ZOH plant (``Phi``, ``Gam`` on the
    grid), found by running the loop itself over one period from each unit state.

    Returns ``(M (N, nz, nz), g (N, nz, 1), H (N, ratio q, nz), h (N, ratio q, 1),
    loop)``, ``q = len(rows) + m`` outputs per grid sample, sub-sample major.
    """
    N = Phi.shape[0]
    probe = SteppedLoop(Phi[:1], Gam[:1], C[:1], D[:1], c, np.ones(1), ratio, d, None, None)
    nz = probe.nz
    k = nz + 1  # one run per unit state, one for the reference

    def rep(a: np.ndarray) -> np.ndarray:
        return np.repeat(a, k, axis=0)

    amp = np.tile(np.r_[np.zeros(nz), 1.0], N)
    loop = SteppedLoop(rep(Phi), rep(Gam), rep(C), rep(D), c, amp, ratio, d, None, None)
    loop.set_state(np.tile(np.vstack([np.eye(nz), np.zeros((1, nz))]), (N, 1)), 0)
    X = np.empty((ratio, loop.n, N * k))
    U = np.empty((ratio, loop.m, N * k))
    loop.run(ratio, X, U)
    z1 = loop.state().reshape(N, k, nz)
    M = z1[:, :nz].transpose(0, 2, 1).copy()
    g = z1[:, nz, :, None].copy()
    Y = loop.outputs(X, U, rows)  # (q, ratio, N k)
    q = Y.shape[0]
    Y = Y.reshape(q, ratio, N, k).transpose(2, 1, 0, 3).reshape(N, ratio * q, k)
    return M, g, Y[:, :, :nz].copy(), Y[:, :, nz:].copy(), probe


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
    """The stepped loop of one chunk over ``T`` samples (:class:`SteppedLoop`).

    Only the state and the applied input are advanced per sample; the outputs
    ``y = C x + D u`` are formed once at the end from the stored states.
    """
    loop = SteppedLoop(Phi, Gam, C, D, c, amp, ratio, d, vmax, ulim)
    Nc = Phi.shape[0]
    X = np.empty((T, loop.n, Nc))
    U = np.empty((T, loop.m, Nc))
    loop.run(T, X, U)
    Yt = loop.outputs(X, U, list(range(loop.p)))
    return Yt.transpose(2, 1, 0)  # (Nc, T, p + m), a view
