"""Open-loop simulation: exact discretisation of linear models, ``solve_ivp`` for nonlinear ones.

Linear models are simulated on a uniform grid by the exact zero-order-hold (or
first-order-hold) discretisation, computed with :func:`scipy.linalg.expm` of the
augmented matrix and cached per ``(A, B, dt)``. Between grid points the input is
held constant (``zoh``) or interpolated linearly (``foh``); for a step whose time
lies on the grid the ZOH result is exact.

Examples
--------
>>> import numpy as np
>>> from flexlink.core.linear import LinearModel
>>> m = LinearModel(np.array([[-1.0]]), np.array([[1.0]]), np.eye(1), np.zeros((1, 1)))
>>> r = simulate(m, Step(1.0), t_end=1.0, dt=0.5)
>>> np.allclose(r.y[:, 0], 1.0 - np.exp(-r.t))
True
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.linalg

from ..core.linear import LinearModel, as_dense
from ..errors import FlexlinkError, ShapeError
from .results import SimResult
from .signals import Signal, Step, as_signal

__all__ = [
    "SimulationError",
    "time_grid",
    "discretize",
    "clear_cache",
    "propagate",
    "simulate",
    "simulate_nonlinear",
    "delay_samples",
]


class SimulationError(FlexlinkError, ValueError):
    """A simulation cannot be run as asked (bad grid, delay, sample rate or initial state)."""


# -- grid ------------------------------------------------------------------------------------
def time_grid(t_end: float, dt: float) -> np.ndarray:
    """The uniform grid ``0, dt, ..., t_end`` (``t_end`` rounded to a whole number of steps).

    Examples
    --------
    >>> time_grid(0.003, 1e-3)
    array([0.   , 0.001, 0.002, 0.003])
    """
    try:
        t_end = float(t_end)
        dt = float(dt)
    except (TypeError, ValueError) as exc:
        raise SimulationError(f"t_end and dt must be numbers, got {t_end!r}, {dt!r}") from exc
    if not (math.isfinite(dt) and dt > 0):
        raise SimulationError(f"time step dt must be finite and > 0, got {dt}")
    if not (math.isfinite(t_end) and t_end >= 0):
        raise SimulationError(f"t_end must be finite and >= 0, got {t_end}")
    n = int(round(t_end / dt))
    if n > 50_000_000:
        raise SimulationError(f"t_end/dt = {n} steps is too many")
    return np.arange(n + 1) * dt


def delay_samples(delay: float, dt: float, *, tol: float = 1e-6) -> int:
    """The transport delay as a whole number of grid samples.

    Like Simulink's Transport Delay on a fixed-step grid, the delay must be a
    multiple of ``dt`` (within ``tol`` of a sample).

    Examples
    --------
    >>> delay_samples(0.005, 1e-3)
    5
    """
    d = float(delay)
    if not math.isfinite(d) or d < 0:
        raise SimulationError(f"transport delay must be finite and >= 0 s, got {delay}")
    k = d / dt
    kr = int(round(k))
    if abs(k - kr) > tol:
        raise SimulationError(
            f"transport delay {d} s is not a whole number of time steps dt={dt} s "
            f"({k:.6g} samples); choose dt so that delay/dt is an integer"
        )
    return kr


# -- discretisation with a cache -------------------------------------------------------------
_CACHE: OrderedDict[tuple, tuple[np.ndarray, ...]] = OrderedDict()
_CACHE_LOCK = threading.Lock()
_CACHE_SIZE = 64


def clear_cache() -> None:
    """Empty the discretisation cache."""
    with _CACHE_LOCK:
        _CACHE.clear()


def _key(A: np.ndarray, B: np.ndarray, dt: float, method: str) -> tuple:
    h = hashlib.blake2b(digest_size=16)
    h.update(np.ascontiguousarray(A).tobytes())
    h.update(np.ascontiguousarray(B).tobytes())
    return (A.shape, B.shape, float(dt), method, h.hexdigest())


def discretize(A: Any, B: Any, dt: float, *, method: str = "zoh") -> tuple[np.ndarray, ...]:
    """Exact discretisation of ``dx/dt = A x + B u`` over one step ``dt``.

    Parameters
    ----------
    A, B : array_like or LinearModel
        State and input matrices (a :class:`LinearModel` may be passed as ``A``
        with ``B=None``).
    dt : float
        Step in seconds.
    method : {"zoh", "foh"}
        ``zoh``: ``x[k+1] = Phi x[k] + G0 u[k]`` (input held over the step);
        ``foh``: ``x[k+1] = Phi x[k] + G0 u[k] + G1 u[k+1]`` (input linear over the step).

    Returns
    -------
    tuple of ndarray
        ``(Phi, G0)`` for ``zoh``; ``(Phi, G0, G1)`` for ``foh``. Results are cached
        (keyed on the matrix contents and ``dt``); do not modify them in place.

    Examples
    --------
    >>> Phi, G = discretize([[0.0]], [[1.0]], 0.1)
    >>> float(Phi[0, 0]), round(float(G[0, 0]), 12)
    (1.0, 0.1)
    """
    if isinstance(A, LinearModel):
        A, B = A.A, A.B
    A = as_dense(A)
    B = as_dense(B)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ShapeError(f"A must be square, got shape {A.shape}")
    if B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise ShapeError(f"B must have {A.shape[0]} rows, got shape {B.shape}")
    if method not in ("zoh", "foh"):
        raise SimulationError(f"discretisation method must be 'zoh' or 'foh', got {method!r}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise SimulationError("A and B must be finite to be discretised")
    key = _key(A, B, dt, method)
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return hit
    n, m = B.shape
    if method == "zoh":
        M = np.zeros((n + m, n + m))
        M[:n, :n] = A * dt
        M[:n, n:] = B * dt
        E = _expm_balanced(M)
        out: tuple[np.ndarray, ...] = (E[:n, :n].copy(), E[:n, n:].copy())
    else:
        M = np.zeros((n + 2 * m, n + 2 * m))
        M[:n, :n] = A * dt
        M[:n, n : n + m] = B * dt
        M[n : n + m, n + m :] = np.eye(m)
        E = _expm_balanced(M)
        Phi, E12, E13 = E[:n, :n], E[:n, n : n + m], E[:n, n + m :]
        out = (Phi.copy(), (E12 - E13).copy(), E13.copy())
    for a in out:
        a.setflags(write=False)
    with _CACHE_LOCK:
        _CACHE[key] = out
        if len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return out


def _expm_balanced(M: np.ndarray) -> np.ndarray:
    """``expm(M)`` of the diagonally balanced matrix, scaled back (exact powers of two).

    Badly scaled models (``beam`` N = 50 has ``‖A‖₁ ≈ 1e10``, 3.7e6 once balanced)
    otherwise lose a digit or more in the scaling and squaring: measured on that
    closed loop, the steady state of the ZOH recursion is 7× closer to a 40-digit
    solve with balancing than without.
    """
    if M.shape[0] < 3:
        return scipy.linalg.expm(M)
    Mb, (s, _) = scipy.linalg.matrix_balance(M, permute=False, separate=True)
    return scipy.linalg.expm(Mb) * s[:, None] / s[None, :]


# -- the recurrence x[k+1] = Phi x[k] + w[k] --------------------------------------------------
def propagate(Phi: np.ndarray, W: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Iterate ``x[k+1] = Phi x[k] + W[k]`` from ``x[0] = x0``; return ``X`` of shape (T, n).

    ``W`` has shape (T-1, n) (the input terms of each step, already multiplied by the
    input matrices); the recurrence runs as dense matrix-vector products, for small
    systems ``min(256 // n, 64)`` steps per product (:func:`_propagate_blocked`). The fast path
    for steps and other rarely changing inputs is :mod:`flexlink.sim.modal` (no recursion
    at all), which :func:`simulate` and ``simulate_loop`` use.

    Examples
    --------
    >>> propagate(np.array([[0.5]]), np.ones((3, 1)), np.zeros(1))[:, 0]
    array([0.  , 1.  , 1.5 , 1.75])
    """
    n = Phi.shape[0]
    T = W.shape[0] + 1
    b = min(_BLOCK_WIDTH // max(n, 1), _BLOCK_STEPS, T - 1)
    if b >= 4:
        return _propagate_blocked(np.asarray(Phi, float), np.asarray(W, float), x0, b)
    X = np.empty((T, n))
    X[0] = x0
    x = np.array(x0, dtype=float)
    for k in range(T - 1):
        x = Phi @ x + W[k]
        X[k + 1] = x
    return X


#: block width (steps x states) of the blocked recursion, and its most steps; systems
#: too wide for 4 steps a block step one by one
_BLOCK_WIDTH = 256
_BLOCK_STEPS = 64


def _propagate_blocked(Phi: np.ndarray, W: np.ndarray, x0: np.ndarray, b: int) -> np.ndarray:
    """:func:`propagate` ``b`` steps at a time (small systems, long records).

    Within a block starting at ``x_s``: ``x_{s+j} = Phi^j x_s + sum_{i<j} Phi^(j-1-i) W_{s+i}``
    for ``j = 1..b``. The sums of every block are one product with the block-Toeplitz
    matrix of the powers ``Phi^0..Phi^(b-1)``; only the ``T / b`` block starts are a
    Python loop.
    """
    n = Phi.shape[0]
    T = W.shape[0] + 1
    nb = -(-(T - 1) // b)
    P = np.empty((b + 1, n, n))  # Phi^0 .. Phi^b
    P[0] = np.eye(n)
    for j in range(1, b + 1):
        P[j] = Phi @ P[j - 1]
    L = np.zeros((b, n, b, n))  # L[j, :, i, :] = Phi^(j - i) for i <= j
    jj, ii = np.tril_indices(b)
    L[jj, :, ii, :] = P[jj - ii]
    Wp = np.zeros((nb * b, n))
    Wp[: T - 1] = W
    Z = (Wp.reshape(nb, b * n) @ L.reshape(b * n, b * n).T).reshape(nb, b, n)
    xs = np.empty((nb, n))  # the block starts
    xs[0] = x0
    Pb = P[b]
    for k in range(nb - 1):
        xs[k + 1] = Pb @ xs[k] + Z[k, b - 1]
    X = np.empty((nb * b + 1, n))
    X[0] = x0
    X[1:] = ((xs @ P[1:].reshape(b * n, n).T).reshape(nb, b, n) + Z).reshape(nb * b, n)
    return X[:T]


def _x0(x0: Any, n: int, what: str = "plant") -> np.ndarray:
    if x0 is None:
        return np.zeros(n)
    v = np.asarray(x0, dtype=float).reshape(-1)
    if v.size != n:
        raise SimulationError(f"initial state of the {what} has {v.size} entries; expected {n}")
    if not np.all(np.isfinite(v)):
        raise SimulationError(f"initial state of the {what} must be finite")
    return v


def _eval_input(u: Any, t: np.ndarray, m: int, what: str = "input") -> np.ndarray:
    """Evaluate an input spec on the grid; return shape (T, m)."""
    if u is None:
        return np.zeros((t.size, m))
    if isinstance(u, np.ndarray) and u.ndim >= 1 and u.shape[0] == t.size and not callable(u):
        U = np.asarray(u, dtype=float).reshape(t.size, -1)
    elif isinstance(u, list | tuple) and len(u) == m and m > 1:
        U = np.column_stack([as_signal(s)(t) for s in u])
    else:
        U = np.asarray(as_signal(u)(t), dtype=float).reshape(t.size, -1)
    if U.shape[1] == 1 and m > 1:
        raise SimulationError(f"{what} is scalar but the model has {m} inputs; give {m} signals")
    if U.shape[1] != m:
        raise SimulationError(f"{what} has {U.shape[1]} channels; expected {m}")
    if not np.all(np.isfinite(U)):
        raise SimulationError(f"{what} is not finite on the time grid")
    return U


def _source_inputs(model: LinearModel, t: np.ndarray) -> np.ndarray:
    """Input values on the grid from a bond graph's constant and time-function sources."""
    from ..bondgraph.elements import Input

    U = np.zeros((t.size, model.n_inputs))
    values = (model.meta or {}).get("source_values") or {}
    for j, name in enumerate(model.inputs):
        v = values.get(name)
        if v is None or isinstance(v, Input):
            continue
        if callable(v):
            U[:, j] = np.array([float(v(float(tk))) for tk in t])
        else:
            U[:, j] = float(v)
    return U


def simulate(
    model: LinearModel,
    u: Signal | float | Callable[[Any], Any] | np.ndarray | None = None,
    *,
    t_end: float = 5.0,
    dt: float = 1e-3,
    x0: Any = None,
    delay: float = 0.0,
    vmax: float | None = None,
    method: str = "zoh",
    propagation: str = "auto",
) -> SimResult:
    """Open-loop simulation of a linear model on the grid ``0, dt, ..., t_end``.

    Parameters
    ----------
    model : LinearModel
        The plant (dense or sparse matrices; any state order).
    u : Signal, float, callable or ndarray, optional
        The input: a signal (scalar for one input, a list of signals or a vector
        :class:`~flexlink.sim.signals.Sampled` for several), or an array of shape
        (T,) / (T, m) of values on the grid. Default: zero for external inputs; the
        sources of a bond graph that carry a constant or a function of time (recorded
        by the engine in ``model.meta["source_values"]``) take their values.
    t_end, dt : float
        End time and step (s). Defaults 5 s and 1 ms.
    x0 : array_like, optional
        Initial state (default zero).
    delay : float, default 0.0
        Transport delay (s), a whole number of steps; the delayed input is 0 before.
    vmax : float, optional
        Saturation: the applied input is clipped to ``[-vmax, vmax]`` (after the delay).
    method : {"zoh", "foh", "ivp"}, default "zoh"
        Exact ZOH or FOH discretisation, or ``scipy.integrate.solve_ivp`` (for
        cross-checks; the input is then the ZOH-held grid values).
    propagation : {"auto", "direct", "modal"}, default "auto"
        For ``zoh`` (and ``foh`` with a constant input): ``"direct"`` runs the
        recursion; ``"auto"`` uses the modal path of :mod:`flexlink.sim.modal` when the
        applied input is piecewise constant on the grid with few changes (a step, a
        pulse) and the model is diagonalisable with a well-conditioned eigenvector
        matrix, the states then computed when ``result.x`` is first read;
        ``"modal"`` insists (raises otherwise). ``meta["propagation"]`` says which ran.

    Returns
    -------
    SimResult
        ``u`` is the applied input; ``extra["u_cmd"]`` the input before delay and
        saturation (for one input).
    """
    t = time_grid(t_end, dt)
    n, m = model.n_states, model.n_inputs
    x0v = _x0(x0, n)
    if u is None:
        Ucmd = _source_inputs(model, t)
    else:
        Ucmd = _eval_input(u, t, m)
    d = delay_samples(delay, dt)
    U = np.zeros_like(Ucmd)
    if d < t.size:
        U[d:] = Ucmd[: t.size - d]
    if vmax is not None:
        if not (math.isfinite(float(vmax)) and float(vmax) > 0):
            raise SimulationError(f"saturation limit vmax must be finite and > 0, got {vmax}")
        U = np.clip(U, -float(vmax), float(vmax))
    A, B = as_dense(model.A), as_dense(model.B)
    C, D = as_dense(model.C), as_dense(model.D)
    if propagation not in ("auto", "direct", "modal"):
        raise SimulationError(
            f"propagation must be 'auto', 'direct' or 'modal', got {propagation!r}"
        )
    meta: dict[str, Any] = {"method": method, "dt": dt, "delay_samples": d, "vmax": vmax,
                            "loop": "open"}  # fmt: skip
    fast = None
    if method in ("zoh", "foh") and propagation != "direct":
        from .modal import modal_path

        fast = modal_path(A, B, C, D, x0v, U, t, meta, propagation, method)
    if fast is not None:
        Y, states = fast
        X = states(n)
    elif method == "zoh":
        Phi, G0 = discretize(A, B, dt)
        X = propagate(Phi, U[:-1] @ G0.T, x0v)
    elif method == "foh":
        Phi, G0, G1 = discretize(A, B, dt, method="foh")
        X = propagate(Phi, U[:-1] @ G0.T + U[1:] @ G1.T, x0v)
    elif method == "ivp":
        res = simulate_nonlinear(
            lambda tt, x, uu: A @ x + B @ uu,
            x0v,
            Sampled_grid(t, U),
            t_end=t[-1],
            dt=dt,
            breakpoints=t.tolist(),
            rtol=1e-10,
            atol=1e-12,
        )
        X = res.x
    else:
        raise SimulationError(f"simulation method must be 'zoh', 'foh' or 'ivp', got {method!r}")
    if fast is None:
        Y = X @ C.T + U @ D.T
        meta.setdefault("propagation", "ivp" if method == "ivp" else "direct")
    extra = {"u_cmd": Ucmd[:, 0]} if m == 1 else {}
    return SimResult(
        t=t,
        x=X,
        y=Y,
        u=U,
        states=model.states,
        outputs=model.outputs,
        inputs=model.inputs,
        extra=extra,
        roles=model.roles,
        meta=meta,
    )


def Sampled_grid(t: np.ndarray, U: np.ndarray) -> Signal:  # noqa: N802 - internal factory
    from .signals import Sampled

    return Sampled(t, U if U.shape[1] > 1 else U[:, 0], interp="zoh")


def simulate_nonlinear(
    rhs: Callable[[float, np.ndarray, np.ndarray], Any],
    x0: Any,
    u: Signal | float | Callable[[Any], Any] | None = None,
    *,
    t_end: float = 5.0,
    dt: float = 1e-3,
    output: Callable[[float, np.ndarray, np.ndarray], Any] | None = None,
    states: list[str] | None = None,
    outputs: list[str] | None = None,
    inputs: list[str] | None = None,
    method: str = "RK45",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_step: float = np.inf,
    breakpoints: list[float] | None = None,
) -> SimResult:
    """Simulate ``dx/dt = rhs(t, x, u(t))`` with :func:`scipy.integrate.solve_ivp`.

    The solution is reported on the grid ``0, dt, ..., t_end``. Integration restarts
    at the input's discontinuities (``u.breakpoints`` plus ``breakpoints``) so that
    steps and pulses are resolved exactly.

    Parameters
    ----------
    rhs : callable
        ``rhs(t, x, u) -> dx/dt`` with ``x`` shape (n,) and ``u`` shape (m,).
    x0 : array_like
        Initial state, shape (n,).
    u : Signal, float or callable, optional
        The input (default zero, one channel).
    output : callable, optional
        ``output(t, x, u) -> y``; default ``y = x``.
    method, rtol, atol, max_step
        Passed to ``solve_ivp`` (stiff models: ``method="LSODA"`` or ``"Radau"``).

    Examples
    --------
    >>> r = simulate_nonlinear(lambda t, x, u: -x**3 + u, [1.0], 0.0, t_end=1.0, dt=0.5)
    >>> round(float(r.x[-1, 0]), 6)  # exact: 1/sqrt(1 + 2 t)
    0.57735
    """
    from scipy.integrate import solve_ivp

    t = time_grid(t_end, dt)
    x0v = np.asarray(x0, dtype=float).reshape(-1)
    if not np.all(np.isfinite(x0v)):
        raise SimulationError("initial state must be finite")
    sig = as_signal(0.0 if u is None else u)
    u0 = np.atleast_1d(np.asarray(sig(0.0), dtype=float))
    m = u0.size

    def uf(tt: float) -> np.ndarray:
        return np.atleast_1d(np.asarray(sig(tt), dtype=float)).reshape(m)

    bps = sorted(
        {float(b) for b in list(sig.breakpoints) + list(breakpoints or []) if 0 < b < t[-1]}
    )
    edges = [0.0] + bps + [float(t[-1])]
    X = np.empty((t.size, x0v.size))
    X[0] = x0v
    x = x0v
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b <= a:
            continue
        # grid points in (a, b]; evaluate the piece with the input's value at its start
        sel = np.nonzero((t > a + 1e-12 * max(1.0, b)) & (t <= b + 1e-12 * max(1.0, b)))[0]
        ua = uf(a)

        def fp(tt: float, xx: np.ndarray, ua: np.ndarray = ua, a: float = a) -> Any:
            # inside a piece the input is continuous; at its left edge use the right limit
            return rhs(tt, xx, uf(tt) if tt > a else ua)

        te = np.unique(np.r_[t[sel], b])
        sol = solve_ivp(
            fp,
            (a, b),
            x,
            method=method,
            t_eval=te,
            rtol=rtol,
            atol=atol,
            max_step=max_step,
        )
        if not sol.success:
            raise SimulationError(f"solve_ivp failed at t={sol.t[-1]:.6g} s: {sol.message}")
        if sel.size:
            X[sel] = sol.y.T[np.searchsorted(te, t[sel])]
        x = sol.y[:, -1]
    U = np.atleast_2d(np.asarray(sig(t), dtype=float).reshape(t.size, -1))
    if output is not None:
        Y = np.array([np.atleast_1d(output(tk, X[k], U[k])) for k, tk in enumerate(t)])
    else:
        Y = X.copy()
    return SimResult(
        t=t,
        x=X,
        y=Y,
        u=U,
        states=states or [],
        outputs=outputs or (states if output is None and states else []),
        inputs=inputs or [],
        meta={"method": f"solve_ivp:{method}", "dt": dt, "loop": "open"},
    )


# keep Step importable from here for convenience in doctests
_ = Step
