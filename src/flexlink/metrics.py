"""Step-response metrics: rise, settling, overshoot, steady-state error, deflection, voltage.

The definitions follow MATLAB's ``stepinfo`` and python-control's ``step_info``
where those apply (see ``docs/simulation.md`` for the exact formulas and the
differences). We compute them ourselves rather than calling
``control.step_info`` because python-control 0.10.2 raises ``IndexError`` when a
response never reaches the upper rise level, silently ignores
``final_output=0`` (it tests ``if yfinal:``), measures the rise levels from 0
instead of the initial value, and works on one response at a time; here an
undefined metric is NaN or inf with a flag, and :func:`step_metrics_batch` works
on many responses at once (Monte Carlo) with the same code as :func:`step_metrics`.

Examples
--------
>>> import numpy as np
>>> t = np.linspace(0.0, 20.0, 20001)
>>> m = step_metrics(t, 1.0 - np.exp(-t), target=1.0)
>>> round(m.rise_time, 4), round(m.settling_time, 3)    # ln 9 and ln 50 (2 % of final)
(2.1972, 3.912)
>>> m.overshoot_pct, m.flags
(0.0, ())
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .errors import FlexlinkError

__all__ = [
    "MetricsError",
    "StepMetrics",
    "FLAGS",
    "step_metrics",
    "step_metrics_batch",
    "metrics_from_result",
    "METRIC_KEYS",
    "SUMMARY_KEYS",
    "DEFLECTION_TIE_RTOL",
    "signed_extremum",
]


#: the largest positive and the largest negative swing of alpha count as a tie when they
#: differ by less than this fraction (0.1 %: below what a 1 ms grid resolves on the
#: link's modes); the one that came first gives the sign
DEFLECTION_TIE_RTOL = 1e-3


def _pick_extremum(pos: Any, ipos: Any, neg: Any, ineg: Any) -> np.ndarray:
    """The signed extremum from the largest positive swing ``pos`` (at index ``ipos``) and
    the largest negative swing's magnitude ``neg`` (at ``ineg``): see signed_extremum."""
    pos, neg = np.asarray(pos, float), np.asarray(neg, float)
    tie = np.abs(pos - neg) <= DEFLECTION_TIE_RTOL * np.maximum(pos, neg)
    take_pos = np.where(tie, np.asarray(ipos) <= np.asarray(ineg), pos > neg)
    return np.where(take_pos, pos, -neg)


def signed_extremum(a: Any, axis: int = -1) -> np.ndarray:
    """The sign of a maximum: the value at the largest ``|a|`` along ``axis``.

    When the largest positive and the largest negative swing differ by less than
    :data:`DEFLECTION_TIE_RTOL` (relative), they are a tie and the swing that came first
    (lowest index) is returned: a response with a negative and a positive swing of equal
    size reports the sign of the first swing, whatever the last bits of the simulation
    say.

    Examples
    --------
    >>> float(signed_extremum([0.0, -1.8394011, 0.5, 1.8393961]))
    -1.8394011
    >>> float(signed_extremum([0.0, -1.8393580, 0.5, 1.8393582]))
    -1.839358
    >>> float(signed_extremum([0.0, 1.0, -3.0, 2.0]))
    -3.0
    """
    a = np.moveaxis(np.asarray(a, dtype=float), axis, -1)
    pos, neg = np.maximum(a, 0.0), np.maximum(-a, 0.0)
    ip, ineg = np.argmax(pos, axis=-1), np.argmax(neg, axis=-1)
    pm = np.take_along_axis(pos, ip[..., None], -1)[..., 0]
    nm = np.take_along_axis(neg, ineg[..., None], -1)[..., 0]
    return _pick_extremum(pm, ip, nm, ineg)


class MetricsError(FlexlinkError, ValueError):
    """Bad input to a metric (shapes, non-increasing time, bad thresholds)."""


#: flag name -> meaning
FLAGS: dict[str, str] = {
    "nonfinite": "the response contains NaN or inf; every metric is NaN",
    "zero_step": "final value equals the initial value; rise, settling, overshoot undefined (NaN)",
    "no_rise": "the response never reaches the upper rise level; rise_time = inf",
    "not_settled": "still outside the settling band at the end; settling_time = inf",
    "zero_target": "target equals the initial value; steady_state_error_pct undefined (NaN)",
    "no_deflection": "no tip-deflection signal given; max_deflection_deg is NaN",
    "no_voltage": "no input signal given; peak_voltage and control_energy are NaN",
}

#: keys of :meth:`StepMetrics.to_dict` (the ``flexlink step --json`` keys come first)
METRIC_KEYS: tuple[str, ...] = (
    "rise_time",
    "settling_time",
    "overshoot_pct",
    "steady_state_error_pct",
    "max_deflection_deg",
    "peak_voltage",
    "peak_time",
    "control_energy",
    "residual_vibration_deg",
    "undershoot_pct",
    "final_value",
    "peak_value",
)

#: the six metrics every step summary reports (``flexlink step``, ``montecarlo``,
#: ``run-experiment``, the design search), in this order
SUMMARY_KEYS: tuple[str, ...] = METRIC_KEYS[:6]


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response (SI units; degrees where the name says ``_deg``).

    Attributes
    ----------
    rise_time : float
        s, from ``rise_limits[0]`` to ``rise_limits[1]`` of the step (10 → 90 %).
    settling_time : float
        s after ``t0``: the response stays within ``settling_threshold`` (2 %) of the step
        around the final value from then on.
    overshoot_pct : float
        % of the step, relative to the final value (default) or the target.
    steady_state_error_pct : float
        ``100 |target - y_final| / |target - y0|`` (% of the commanded step;
        from rest, % of the target).
    max_deflection_deg : float
        Signed extremum of the tip deflection (deg): the value with the largest magnitude,
        near-ties (within :data:`DEFLECTION_TIE_RTOL`) resolved by the first in time
        (:func:`signed_extremum`).
    peak_voltage : float
        ``max |u|`` (V), including the kick at ``t0``.
    peak_time : float
        s after ``t0`` of the largest excursion in the direction of the step.
    control_energy : float
        ``∫ u² dt`` (V² s), trapezoidal.
    residual_vibration_deg : float
        ``max |α|`` (deg) over ``t >= t0 + settling_time`` (or ``residual_after``).
    undershoot_pct : float
        Largest excursion opposite to the step, % of the step.
    final_value, peak_value : float
        The final value used and the peak value (signal units, e.g. rad).
    flags : tuple of str
        Names from :data:`FLAGS` for metrics that are undefined.
    """

    rise_time: float
    settling_time: float
    overshoot_pct: float
    steady_state_error_pct: float
    max_deflection_deg: float
    peak_voltage: float
    peak_time: float
    control_energy: float
    residual_vibration_deg: float
    undershoot_pct: float
    final_value: float
    peak_value: float
    flags: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (floats, ``flags`` as a list); keys as :data:`METRIC_KEYS` plus ``flags``."""
        d = asdict(self)
        d["flags"] = list(self.flags)
        return {k: (float(v) if k != "flags" else v) for k, v in d.items()}


def _as_2d(a: Any, name: str, T: int) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != T:
        raise MetricsError(f"{name} must have shape (T,) or (batch, T) with T={T}; got {arr.shape}")
    return arr


def _first_cross(t: np.ndarray, s: np.ndarray, level: np.ndarray, interpolate: bool):
    """First time each row of ``s`` reaches ``level`` (s >= level); inf if never."""
    hit = s >= level[:, None]
    anyhit = hit.any(axis=1)
    i = np.argmax(hit, axis=1)
    rows = np.arange(s.shape[0])
    out = t[i].astype(float)
    if interpolate:
        ok = anyhit & (i > 0)
        j = i[ok]
        r = rows[ok]
        s0, s1 = s[r, j - 1], s[r, j]
        frac = np.where(s1 != s0, (level[ok] - s0) / np.where(s1 != s0, s1 - s0, 1.0), 1.0)
        out[ok] = t[j - 1] + np.clip(frac, 0.0, 1.0) * (t[j] - t[j - 1])
    out[~anyhit] = np.inf
    return out


def step_metrics_batch(
    t: Any,
    y: Any,
    *,
    target: Any,
    alpha: Any = None,
    u: Any = None,
    final_value: Any = None,
    t0: float | None = None,
    rise_limits: tuple[float, float] = (0.1, 0.9),
    settling_threshold: float = 0.02,
    overshoot_reference: str = "final",
    interpolate: bool = True,
    residual_after: float | None = None,
) -> dict[str, np.ndarray]:
    """Vectorised :func:`step_metrics` over a batch of responses on one time grid.

    Parameters
    ----------
    t : array_like, shape (T,)
    y : array_like, shape (B, T) or (T,)
        The responses (e.g. hub angle, rad).
    target : float or array_like, shape (B,)
        The commanded final value (e.g. θ_ref in rad).
    alpha : array_like, shape (B, T), optional
        Tip deflection (rad) for ``max_deflection_deg`` and ``residual_vibration_deg``.
    u : array_like, shape (B, T) or (B, T, m), optional
        Plant input (V) for ``peak_voltage`` and ``control_energy``.
    Other parameters
        As :func:`step_metrics`.

    Returns
    -------
    dict
        One array of shape (B,) per key of :data:`METRIC_KEYS`, plus ``"flag_<name>"``
        boolean arrays for each flag of :data:`FLAGS`.
    """
    tt = np.asarray(t, dtype=float).reshape(-1)
    T = tt.size
    if T < 2:
        raise MetricsError(f"need at least 2 samples, got {T}")
    if not np.all(np.isfinite(tt)) or np.any(np.diff(tt) <= 0):
        raise MetricsError("time must be finite and strictly increasing")
    lo_f, hi_f, thr = _check_thresholds(rise_limits, settling_threshold, overshoot_reference)
    with np.errstate(all="ignore"):
        return _metrics_core(
            tt,
            _as_2d(y, "y", T),
            target,
            alpha,
            u,
            final_value,
            t0,
            lo_f,
            hi_f,
            thr,
            overshoot_reference,
            interpolate,
            residual_after,
        )


def _metrics_core(
    tt, Y, target, alpha, u, final_value, t0, lo_f, hi_f, thr,
    overshoot_reference, interpolate, residual_after,
):  # fmt: skip
    T = tt.size
    nb = Y.shape[0]
    tgt = np.broadcast_to(np.asarray(target, dtype=float), (nb,)).astype(float)
    t_origin = tt[0] if t0 is None else float(t0)
    nonfinite = ~np.all(np.isfinite(Y), axis=1) | ~np.isfinite(tgt)
    Ys = np.where(np.isfinite(Y), Y, 0.0) if nonfinite.any() else Y
    y0 = Ys[:, 0]
    y_sse = Ys[:, -1].copy()  # steady state for the error: y[-1] unless a number is given
    if final_value is None:
        yf = Ys[:, -1].copy()
    elif isinstance(final_value, str):
        if final_value != "target":
            raise MetricsError(
                f"final_value must be None, a number or 'target', got {final_value!r}"
            )
        yf = tgt.copy()
    else:
        yf = np.broadcast_to(np.asarray(final_value, dtype=float), (nb,)).astype(float)
        nonfinite |= ~np.isfinite(yf)
        y_sse = yf
    step = yf - y0
    scale = np.maximum(np.abs(Ys).max(axis=1), np.abs(yf))
    zero_step = (np.abs(step) <= 1e-12 * np.maximum(scale, 1e-300)) & ~nonfinite
    sgn = np.where(step >= 0, 1.0, -1.0)
    astep = np.where(zero_step | (step == 0), 1.0, np.abs(step))
    # normalised response: 0 at the initial value, 1 at the final value
    S = (Ys - y0[:, None]) * (sgn / astep)[:, None]

    # rise time: first reaching lo and hi of the step from the initial value
    t_lo = _first_cross(tt, S, np.full(nb, lo_f), interpolate)
    t_hi = _first_cross(tt, S, np.full(nb, hi_f), interpolate)
    no_rise = ~np.isfinite(t_hi) & ~zero_step & ~nonfinite
    rise = np.where(no_rise, np.inf, t_hi - t_lo)

    # settling time: after the last sample outside the band |y - yf| <= thr |step|
    E = np.abs(S - 1.0)  # |y - yf| / |step|
    outside = E > thr
    anyout = outside.any(axis=1)
    last = T - 1 - np.argmax(outside[:, ::-1], axis=1)
    not_settled = anyout & (last == T - 1) & ~zero_step & ~nonfinite
    nxt = np.minimum(last + 1, T - 1)
    ts = tt[nxt].astype(float)
    if interpolate:
        rows = np.arange(nb)
        e0 = E[rows, last] - thr
        e1 = E[rows, nxt] - thr
        frac = np.where(e0 != e1, e0 / np.where(e0 != e1, e0 - e1, 1.0), 1.0)
        ts = np.where(nxt > last, tt[last] + np.clip(frac, 0, 1) * (tt[nxt] - tt[last]), ts)
    ts = np.where(anyout, ts, tt[0])
    settling = np.where(not_settled, np.inf, ts - t_origin)

    # peak (in the step direction), overshoot, undershoot
    ipk = np.argmax(S, axis=1)
    rows = np.arange(nb)
    spk = S[rows, ipk]
    peak_value = Ys[rows, ipk]
    peak_time = tt[ipk] - t_origin
    if overshoot_reference == "final":
        os_pct = 100.0 * np.maximum(spk - 1.0, 0.0)
    else:
        tstep = tgt - y0
        ok = np.abs(tstep) > 0
        rel = np.where(
            ok, (peak_value - tgt) * np.sign(tstep) / np.where(ok, np.abs(tstep), 1.0), 0
        )
        os_pct = np.where(ok, 100.0 * np.maximum(rel, 0.0), np.nan)
    us_pct = 100.0 * np.maximum(-S.min(axis=1), 0.0)

    # steady-state error: % of the commanded step (= % of target from rest)
    tstep = tgt - y0
    zero_target = (np.abs(tstep) == 0) & ~nonfinite
    sse = np.where(
        zero_target, np.nan, 100.0 * np.abs(tgt - y_sse) / np.where(zero_target, 1.0, np.abs(tstep))
    )

    for arr in (rise, settling, os_pct, us_pct, peak_time):
        arr[zero_step] = np.nan
    peak_time = np.where(zero_step, np.nan, peak_time)

    # deflection, residual vibration
    if alpha is not None:
        Al = _as_2d(alpha, "alpha", T)
        if Al.shape[0] != nb:
            raise MetricsError(f"alpha has {Al.shape[0]} rows; y has {nb}")
        bad = ~np.all(np.isfinite(Al), axis=1)
        nonfinite |= bad
        if bad.any():
            Al = np.where(np.isfinite(Al), Al, 0.0)
        max_defl = np.rad2deg(signed_extremum(Al, axis=1))
        if residual_after is None:
            # samples after the last one outside the band (all samples if never outside)
            first = np.where(anyout, last + 1, 0)
            ok_res = ~not_settled & ~zero_step
        else:
            first = np.full(nb, np.searchsorted(tt, float(residual_after), side="left"))
            ok_res = first < T
        after = np.arange(T)[None, :] >= first[:, None]
        resid = np.where(after, np.abs(Al), -np.inf).max(axis=1)
        resid = np.where(ok_res & after.any(axis=1), np.rad2deg(resid), np.nan)
        no_defl = np.zeros(nb, bool)
    else:
        max_defl = np.full(nb, np.nan)
        resid = np.full(nb, np.nan)
        no_defl = np.ones(nb, bool)
    if u is not None:
        Ua = np.asarray(u, dtype=float)
        if Ua.ndim == 1:
            Ua = Ua[None, :, None]
        elif Ua.ndim == 2:
            Ua = Ua[:, :, None]
        if Ua.shape[:2] != (nb, T):
            raise MetricsError(
                f"u must have shape (B, T) or (B, T, m) = ({nb}, {T}, m); got {Ua.shape}"
            )
        bad = ~np.all(np.isfinite(Ua), axis=(1, 2))
        nonfinite |= bad
        if bad.any():
            Ua = np.where(np.isfinite(Ua), Ua, 0.0)
        peak_v = np.abs(Ua).max(axis=(1, 2))
        u2 = (Ua**2).sum(axis=2)
        energy = 0.5 * ((u2[:, 1:] + u2[:, :-1]) * np.diff(tt)[None, :]).sum(axis=1)
        no_u = np.zeros(nb, bool)
    else:
        peak_v = np.full(nb, np.nan)
        energy = np.full(nb, np.nan)
        no_u = np.ones(nb, bool)

    out = {
        "rise_time": rise,
        "settling_time": settling,
        "overshoot_pct": os_pct,
        "steady_state_error_pct": sse,
        "max_deflection_deg": max_defl,
        "peak_voltage": peak_v,
        "peak_time": peak_time,
        "control_energy": energy,
        "residual_vibration_deg": resid,
        "undershoot_pct": us_pct,
        "final_value": yf,
        "peak_value": peak_value,
    }
    out = _mask_nonfinite(out, nonfinite)
    flags = {
        "nonfinite": nonfinite,
        "zero_step": zero_step & ~nonfinite,
        "no_rise": no_rise & ~nonfinite,
        "not_settled": not_settled & ~nonfinite,
        "zero_target": zero_target & ~nonfinite,
        "no_deflection": no_defl,
        "no_voltage": no_u,
    }
    for k, v in flags.items():
        out[f"flag_{k}"] = np.asarray(v, dtype=bool)
    return out


def _row(out: dict[str, np.ndarray], i: int, *, report_missing: bool = False) -> StepMetrics:
    flags = tuple(
        k
        for k in FLAGS
        if out[f"flag_{k}"][i] and (report_missing or k not in ("no_deflection", "no_voltage"))
    )
    return StepMetrics(**{k: float(out[k][i]) for k in METRIC_KEYS}, flags=flags)


def _mask_nonfinite(values: dict[str, Any], nonfinite: np.ndarray) -> dict[str, np.ndarray]:
    """Float copies of the metric arrays with NaN where the response was not finite."""
    out = {}
    for k, v in values.items():
        a = np.asarray(v, dtype=float).copy()
        a[nonfinite] = np.nan
        out[k] = a
    return out


def _check_thresholds(
    rise_limits: Any, settling_threshold: Any, overshoot_reference: str
) -> tuple[float, float, float]:
    """Validate the metric thresholds; return ``(rise_low, rise_high, settling_band)``."""
    lo_f, hi_f = (float(v) for v in rise_limits)
    if not (0.0 <= lo_f < hi_f <= 1.0):
        raise MetricsError(f"rise_limits must satisfy 0 <= low < high <= 1, got {rise_limits}")
    thr = float(settling_threshold)
    if not (0.0 < thr < 1.0):
        raise MetricsError(f"settling_threshold must be in (0, 1), got {settling_threshold}")
    if overshoot_reference not in ("final", "target"):
        raise MetricsError(
            f"overshoot_reference must be 'final' or 'target', got {overshoot_reference!r}"
        )
    return lo_f, hi_f, thr


def step_metrics(
    t: Any,
    y: Any,
    *,
    target: float,
    alpha: Any = None,
    u: Any = None,
    final_value: float | str | None = None,
    t0: float | None = None,
    rise_limits: tuple[float, float] = (0.1, 0.9),
    settling_threshold: float = 0.02,
    overshoot_reference: str = "final",
    interpolate: bool = True,
    residual_after: float | None = None,
) -> StepMetrics:
    """Step-response metrics of one response.

    Parameters
    ----------
    t : array_like, shape (T,)
        Strictly increasing time (s).
    y : array_like, shape (T,)
        The response (e.g. the hub angle θ in rad).
    target : float
        The commanded final value (θ_ref, rad). Used for the steady-state error and,
        with ``overshoot_reference="target"``, for the overshoot.
    alpha : array_like, shape (T,), optional
        Tip deflection (rad).
    u : array_like, shape (T,) or (T, m), optional
        Plant input (V).
    final_value : float or "target", optional
        The steady-state value; default the last sample ``y[-1]`` (as ``stepinfo(y, t)``
        on data). A value that is never reached gives ``not_settled`` / ``no_rise``.
    t0 : float, optional
        Time of the step (default ``t[0]``); settling and peak times are measured from it.
    rise_limits : (float, float), default (0.1, 0.9)
        Fractions of the step for the rise time.
    settling_threshold : float, default 0.02
        Half-width of the settling band as a fraction of the step.
    overshoot_reference : {"final", "target"}, default "final"
        Overshoot relative to the final value (stepinfo, the thesis's tables) or to the target.
    interpolate : bool, default True
        Interpolate crossing times linearly between samples. ``False`` reports sample
        times exactly as python-control's ``step_info`` does.
    residual_after : float, optional
        Start of the residual-vibration window (s, absolute); default ``t0 + settling_time``.

    Returns
    -------
    StepMetrics
        Undefined metrics are NaN (or inf for "never rises"/"never settles") with a flag.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 5, 5001)
    >>> m = step_metrics(t, 0.91 * (1 - np.exp(-5 * t)), target=1.0)
    >>> round(m.steady_state_error_pct, 2), m.overshoot_pct
    (9.0, 0.0)
    >>> step_metrics(t, 0.5 * (1 - np.exp(-5 * t)), target=1.0, final_value="target").flags
    ('no_rise', 'not_settled')
    """
    y1 = np.asarray(y, dtype=float)
    if y1.ndim != 1:
        raise MetricsError(f"y must be 1-D, got shape {y1.shape}; use step_metrics_batch")
    uu = None
    if u is not None:
        ua = np.asarray(u, dtype=float)
        uu = ua[None, :] if ua.ndim == 1 else ua[None, :, :]
    out = step_metrics_batch(
        t,
        y1[None, :],
        target=float(target),
        alpha=None if alpha is None else np.asarray(alpha, dtype=float)[None, :],
        u=uu,
        final_value=final_value,
        t0=t0,
        rise_limits=rise_limits,
        settling_threshold=settling_threshold,
        overshoot_reference=overshoot_reference,
        interpolate=interpolate,
        residual_after=residual_after,
    )
    return _row(out, 0)


def metrics_from_result(
    result: Any,
    *,
    target: float,
    output: str = "hub_angle_output",
    deflection: str | None = "tip_deflection_output",
    **kwargs: Any,
) -> StepMetrics:
    """:func:`step_metrics` of a :class:`~flexlink.sim.results.SimResult`.

    ``output`` and ``deflection`` are output names or roles (defaults: the standard
    roles, falling back to ``"theta"``/``"alpha"``); the input is the applied ``u``.
    """

    def get(name: str, fallback: str | None) -> np.ndarray | None:
        for nm in (name, fallback):
            if nm is None:
                continue
            try:
                return result.output(nm)
            except (KeyError, ValueError):
                continue
        return None

    y = get(output, "theta")
    if y is None:
        raise MetricsError(f"result has no output {output!r}; outputs are {result.outputs}")
    a = get(deflection, "alpha") if deflection is not None else None
    return step_metrics(result.t, y, target=target, alpha=a, u=result.u, **kwargs)
