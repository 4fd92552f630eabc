"""Modal step responses: a linear system's response to a constant input, O(n) per sample.

For ``dx/dt = A x + B r`` with ``r`` constant on the grid (a step at ``t = 0``) and a
diagonalisable ``A = V diag(λ) V⁻¹``, the exact solution at the grid times is, in modal
coordinates ``z = V⁻¹ x``,

    z_i(t) = e^{λ_i t} z0_i + b_i (e^{λ_i t} - 1) / λ_i,        b = V⁻¹ B r,

which is also what the exact ZOH recursion ``x[k+1] = Φ x[k] + G r`` produces. An output
``y = C x + D r`` is then ``y(t_k) = y_∞ + Re Σ_i w_i e^{λ_i k dt}`` with one weight
vector per output: a sum of exponentials. :func:`modal_outputs` evaluates it for every
``k`` at once with no recursion: writing ``k = a·n_b + b`` (``n_b ≈ √T``), the powers
split as ``e^{λ a n_b dt} · e^{λ b dt}`` and the whole response is one pair of real
matrix products of sizes ``(√T × n) @ (n × q√T)`` — ``2 T n q`` multiply-adds for ``q``
outputs, nothing spent on the outputs nobody asked for. Complex-conjugate pairs are
summed once (twice the real part). Modes with ``|λ| t_end`` below ``1e-3`` (near
integrators) are evaluated separately with ``(e^{λt} - 1)/λ`` by its series, so nothing
cancels.

The eigen-decomposition is computed once per ``A`` and cached (:func:`modal_form`). It
is refused — and the caller falls back to the direct recursion — when ``V`` is
ill-conditioned (``cond₁(V) > max_cond``, default ``1e6``: a defective or nearly
defective ``A``, where modal coordinates lose more digits than the direct path), or when
an eigenvalue is not finite.

Examples
--------
>>> import numpy as np
>>> A = np.array([[0.0, 1.0], [-4.0, -0.4]]); B = np.array([[0.0], [4.0]])
>>> mf = modal_form(A)
>>> mf.usable, bool(mf.cond < 10)
(True, True)
>>> t = np.arange(6) * 0.5
>>> y = modal_outputs(mf, B, np.array([[1.0, 0.0]]), np.zeros((1, 1)), np.zeros(2), [1.0], t)
>>> from scipy.signal import step
>>> bool(np.allclose(y[:, 0], step((A, B, [[1.0, 0.0]], [[0.0]]), T=t)[1], atol=1e-12))
True
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from .linear import SimulationError, _key
from .results import Deferred

__all__ = [
    "ModalForm",
    "modal_form",
    "modal_outputs",
    "modal_response",
    "input_switches",
    "is_uniform_grid",
    "clear_modal_cache",
    "modal_path",
]

#: at most this many changes of a piecewise-constant input are superposed
MAX_SWITCHES = 32

#: modes with |λ| t_end below this are summed by the series of (e^{λt} - 1)/λ
SLOW = 1e-3


@dataclass(frozen=True)
class ModalForm:
    """The eigen-decomposition ``A = V diag(eigenvalues) V⁻¹`` and whether it may be used.

    Attributes
    ----------
    eigenvalues : ndarray, shape (n,), complex
    V, Vinv : ndarray, shape (n, n), complex
        Eigenvectors (unit columns) and the inverse.
    cond : float
        1-norm condition number ``‖V‖₁ ‖V⁻¹‖₁`` (``inf`` if ``V`` is singular).
    usable : bool
        ``cond <= max_cond`` and every eigenvalue finite.
    reason : str or None
        Why the modal form is refused (``None`` when usable).
    """

    eigenvalues: np.ndarray
    V: np.ndarray
    Vinv: np.ndarray
    cond: float
    usable: bool
    reason: str | None


_CACHE: OrderedDict[tuple, ModalForm] = OrderedDict()
_LOCK = threading.Lock()
_CACHE_SIZE = 32


def clear_modal_cache() -> None:
    """Empty the eigen-decomposition cache."""
    with _LOCK:
        _CACHE.clear()


def modal_form(A: Any, *, max_cond: float = 1e6) -> ModalForm:
    """Eigen-decompose the square real matrix ``A`` (cached on its contents).

    Parameters
    ----------
    A : array_like, shape (n, n)
    max_cond : float, default 1e6
        Largest accepted 1-norm condition number of the eigenvector matrix. Modal
        coordinates lose about ``log10(cond)`` digits; above the limit the form is
        marked unusable (``usable=False`` with a ``reason``).

    Returns
    -------
    ModalForm

    Examples
    --------
    >>> import numpy as np
    >>> modal_form(np.array([[-1.0, 1.0], [0.0, -1.0]])).reason[:37]  # a Jordan block
    'eigenvector matrix is ill-conditioned'
    """
    A = np.asarray(A, dtype=float)
    key = _key(A, np.zeros((A.shape[0], 0)), 0.0, f"modal:{max_cond:g}")
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return hit
    lam, V = np.linalg.eig(A)
    lam = lam.astype(complex)
    V = V.astype(complex)
    reason: str | None = None
    try:
        Vinv = np.linalg.inv(V)
        cond = float(np.linalg.norm(V, 1) * np.linalg.norm(Vinv, 1))
    except np.linalg.LinAlgError:
        Vinv = np.full_like(V, np.nan)
        cond = math.inf
    if not np.all(np.isfinite(lam)):
        reason = "an eigenvalue is not finite"
    elif not (math.isfinite(cond) and cond <= max_cond):
        reason = (
            f"eigenvector matrix is ill-conditioned (cond1(V) = {cond:.3g} > {max_cond:.3g}): "
            "A is defective or nearly so"
        )
    for a in (lam, V, Vinv):
        a.setflags(write=False)
    out = ModalForm(lam, V, Vinv, cond, reason is None, reason)
    with _LOCK:
        _CACHE[key] = out
        if len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return out


def is_uniform_grid(t: np.ndarray) -> bool:
    """Whether ``t`` is ``0, dt, 2 dt, ...`` (to rounding)."""
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return t.size == 1 and t[0] == 0.0
    dt = t[1] - t[0]
    return bool(
        t[0] == 0.0
        and dt > 0
        and np.allclose(t, np.arange(t.size) * dt, rtol=0, atol=1e-9 * dt * t.size)
    )


def _half_spectrum(lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the real eigenvalues and of one of each conjugate pair, with weights 1 / 2.

    LAPACK returns exact conjugate pairs for a real matrix, the one with positive
    imaginary part first.
    """
    im = lam.imag
    keep = np.nonzero(im >= 0)[0]
    w = np.where(im[keep] > 0, 2.0, 1.0)
    return keep, w


def _exp_sums(lam: np.ndarray, W: np.ndarray, dt: float, T: int) -> np.ndarray:
    """``S[k, j] = Re Σ_i W[j, i] exp(lam_i k dt)`` for ``k < T``: two real GEMMs."""
    q, h = W.shape
    if h == 0 or q == 0:
        return np.zeros((T, q))
    nb = max(1, int(math.ceil(math.sqrt(T))))
    na = -(-T // nb)
    Pa = np.exp(np.outer(np.arange(na) * (nb * dt), lam))  # (na, h)
    Pb = np.exp(np.outer(np.arange(nb) * dt, lam))  # (nb, h)
    if q > nb:  # many outputs: the table of powers, then one product per part
        E = (Pa[:, None, :] * Pb[None, :, :]).reshape(na * nb, h)[:T]
        return E.real @ W.real.T - E.imag @ W.imag.T
    M = (W[:, None, :] * Pb[None, :, :]).reshape(q * nb, h)  # rows j*nb + b
    S = Pa.real @ M.real.T - Pa.imag @ M.imag.T  # (na, q*nb), the real part
    return S.reshape(na, q, nb).transpose(0, 2, 1).reshape(na * nb, q)[:T]


def _phi1(x: np.ndarray) -> np.ndarray:
    """``(e^x - 1)/x`` for ``|x| <= 1e-3`` by its series (error below 1e-19)."""
    out = np.ones_like(x)
    term = np.ones_like(x)
    for j in range(2, 8):
        term = term * x / j
        out = out + term
    return out


def modal_outputs(
    mf: ModalForm,
    B: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    x0: np.ndarray,
    r: Any,
    t: np.ndarray,
) -> np.ndarray:
    """The outputs ``y = C x + D r`` of ``dx/dt = A x + B r`` for a constant ``r`` on a uniform grid.

    Parameters
    ----------
    mf : ModalForm
        :func:`modal_form` of ``A`` (must be usable).
    B : ndarray, shape (n, n_r)
    C : ndarray, shape (q, n)
        The rows wanted (``np.eye(n)`` for every state).
    D : ndarray, shape (q, n_r)
    x0 : ndarray, shape (n,)
    r : array_like, shape (n_r,)
        The constant input (the step's value, held from ``t = 0``).
    t : ndarray, shape (T,)
        Uniform grid starting at 0 (see :func:`is_uniform_grid`).

    Returns
    -------
    ndarray, shape (T, q)
        Equal to the exact ZOH recursion to rounding (about ``cond · 1e-16`` relative).
    """
    if not mf.usable:
        raise ValueError(f"the modal form cannot be used: {mf.reason}")
    t = np.asarray(t, dtype=float)
    T = t.size
    dt = float(t[1] - t[0]) if T > 1 else 1.0
    r = np.asarray(r, dtype=float).reshape(-1)
    lam, V, Vinv = mf.eigenvalues, mf.V, mf.Vinv
    keep, w = _half_spectrum(lam)
    lam_h = lam[keep]
    z0 = (Vinv @ np.asarray(x0, dtype=float))[keep]
    b = (Vinv @ (np.asarray(B, dtype=float) @ r))[keep]
    c = (np.asarray(C, dtype=float) @ V[:, keep]) * w  # (q, h), conjugates folded in
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    y = np.broadcast_to(D @ r, (T, C.shape[0])).copy()
    slow = np.abs(lam_h) * max(t[-1], dt) < SLOW
    fast = ~slow
    if np.any(fast):
        lf = lam_h[fast]
        a = z0[fast] + b[fast] / lf
        y += _exp_sums(lf, c[:, fast] * a, dt, T)
        y -= (c[:, fast] @ (b[fast] / lf)).real
    if np.any(slow):
        ls = lam_h[slow]
        if np.all(ls == 0):  # pure integrators: z0 + t b
            Z = z0[slow] + t[:, None] * b[slow]
        else:
            X = np.outer(t, ls)  # (T, s), |X| < 1e-3
            Z = np.exp(X) * z0[slow] + t[:, None] * _phi1(X) * b[slow]
        y += (Z @ c[:, slow].T).real
    y[0] = C @ np.asarray(x0, dtype=float) + D @ r  # t = 0 exactly
    return y


def input_switches(U: np.ndarray, max_switches: int = MAX_SWITCHES) -> np.ndarray | None:
    """Samples ``k >= 1`` where the grid input ``U`` (T, m) changes, or ``None`` if too many."""
    U = np.asarray(U, dtype=float)
    if U.shape[0] < 2:
        return np.zeros(0, dtype=int)
    k = np.nonzero(np.any(U[1:] != U[:-1], axis=1))[0] + 1
    return None if k.size > max_switches else k


def modal_response(
    mf: ModalForm,
    B: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    x0: np.ndarray,
    U: np.ndarray,
    t: np.ndarray,
    switches: np.ndarray | None = None,
) -> np.ndarray:
    """``y = C x + D u`` for a grid input ``U`` held over each step (ZOH) that changes rarely.

    The input is ``U[0]`` from ``t = 0`` plus a step ``U[k] - U[k-1]`` at each switch
    ``k``; by superposition the response is :func:`modal_outputs` for ``U[0]`` and ``x0``
    plus, per switch, the unit step responses of the input channels shifted by ``k``
    samples (computed once per channel). Equal to the ZOH recursion on the grid.

    Parameters
    ----------
    mf, B, C, D, x0, t
        As for :func:`modal_outputs`.
    U : ndarray, shape (T, m)
        The input on the grid.
    switches : ndarray of int, optional
        :func:`input_switches` of ``U`` (computed if not given).

    Examples
    --------
    >>> import numpy as np
    >>> A, B = np.array([[-2.0]]), np.array([[2.0]])
    >>> t = np.arange(5) * 0.5
    >>> U = np.array([[1.0], [1.0], [0.0], [0.0], [0.0]])  # a pulse of two samples
    >>> y = modal_response(modal_form(A), B, np.eye(1), np.zeros((1, 1)), np.zeros(1), U, t)
    >>> bool(np.allclose(y[:, 0], [0, 1 - np.exp(-1), 1 - np.exp(-2), (np.exp(2) - 1) * np.exp(-3),
    ...                            (np.exp(2) - 1) * np.exp(-4)]))
    True
    """
    U = np.asarray(U, dtype=float).reshape(len(t), -1)
    if switches is None:
        switches = input_switches(U, max_switches=len(t))
    B = np.asarray(B, dtype=float)
    D = np.asarray(D, dtype=float)
    y = modal_outputs(mf, B, C, D, x0, U[0], t)
    if switches is None or len(switches) == 0:
        return y
    T, m = U.shape
    n = B.shape[0]
    S = np.stack(
        [
            modal_outputs(mf, B[:, i : i + 1], C, D[:, i : i + 1], np.zeros(n), [1.0], t)
            for i in range(m)
        ],
        axis=2,
    )  # (T, q, m): unit step responses from rest
    for k in switches:
        y[k:] += S[: T - k] @ (U[k] - U[k - 1])
    return y


def modal_path(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    x0: np.ndarray,
    U: np.ndarray,
    t: np.ndarray,
    meta: dict[str, Any],
    propagation: str = "auto",
    interp: str = "zoh",
) -> tuple[np.ndarray, Any] | None:
    """The simulators' modal branch: outputs ``C x + D u`` and a maker of deferred states.

    Returns ``None`` — with ``meta["modal_fallback"]`` saying why — when the modal path
    does not apply: an input that changes more than :data:`MAX_SWITCHES` times on the
    grid (or at all with ``interp="foh"``), fewer than two samples, or an unusable
    :func:`modal_form` (``meta["modal_cond"]`` holds the condition number). With
    ``propagation="modal"`` these raise :class:`SimulationError` instead. On success
    ``meta["propagation"] = "modal"``; ``states(k)`` returns a
    :class:`~flexlink.sim.results.Deferred` of the first ``k`` states.
    """
    reason = None
    mf = None
    sw = None
    if t.size < 2:
        reason = "fewer than two samples"
    else:
        sw = input_switches(U)
        if sw is None:
            reason = f"the input changes more than {MAX_SWITCHES} times on the grid"
        elif sw.size and interp != "zoh":
            reason = "a changing input with interp='foh' (the modal path holds the input)"
        else:
            mf = modal_form(A)
            meta["modal_cond"] = mf.cond
            if not mf.usable:
                reason = mf.reason
    if reason is not None:
        if propagation == "modal":
            raise SimulationError(f"the modal path cannot be used: {reason}")
        meta["modal_fallback"] = reason
        return None
    assert mf is not None
    out = modal_response(mf, B, C, D, x0, U, t, sw)
    meta["propagation"] = "modal"
    meta["modal_switches"] = int(sw.size) if sw is not None else 0

    def states(k: int) -> Deferred:
        eye = np.eye(A.shape[0])[:k]
        zero = np.zeros((k, np.shape(U)[1]))
        return Deferred((t.size, k), lambda: modal_response(mf, B, eye, zero, x0, U, t, sw))

    return out, states
