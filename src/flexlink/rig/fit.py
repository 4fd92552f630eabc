"""Grey-box fit of a multi-joint model to a closed-loop lab log (``flexlink fit``).

The log's recorded per-joint controller (the 2DSFL profile's ``K_k`` on ``[theta_k,
alpha_k, theta_k', alpha_k']``, ``u_k = K_k (r_k e_1 - y_k)``) is closed around the
model linearised at the log's first pose, as ``compare --closed-loop --replay linear``
does, and chosen parameters are adjusted by least squares until the replayed
``theta_k`` and ``alpha_k`` meet the logged ones:

.. code-block:: text

    min_p  sum_signals sum_samples ((y_model(p) - y_log) / std(y_log))^2,
    p = log(value / start),  start/10 <= value <= 10 start (default bounds)

Free parameters are the model's own (``EI_1``, ``zeta_2``, ``kt_1``, ...) and, per link,
``sg_k``: a scale of the strain-gauge angle (the logged ``alpha_k`` is ``sg_k`` times the
model's, in the feedback and in the comparison). A low-pass on the logged deflections
(``alpha_filter``) is applied to the model's before the comparison, or, with
``alpha_filter_in_loop``, made part of the loop (the controller read the filtered
deflections and their rate). The problem is not convex: it is solved
from the start values and from ``starts - 1`` more points drawn (seeded) log-uniformly
within a factor 2 of them (inside the bounds, redrawn while their closed loop is
unstable), and the best is kept. Each start is one ``scipy.optimize.least_squares``
(trust region reflective, finite-difference Jacobian).

A fit is *rejected* (``ok`` false, with named ``reasons``) when it does not describe the
data or the data do not fix it:

- ``fit_below_min``: a fitted signal's NRMSE fit is below ``min_fit`` (default 50 %);
- ``at_bound``: a parameter ended at one of its bounds (the data push it beyond them);
- ``unidentifiable``: the Jacobian is singular (parameters that change together without
  changing the fit), a parameter's relative standard error exceeds 0.5, or two
  parameters' estimates are correlated beyond 0.99 (from the Jacobian at the optimum;
  the residuals' scale as noise level, so this is a lower bound of the uncertainty).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.linear import as_dense
from ..errors import DataError, DesignError, ParameterError
from .compare import _out_rows, _zoh, initial_state, nrmse_fit

__all__ = ["ReplayFit", "fit_replay", "parse_free"]

#: default ratio of the bounds to the start value (both ways)
BOUND_RATIO = 10.0


@dataclass
class ReplayFit:
    """What :func:`fit_replay` asked and achieved (``to_dict`` is ``fit --json``)."""

    model: str
    free: dict[str, dict[str, float]]  # name -> value, start, ratio, std, lower, upper
    fit_before: dict[str, float]
    fit_after: dict[str, float]
    cost_before: float
    cost_after: float
    window: tuple[float, float]
    starts: int
    nfev: int
    correlation_max: float
    reasons: list[str] = field(default_factory=list)
    alpha_filter: tuple[float, float] | None = None
    alpha_filter_in_loop: bool = False

    @property
    def ok(self) -> bool:
        return not self.reasons

    def to_dict(self) -> dict[str, Any]:  # noqa: D102
        return {
            "model": self.model,
            "ok": self.ok,
            "reasons": list(self.reasons),
            "parameters": self.free if self.ok else None,
            "best_attempt": self.free,
            "fit_before": self.fit_before,
            "fit_after": self.fit_after,
            "cost_before": self.cost_before,
            "cost_after": self.cost_after,
            "window_s": list(self.window),
            "starts": self.starts,
            "nfev": self.nfev,
            "correlation_max": self.correlation_max,
            "alpha_filter": None if self.alpha_filter is None else list(self.alpha_filter),
            "alpha_filter_in_loop": self.alpha_filter_in_loop,
        }


def parse_free(items: Sequence[str]) -> dict[str, float | None]:
    """``["EI_1", "J_stator_2=0.01"]`` -> ``{"EI_1": None, "J_stator_2": 0.01}`` (start values).

    Examples
    --------
    >>> parse_free(["EI_1", "sg_2=1.2"])
    {'EI_1': None, 'sg_2': 1.2}
    """
    out: dict[str, float | None] = {}
    for item in items:
        name, eq, value = str(item).partition("=")
        name = name.strip()
        if not name:
            raise ParameterError(f"--free {item!r}: give a parameter name, e.g. --free EI_1")
        if name in out:
            raise ParameterError(f"--free {name}: given twice")
        if not eq:
            out[name] = None
            continue
        try:
            out[name] = float(value)
        except ValueError as exc:
            raise ParameterError(f"--free {item!r}: the start value is not a number") from exc
    return out


class _Replay:
    """The log's recorded controller closed around the model for parameter values."""

    def __init__(
        self,
        log: Any,
        model: str,
        sets: Mapping[str, Any],
        alpha_filter: Any = None,
        in_loop: bool = False,
    ) -> None:
        if not getattr(log, "multi_joint", False):
            raise DataError(f"{log.source}: fit needs a multi-joint log (theta_1, alpha_1, ...)")
        ctl = (log.meta or {}).get("controller") or {}
        stages = {int(s.get("joint", 1)): s for s in ctl.get("stages", [])}
        missing = [k for k in log.joints if k not in stages]
        if missing:
            raise DesignError(
                f"{log.source}: the log records no per-joint gains for joint(s) {missing} "
                "(fit replays the recorded controller: a profile such as 2dsfl finds it)"
            )
        self.K = {}
        for k in log.joints:
            Kk = np.asarray(stages[k]["K"], float).reshape(-1)
            if Kk.size != 4:
                raise DesignError(f"stage {k}: K has {Kk.size} gains, expected 4")
            self.K[k] = Kk
        self.log, self.model, self.sets = log, model, dict(sets)
        self.joints = list(log.joints)
        self.y = {}
        for k in self.joints:
            for c in ("theta", "alpha", "reference"):
                col = log.col(c, k)
                if col is None:
                    raise DataError(f"{log.source}: no {c}_{k} column")
                self.y[f"{c}_{k}"] = np.asarray(col, float)
        self.R = np.column_stack([self.y[f"reference_{k}"] for k in self.joints])
        if in_loop and alpha_filter is None:
            raise ParameterError("fit: the alpha filter in the loop needs the filter (wc, zeta)")
        self.filt = None if alpha_filter is None else _low_pass(*alpha_filter, log.dt)
        self.in_loop = tuple(map(float, alpha_filter)) if in_loop else None

    def gauge_link(self, name: str) -> int | None:
        """The link ``k`` of a gauge scale ``sg_k`` of this log, else ``None``."""
        head, _, k = name.rpartition("_")
        return int(k) if head == "sg" and k.isdigit() and int(k) in self.joints else None

    def signals(self) -> list[str]:
        return [f"{c}_{k}" for k in self.joints for c in ("theta", "alpha")]

    def run(self, values: Mapping[str, float], n: int) -> dict[str, np.ndarray]:
        """The replayed ``theta_k``, ``alpha_k`` over the first ``n`` samples."""
        from ..models.registry import load_model
        from ..sim.linear import propagate

        over = dict(self.sets)
        gauge = {k: 1.0 for k in self.joints}
        for name, v in values.items():
            k = self.gauge_link(name)
            if k is not None:
                gauge[k] = float(v)
            else:
                over[name] = float(v)
        lin = load_model(self.model, over).linearize().dense()
        A, B = as_dense(lin.A), as_dense(lin.B)
        if B.shape[1] != len(self.joints):
            raise DesignError(
                f"model {self.model!r} has {B.shape[1]} inputs for a {len(self.joints)}-joint log"
            )
        x0, _ = initial_state(lin, self.log)
        A, B, M, rows, x0 = self._loop(lin, A, B, gauge, x0)
        G = np.vstack([self.K[k] @ M[k] for k in self.joints])
        H = np.diag([self.K[k][0] for k in self.joints])
        Ad, Bd = _zoh(A, B, self.log.dt)
        W = (self.R[: n - 1] @ H.T) @ Bd.T
        with np.errstate(over="ignore", invalid="ignore"):  # an unstable trial: refused below
            X = propagate(Ad - Bd @ G, W, x0)
        if not (np.all(np.isfinite(X)) and np.max(np.abs(X)) < 1e6):
            raise DesignError("the replay diverged (the closed loop is unstable)")
        out = {
            f"{c}_{k}": X @ rows[k][i]
            for k in self.joints
            for i, c in enumerate(("theta", "alpha"))
        }
        if self.filt is not None and self.in_loop is None:  # the logged alpha is filtered
            from scipy.signal import lfilter, lfiltic

            b, a = self.filt
            for k in self.joints:
                y = out[f"alpha_{k}"]
                zi = lfiltic(b, a, [y[0]] * 2, [y[0]] * 2)
                out[f"alpha_{k}"] = lfilter(b, a, y, zi=zi)[0]
        return out

    def _loop(self, lin: Any, A: np.ndarray, B: np.ndarray, gauge: Mapping[int, float],
              x0: np.ndarray) -> tuple:  # fmt: skip
        """``(A, B, M, rows, x0)`` of the loop: ``M[k]`` the controller's reading ``[theta_k,
        alpha_k, theta_k', alpha_k']`` of the state, ``rows[k]`` the logged ``theta_k``,
        ``alpha_k``. With the filter in the loop the state is the arm's and, per link, the
        filter's ``[a_f, a_f']`` (``a_f'' = wc^2 (sg_k alpha_k - a_f) - 2 zeta wc a_f'``),
        which the controller and the log both read."""
        n, m = A.shape[0], len(self.joints)
        C = {k: _out_rows(lin, [f"theta_{k}", f"alpha_{k}"]).copy() for k in self.joints}
        for k in self.joints:
            C[k][1] *= gauge[k]  # the logged (and fed back) alpha is the gauge's
        if self.in_loop is None:
            M = {k: np.vstack([C[k], C[k] @ A]) for k in self.joints}
            return A, B, M, C, x0
        wc, zeta = self.in_loop
        N = n + 2 * m
        Aa, Ba = np.zeros((N, N)), np.zeros((N, B.shape[1]))
        Aa[:n, :n], Ba[:n] = A, B
        M, rows, xa = {}, {}, np.r_[x0, np.zeros(2 * m)]
        for j, k in enumerate(self.joints):
            i = n + 2 * j
            Aa[i, i + 1] = 1.0
            Aa[i + 1, :n] = wc**2 * C[k][1]
            Aa[i + 1, i], Aa[i + 1, i + 1] = -(wc**2), -2.0 * zeta * wc
            th = np.r_[C[k][0], np.zeros(2 * m)]
            af, daf = np.eye(N)[i], np.eye(N)[i + 1]
            M[k] = np.vstack([th, af, np.r_[C[k][0] @ A, np.zeros(2 * m)], daf])
            rows[k] = np.vstack([th, af])
            xa[i] = C[k][1] @ x0  # the filter at rest on the first reading
        return Aa, Ba, M, rows, xa


def _low_pass(wc: float, zeta: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``wc^2 / (s^2 + 2 zeta wc s + wc^2)`` ZOH-discretised at ``dt`` (``(b, a)``)."""
    from scipy.signal import cont2discrete

    if not (math.isfinite(wc) and math.isfinite(zeta) and wc > 0 and zeta > 0):
        raise ParameterError(f"fit: the alpha filter needs wc > 0 and zeta > 0, got {wc}, {zeta}")
    b, a, _ = cont2discrete(([wc**2], [1.0, 2 * zeta * wc, wc**2]), dt, method="zoh")
    return np.ravel(b), np.ravel(a)


def _window(log: Any, t_start: float | None, t_end: float | None) -> tuple[int, int]:
    t = np.asarray(log.t, float) - float(log.t[0])
    i0 = 0 if t_start is None else int(np.searchsorted(t, t_start))
    i1 = len(t) if t_end is None else int(np.searchsorted(t, t_end, side="right"))
    if i1 - i0 < 50:
        raise DataError(f"{log.source}: the fit window has {max(i1 - i0, 0)} samples (at least 50)")
    return i0, i1


#: extra starting points are drawn within this factor of the start values (and inside
#: the bounds), redrawn while the closed loop they give is unstable
START_SPREAD = 2.0


def _starts(
    lo: np.ndarray, hi: np.ndarray, n: int, seed: int, stable: Any, tries: int = 20
) -> list[np.ndarray]:
    """The start values and ``n - 1`` log-uniform draws (log coordinates) within
    ``START_SPREAD`` of them and inside the bounds, each giving a stable closed loop (a
    draw that gives none after ``tries`` is left out)."""
    rng = np.random.default_rng(seed)
    w = math.log(START_SPREAD)
    a, b = np.maximum(lo, -w), np.minimum(hi, w)
    out = [np.zeros(len(lo))]
    for _ in range(n - 1):
        for _ in range(tries):
            p = rng.uniform(a, b)
            if stable(p):
                out.append(p)
                break
    return out


def _uncertainty(J: np.ndarray, cost: float) -> tuple[np.ndarray, np.ndarray, Any]:
    """Standard errors (of ``log(value)``), correlations and, when the Jacobian is
    singular, the direction the parameters can move in together (else ``None``)."""
    _, S, Vt = np.linalg.svd(J, full_matrices=False)
    dof = max(J.shape[0] - J.shape[1], 1)
    s2 = 2.0 * cost / dof
    n = J.shape[1]
    if S[-1] <= 1e-8 * S[0]:
        return np.full(n, np.inf), np.zeros((n, n)), Vt[-1]
    cov = (Vt.T / S**2) @ Vt * s2
    std = np.sqrt(np.diag(cov))
    corr = cov / np.outer(std, std)
    np.fill_diagonal(corr, 0.0)
    return std, corr, None


def fit_replay(
    log: Any,
    model: str = "arm",
    sets: Mapping[str, Any] | None = None,
    free: Mapping[str, float | None] | Sequence[str] = (),
    *,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    starts: int = 4,
    seed: int = 0,
    t_start: float | None = None,
    t_end: float | None = None,
    min_fit: float = 50.0,
    stride: int = 5,
    alpha_filter: tuple[float, float] | None = None,
    alpha_filter_in_loop: bool = False,
) -> ReplayFit:
    """Fit the ``free`` parameters of ``model`` (with ``sets``) to a closed-loop ``log``.

    Parameters
    ----------
    log : RigLog
        A multi-joint log with the controller it ran (``log.meta["controller"]``, as the
        ``2dsfl`` profile finds it).
    free : mapping or sequence
        Parameter names, or name -> start value (``None``: the model's value, which
        must then be > 0; ``sg_k`` starts at 1).
    bounds : mapping, optional
        name -> ``(lower, upper)``, both > 0; default start / 10 and 10 x start.
    starts : int
        Number of starting points (the first is the start values).
    t_start, t_end : float, optional
        The window of the log the residuals are taken over (s from its start); the
        replay always starts at the log's first sample.
    min_fit : float
        Least NRMSE fit (%) every fitted signal must reach.
    stride : int
        Every ``stride``-th sample of the window enters the residuals.
    alpha_filter : (wc, zeta), optional
        The logged deflections are the model's through ``wc^2/(s^2 + 2 zeta wc s +
        wc^2)`` (rad/s; a sensor or logging filter): applied to the model's ``alpha_k``
        before the comparison, not in the replayed loop.
    alpha_filter_in_loop : bool
        The controller read the filtered deflections too: the filter (and its rate) is
        part of the replayed loop, and the compared ``alpha_k`` is its output.

    Returns
    -------
    ReplayFit

    Examples
    --------
    The shipped 2DSFL run (102 s), link 2's stiffness, with the file's deflection filter:

    >>> import os
    >>> from flexlink.rig.io import load_log
    >>> from flexlink.rig.reference import reference_dir
    >>> lab = os.path.join(reference_dir(), "2dsfl", "lqr_full_10deg.mat")
    >>> log = load_log(lab, profile="2dsfl")
    >>> r = fit_replay(log, "arm", {"params": "2dsfl", "N": 2}, ["EI_2"], starts=1,
    ...                alpha_filter=(12.57, 0.9))
    >>> r.ok, round(r.free["EI_2"]["ratio"], 2), r.fit_after["alpha_2"] > r.fit_before["alpha_2"]
    (True, 0.52, True)
    """
    sets = dict(sets or {})
    free = dict(free) if isinstance(free, Mapping) else dict.fromkeys(free)
    if not free:
        raise ParameterError("fit: name at least one free parameter (--free NAME)")
    if int(starts) < 1 or int(stride) < 1:
        raise ParameterError("fit: starts and stride must be at least 1")
    rp = _Replay(log, model, sets, alpha_filter, alpha_filter_in_loop)
    names = list(free)
    start = _start_values(rp, free)
    lo, hi = _log_bounds(names, start, bounds or {})
    i0, i1 = _window(log, t_start, t_end)
    sig = rp.signals()
    scale = {s: float(np.std(rp.y[s][i0:i1])) or 1.0 for s in sig}
    pick = slice(i0, i1, int(stride))

    def at(p: np.ndarray) -> dict[str, float]:
        return {n: float(s * math.exp(x)) for n, s, x in zip(names, start, p, strict=True)}

    def residuals_of(out: Mapping[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([(out[s][pick] - rp.y[s][pick]) / scale[s] for s in sig])

    def residuals(p: np.ndarray) -> np.ndarray:
        try:
            out = rp.run(at(p), i1)
        except DesignError:  # an unstable loop: a plateau the solver stays away from
            return np.full(len(sig) * len(range(i0, i1, int(stride))), 1e3)
        return residuals_of(out)

    def fits(out: Mapping[str, np.ndarray]) -> dict[str, float]:
        return {s: round(nrmse_fit(rp.y[s][i0:i1], out[s][i0:i1]), 3) for s in sig}

    def stable(p: np.ndarray) -> bool:
        try:
            rp.run(at(p), i1)
        except DesignError:
            return False
        return True

    out0 = rp.run(at(np.zeros(len(names))), i1)  # the start values (unstable: named)
    r0 = residuals_of(out0)
    tried = _starts(lo, hi, int(starts), seed, stable)
    best, nfev = _best_of(residuals, tried, lo, hi)
    std, corr, null = _uncertainty(best.jac, best.cost)
    after = fits(rp.run(at(best.x), i1))
    out_free = {
        name: {
            "value": float(start[i] * math.exp(best.x[i])),
            "start": float(start[i]),
            "ratio": float(math.exp(best.x[i])),
            "relative_std": float(std[i]),
            "lower": float(start[i] * math.exp(lo[i])),
            "upper": float(start[i] * math.exp(hi[i])),
        }
        for i, name in enumerate(names)
    }
    t = np.asarray(log.t, float) - float(log.t[0])
    return ReplayFit(
        model=model,
        free=out_free,
        fit_before=fits(out0),
        fit_after=after,
        cost_before=float(0.5 * r0 @ r0),
        cost_after=float(best.cost),
        window=(float(t[i0]), float(t[i1 - 1])),
        starts=len(tried),
        nfev=int(nfev),
        correlation_max=float(np.max(np.abs(corr))) if len(names) > 1 else 0.0,
        reasons=_reasons(out_free, best.x, lo, hi, std, corr, null, after, min_fit),
        alpha_filter=None if alpha_filter is None else tuple(map(float, alpha_filter)),
        alpha_filter_in_loop=bool(alpha_filter_in_loop),
    )


def _start_values(rp: _Replay, free: Mapping[str, float | None]) -> np.ndarray:
    """The start value of each free parameter (the model's, 1 for a gauge scale, or the
    one given), checked: a known name and a value > 0."""
    from ..models.registry import load_model

    values = load_model(rp.model, rp.sets).values
    start = np.empty(len(free))
    for i, (name, v) in enumerate(free.items()):
        is_gauge = rp.gauge_link(name) is not None
        if not is_gauge and name not in values:
            raise ParameterError(
                f"fit: {name!r} is not a parameter of {rp.model!r} (nor a gauge scale sg_k)"
            )
        if v is None:
            v = 1.0 if is_gauge else values[name]
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise ParameterError(
                f"fit: {name} starts at {v!r}; a free parameter needs a start value > 0 "
                f"(--free {name}=VALUE)"
            )
        start[i] = float(v)
    return start


def _log_bounds(
    names: list[str], start: np.ndarray, bounds: Mapping[str, tuple[float, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of ``log(value/start)``: ``BOUND_RATIO`` both ways unless ``bounds`` says."""
    lo = np.full(len(names), -math.log(BOUND_RATIO))
    hi = np.full(len(names), math.log(BOUND_RATIO))
    for name, (a, b) in bounds.items():
        if name not in names:
            raise ParameterError(f"fit: bounds for {name!r}, which is not free")
        if not (0 < a < b):
            raise ParameterError(
                f"fit: bounds of {name} must satisfy 0 < lower < upper, got {a}, {b}"
            )
        i = names.index(name)
        lo[i], hi[i] = math.log(a / start[i]), math.log(b / start[i])
        if not lo[i] < 0 < hi[i]:
            raise ParameterError(
                f"fit: the start value of {name} ({start[i]:g}) is outside its bounds"
            )
    return lo, hi


def _best_of(residuals: Any, starts: list[np.ndarray], lo: np.ndarray, hi: np.ndarray) -> tuple:
    """The best ``least_squares`` solution over the starting points, and the evaluations."""
    from scipy.optimize import least_squares

    best, nfev = None, 0
    for p0 in starts:
        res = least_squares(residuals, p0, bounds=(lo, hi), method="trf", diff_step=1e-3,
                            ftol=1e-6, xtol=1e-6, max_nfev=30 + 10 * len(p0))  # fmt: skip
        nfev += res.nfev
        if best is None or res.cost < best.cost:
            best = res
    return best, nfev


def _reasons(
    free: Mapping[str, Mapping[str, float]],
    p: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    std: np.ndarray,
    corr: np.ndarray,
    null: Any,
    after: Mapping[str, float],
    min_fit: float,
) -> list[str]:
    """Why the fit is refused (module docstring); empty when it is not."""
    names = list(free)
    out = []
    low = {s: f for s, f in after.items() if f < min_fit}
    if low:
        out.append("fit_below_min: " + ", ".join(f"{s} {f:.1f} %" for s, f in low.items())
                   + f" (< {min_fit:g} %)")  # fmt: skip
    if null is not None:
        together = [n for n, v in zip(names, null, strict=True) if abs(v) > 0.2]
        out.append(f"unidentifiable: {', '.join(together)} change together without "
                   "changing the fit (singular Jacobian)")  # fmt: skip
    for i, name in enumerate(names):
        if min(p[i] - lo[i], hi[i] - p[i]) < 1e-3:
            out.append(f"at_bound: {name} = {free[name]['value']:.4g} at its bound")
        if null is None and std[i] > 0.5:
            out.append(f"unidentifiable: {name} relative standard error {std[i]:.2g}")
    if null is None and len(names) > 1 and np.max(np.abs(corr)) > 0.99:
        i, j = np.unravel_index(np.argmax(np.abs(corr)), corr.shape)
        out.append(f"unidentifiable: {names[i]} and {names[j]} correlated {corr[i, j]:+.3f}")
    return out
