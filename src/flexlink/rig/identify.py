"""Identification from rig logs that never lies: free-decay windows found in the log, the
link's natural frequency and damping per window with quality gates, the equivalent
stiffness K_s = J_s ω² (Eq. 3.28), motor/friction parameters (open-loop voltage step or
pulse), and the first resonance of a frequency-response table.

Free vibration. A closed-loop log holds free decay only where a joint is held still by
its controller while its link rings. :func:`free_decay_windows` finds those spans: in a
sliding window of :data:`HOLD_WINDOW_S` = 0.2 s, the link's own hub must move (peak to peak)
less than :data:`HOLD_RATIO` = 0.2 times the link's deflection peak-to-peak, every other hub
of a multi-joint log less than :data:`OTHER_HOLD_RATIO` = 1.0 times it, and the deflection must stand :data:`RING_SNR` = 10 noise σ above the noise
(σ from the median absolute sample-to-sample difference); spans shorter than
:data:`MIN_WINDOW_S` = 0.5 s are dropped. Each span is fitted from its largest early peak by
:func:`free_vibration`: ``A e^{-ζ ω_n t} cos(ω_d t + φ) + c`` (scipy ``least_squares``, the
starting guess clamped inside the bounds), and the logarithmic decrement from **all**
peaks above the noise (least squares on ``log|peak|`` against time, so ζ ω_n is the
slope). A window passes the quality gates when the fit's r² ≥ :data:`MIN_R2` = 0.99, it has
at least :data:`MIN_PEAKS` = 3 peaks, and the peaks do not grow; otherwise it is listed in
``rejected`` with the reason. The result is the median over the windows that pass, with
the spread (1.4826 × the median absolute deviation, a robust standard deviation; 0 for one
window). A hub held by a controller damps its link through motions below the encoder's
resolution: on the emulated rig's LQR log a looser hold (0.5) finds a window with ζ = 0.082
against the link's structural 0.03, which is why the default is strict (that log is then
not identifiable). No window passing raises :class:`NotIdentifiable` (the CLI: exit 3,
``not identifiable: <reason>``).

Motor (open-loop voltage): the rigid-body model ``τ_m θ̈ + θ̇ = K_v (V − V_c sgn θ̇)``
(viscous + back-emf damping, Coulomb friction as an equivalent voltage ``V_c``, with
sticking) is simulated on the logged voltage and fitted to the logged hub angle. With a
single voltage level ``K_v`` and ``V_c`` cannot be separated: the fit then reports
``K_v_eff = K_v (1 − V_c / V)`` and leaves ``V_c`` as None; a pulse (the voltage returns
to 0 and the hub coasts to rest) identifies all three. A closed-loop log is refused.

Examples
--------
>>> import numpy as np
>>> t = np.arange(0, 5, 1e-3)
>>> wn, z = 18.5, 0.03
>>> y = np.exp(-z * wn * t) * np.cos(wn * np.sqrt(1 - z * z) * t)
>>> r = free_vibration(t, y)
>>> round(r["omega_n"], 3), round(r["zeta"], 4)
(18.5, 0.03)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import DataError, FlexlinkError

__all__ = [
    "NotIdentifiable",
    "free_vibration",
    "free_decay_windows",
    "identify_free_vibration",
    "log_decrement",
    "motor_step",
    "stiffness",
    "identify_log",
    "frequency_response",
    "model_link_inertia",
    "HOLD_RATIO",
    "OTHER_HOLD_RATIO",
    "HOLD_WINDOW_S",
    "RING_SNR",
    "MIN_WINDOW_S",
    "MIN_R2",
    "MIN_PEAKS",
]

#: hub peak-to-peak / deflection peak-to-peak below which the hub counts as held
HOLD_RATIO = 0.2
#: the same for the other hubs of a multi-joint log (their motion forces this link)
OTHER_HOLD_RATIO = 1.0
#: length of the sliding window of the hold test (s)
HOLD_WINDOW_S = 0.2
#: the deflection's peak-to-peak must exceed this many noise standard deviations
RING_SNR = 10.0
#: shortest free-decay window kept (s)
MIN_WINDOW_S = 0.5
#: a window's fit must explain at least this fraction of the variance
MIN_R2 = 0.99
#: a window needs at least this many peaks above the noise
MIN_PEAKS = 3


class NotIdentifiable(FlexlinkError, ValueError):
    """The data do not identify what was asked; ``reason`` says why (CLI exit 3)."""

    def __init__(self, reason: str, *, rejected: list[dict[str, Any]] | None = None):
        self.reason = reason
        self.rejected = list(rejected or [])
        super().__init__(reason)


def _noise_sigma(y: np.ndarray) -> float:
    d = np.diff(np.asarray(y, float))
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2))


def log_decrement(t: np.ndarray, x: np.ndarray, peaks: np.ndarray) -> dict[str, Any]:
    """ζ and ω_n from the peaks of |x| (x about its offset) by least squares.

    ``log|x(t_p)| = a − σ t_p`` fitted to every peak gives σ = ζ ω_n; alternate peaks
    (positive and negative) half a period apart give ω_d. Returns ``omega_n``, ``zeta``,
    ``delta`` (the decrement per period, σ 2π/ω_d), ``n_peaks`` and ``sigma``.
    """
    tp = t[peaks]
    lp = np.log(np.abs(x[peaks]))
    A = np.column_stack([np.ones_like(tp), -tp])
    (a, sigma), *_ = np.linalg.lstsq(A, lp, rcond=None)
    half = np.diff(tp)
    wd = math.pi / float(np.median(half)) if half.size else math.nan
    wn = math.sqrt(wd**2 + sigma**2) if math.isfinite(wd) else math.nan
    zeta = float(sigma / wn) if wn > 0 else math.nan
    return {"omega_n": wn, "zeta": zeta, "delta": float(sigma * 2 * math.pi / wd),
            "n_peaks": int(len(peaks)), "sigma": float(sigma)}  # fmt: skip


def _extrema(x: np.ndarray, dist: int, floor: float) -> np.ndarray:
    """Alternating extrema of x (positive and negative lobes), each above ``floor``."""
    from scipy.signal import find_peaks

    pos, _ = find_peaks(x, distance=max(dist, 1))
    neg, _ = find_peaks(-x, distance=max(dist, 1))
    ext = np.sort(np.concatenate([pos, neg]))
    ext = ext[np.abs(x[ext]) > floor]
    # keep one extremum per lobe (alternating signs)
    out: list[int] = []
    for i in ext:
        if out and np.sign(x[i]) == np.sign(x[out[-1]]):
            if abs(x[i]) > abs(x[out[-1]]):
                out[-1] = int(i)
            continue
        out.append(int(i))
    return np.asarray(out, int)


def free_vibration(
    t: np.ndarray, y: np.ndarray, *, min_peak_snr: float = 10.0, source: str = "log",
    noise: float | None = None,
) -> dict[str, Any]:  # fmt: skip
    """ω_n and ζ of one decaying oscillation ``y(t)`` (log decrement and least squares).

    Parameters
    ----------
    min_peak_snr : float
        Peaks used for the decrement must exceed this many noise standard deviations.
    noise : float, optional
        The noise standard deviation; default from the sample-to-sample differences.

    Returns
    -------
    dict
        ``omega_n``, ``zeta`` (the fit), ``omega_d``, ``log_decrement`` (every peak),
        ``fit_r2``, ``offset``, ``amplitude``, ``n_peaks``, ``growing`` (the peaks grow).

    Raises
    ------
    DataError
        If fewer than three peaks stand above the noise.
    """
    from scipy.optimize import least_squares

    t = np.asarray(t, float) - float(t[0])
    y = np.asarray(y, float)
    c0 = float(np.median(y))
    x = y - c0
    sig = _noise_sigma(y) if noise is None else float(noise)
    dt = float(np.median(np.diff(t)))
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    freqs = np.fft.rfftfreq(len(x), dt) * 2 * math.pi
    spec[0] = 0.0
    w_guess = float(freqs[int(np.argmax(spec))])
    if w_guess <= 0:
        raise DataError(f"{source}: no oscillation found in the tip-deflection signal")
    dist = max(1, int(0.35 * (2 * math.pi / w_guess) / dt))
    ext = _extrema(x, dist, max(min_peak_snr * sig, 1e-12))
    if len(ext) < 3:
        raise DataError(
            f"{source}: column 'alpha': fewer than 3 oscillation peaks above the noise "
            f"({len(ext)} found); not a free-vibration log?"
        )
    ld = log_decrement(t, x, ext)
    i0 = int(ext[0])
    tt, yy = t[i0:] - t[i0], y[i0:]
    w_lo, w_hi = 0.3 * w_guess, 3.0 * w_guess
    lo = np.array([-np.inf, 0.0, w_lo, -np.pi, -np.inf])
    hi = np.array([np.inf, 0.99, w_hi, np.pi, np.inf])

    def model(p: np.ndarray) -> np.ndarray:
        a, z, w, ph, c = p
        return a * np.exp(-z * w * tt) * np.cos(w * math.sqrt(max(1 - z * z, 1e-12)) * tt + ph) + c

    z0 = ld["zeta"] if math.isfinite(ld["zeta"]) else 0.01
    w0 = ld["omega_n"] if math.isfinite(ld["omega_n"]) else w_guess
    p0 = np.array([x[i0], z0, w0, 0.0, c0])
    eps = 1e-9
    with np.errstate(invalid="ignore"):
        lo_in = np.where(np.isfinite(lo), lo + eps * (1 + np.abs(lo)), lo)
        hi_in = np.where(np.isfinite(hi), hi - eps * (1 + np.abs(hi)), hi)
    p0 = np.minimum(np.maximum(p0, lo_in), hi_in)
    fit = least_squares(lambda p: model(p) - yy, p0, x_scale="jac", bounds=(lo, hi))
    a, z, w, ph, c = fit.x
    resid = fit.fun
    den = float(np.sum((yy - yy.mean()) ** 2))
    r2 = 1 - float(np.sum(resid**2) / den) if den > 0 else math.nan
    return {
        "omega_n": float(w),
        "zeta": float(z),
        "omega_d": float(w * math.sqrt(1 - z * z)),
        "log_decrement": {k: ld[k] for k in ("omega_n", "zeta", "delta", "n_peaks")},
        "fit_r2": r2,
        "offset": float(c),
        "amplitude": float(a),
        "n_peaks": int(len(ext)),
        "growing": bool(ld["sigma"] <= 0),
        "zeta_at_bound": bool(z <= 1e-6 or z >= 0.99 - 1e-6),
    }


def _rolling_ptp(y: np.ndarray, w: int) -> np.ndarray:
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    return maximum_filter1d(y, w, mode="nearest") - minimum_filter1d(y, w, mode="nearest")


def free_decay_windows(
    t: np.ndarray,
    theta: np.ndarray | None,
    alpha: np.ndarray,
    *,
    other_hubs: list[np.ndarray] | None = None,
    hold_ratio: float = HOLD_RATIO,
    other_ratio: float = OTHER_HOLD_RATIO,
    window_s: float = HOLD_WINDOW_S,
    ring_snr: float = RING_SNR,
    min_window_s: float = MIN_WINDOW_S,
) -> list[tuple[int, int]]:
    """Index spans ``[i0, i1)`` where every hub is held and the link rings (module docstring)."""
    t = np.asarray(t, float)
    alpha = np.asarray(alpha, float)
    dt = float(np.median(np.diff(t)))
    w = max(3, int(round(window_s / dt)))
    link = _rolling_ptp(alpha, w)
    sig = _noise_sigma(alpha)
    held = link > ring_snr * max(sig, 1e-15)
    if theta is not None:
        held &= _rolling_ptp(np.asarray(theta, float), w) <= hold_ratio * link
    for hub in other_hubs or []:
        held &= _rolling_ptp(np.asarray(hub, float), w) <= other_ratio * link
    spans = []
    edges = np.flatnonzero(np.diff(np.r_[0, held.astype(np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if (b - a) * dt >= min_window_s:
            spans.append((int(a), int(b)))
    return spans


def _simulate_motor(t: np.ndarray, V: np.ndarray, K: float, tau: float, Vc: float) -> np.ndarray:
    # exact first-order update per sample with a held input; sticking when the friction
    # can hold the hub (no library integrates Coulomb friction with sticking exactly)
    n = len(t)
    th = np.zeros(n)
    w = 0.0
    for k in range(n - 1):
        h = t[k + 1] - t[k]
        e = math.exp(-h / tau)
        v = V[k]
        if w == 0.0 and abs(v) <= Vc:
            th[k + 1] = th[k]
            continue
        s = math.copysign(1.0, w) if w != 0.0 else math.copysign(1.0, v)
        ws = K * (v - Vc * s)
        w1 = ws + (w - ws) * e
        if w != 0.0 and (w1 > 0) != (w > 0) and abs(v) <= Vc:
            # coasting to rest within the step: time to zero, then stuck
            tz = -tau * math.log(ws / (ws - w)) if (ws - w) != 0 and ws / (ws - w) > 0 else h
            tz = min(max(tz, 0.0), h)
            th[k + 1] = th[k] + ws * tz + (w - ws) * tau * (1 - math.exp(-tz / tau))
            w = 0.0
            continue
        th[k + 1] = th[k] + ws * h + (w - ws) * tau * (1 - e)
        w = w1
    return th


def motor_step(
    t: np.ndarray, theta: np.ndarray, V: np.ndarray, *, delay_samples: int = 0, source: str = "log"
) -> dict[str, Any]:
    """Fit ``τ_m θ̈ + θ̇ = K_v (V − V_c sgn θ̇)`` to a logged open-loop run.

    ``delay_samples`` is the known actuator delay (the logged voltage reaches the motor
    that many samples later; ``meta.json`` of a flexlink run records it).

    Returns ``K_v`` (rad/s per V), ``tau_m`` (s), ``V_coulomb`` (V or None) and
    ``K_v_eff`` (the steady speed per volt at the first voltage level).
    """
    from scipy.optimize import least_squares

    t = np.asarray(t, float) - float(t[0])
    theta = np.asarray(theta, float) - float(theta[0])
    V = np.asarray(V, float)
    if delay_samples > 0:
        V = np.concatenate([np.zeros(delay_samples), V[: len(V) - delay_samples]])
    levels = np.unique(np.round(V[np.abs(V) > 1e-9], 6))
    if levels.size == 0:
        raise DataError(
            f"{source}: column 'applied_voltage' is zero throughout: not a voltage test"
        )
    V1 = float(V[np.argmax(np.abs(V) > 1e-9)])
    two_levels = bool(
        np.any(np.abs(V) <= 1e-9) and np.any(np.abs(V[np.argmax(np.abs(V) > 0) :]) <= 1e-9)
    )
    # initial guesses from the speed at the end of the first level
    k_end = int(np.nonzero(np.abs(V - V1) < 1e-9)[0][-1])
    w_end = (theta[k_end] - theta[max(0, k_end - 20)]) / (t[k_end] - t[max(0, k_end - 20)])
    K0 = max(abs(w_end / V1), 1e-3)
    tau0 = 0.05
    if two_levels:
        fun = lambda p: _simulate_motor(t, V, p[0], p[1], p[2]) - theta  # noqa: E731
        p0, lo, hi = [K0, tau0, 0.05 * abs(V1)], [1e-6, 1e-4, 0.0], [np.inf, 10.0, abs(V1)]
    else:
        fun = lambda p: _simulate_motor(t, V, p[0], p[1], 0.0) - theta  # noqa: E731
        p0, lo, hi = [K0, tau0], [1e-6, 1e-4], [np.inf, 10.0]
    fit = least_squares(fun, p0, bounds=(lo, hi), x_scale="jac")
    K, tau = float(fit.x[0]), float(fit.x[1])
    Vc = float(fit.x[2]) if two_levels else None
    return {
        "K_v": K if two_levels else None,
        "tau_m": tau,
        "V_coulomb": Vc,
        "K_v_eff": K * (1 - (Vc or 0.0) / abs(V1)) if two_levels else K,
        "V_test": V1,
        "rms_error_rad": float(np.sqrt(np.mean(fit.fun**2))),
    }


def stiffness(omega_n: float, J_s: float) -> float:
    """Equivalent link stiffness ``K_s = J_s ω_n²`` (Eq. 3.28; for the held-hub test)."""
    return float(J_s * omega_n**2)


def _robust_spread(v: np.ndarray) -> float:
    v = np.asarray(v, float)
    if v.size < 2:
        return 0.0
    return float(1.4826 * np.median(np.abs(v - np.median(v))))


def identify_free_vibration(
    t: np.ndarray,
    alpha: np.ndarray,
    theta: np.ndarray | None = None,
    *,
    other_hubs: list[np.ndarray] | None = None,
    t_start: float | None = None,
    t_end: float | None = None,
    min_r2: float = MIN_R2,
    min_peaks: int = MIN_PEAKS,
    hold_ratio: float = HOLD_RATIO,
    source: str = "log",
) -> dict[str, Any]:
    """Find the free-decay windows, fit each, gate them, return the median and spread.

    Raises
    ------
    NotIdentifiable
        When no window passes the quality gates (the reasons of every rejection listed).
    """
    t = np.asarray(t, float)
    sel = np.ones(len(t), bool)
    if t_start is not None:
        sel &= t >= t_start
    if t_end is not None:
        sel &= t <= t_end
    if sel.sum() < 10:
        raise NotIdentifiable(
            f"{source}: --t-start/--t-end leave {int(sel.sum())} samples (the log spans "
            f"{t[0]:.6g}..{t[-1]:.6g} s)"
        )
    idx = np.flatnonzero(sel)
    t_, a_ = t[idx], np.asarray(alpha, float)[idx]
    th_ = None if theta is None else np.asarray(theta, float)[idx]
    oh_ = [np.asarray(h, float)[idx] for h in (other_hubs or [])]
    spans = free_decay_windows(t_, th_, a_, other_hubs=oh_, hold_ratio=hold_ratio)
    sig = _noise_sigma(a_)
    windows: list[dict[str, Any]] = []
    rejected: list[dict[str, Any]] = []
    fits: list[dict[str, Any]] = []
    for i0, i1 in spans:
        seg_t, seg_a = t_[i0:i1], a_[i0:i1]
        # the free decay starts at the largest deflection in the first third of the span
        k = int(np.argmax(np.abs(seg_a[: max(3, (i1 - i0) // 3)] - np.median(seg_a))))
        seg_t, seg_a = seg_t[k:], seg_a[k:]
        w = {"t_start": float(seg_t[0]), "t_end": float(seg_t[-1])}
        try:
            r = free_vibration(seg_t, seg_a, source=source, noise=sig)
        except DataError as exc:
            import re

            m = re.search(r"\((\d+) found\)", str(exc))
            n = m.group(1) if m else "no"
            rejected.append({**w, "reason": f"{n} peaks above the noise, fewer than {min_peaks}"})
            continue
        w.update({"omega_n": r["omega_n"], "zeta": r["zeta"], "r2": r["fit_r2"],
                  "peaks": r["n_peaks"], "log_decrement": r["log_decrement"]})  # fmt: skip
        reasons = []
        if not (r["fit_r2"] >= min_r2):
            reasons.append(f"fit r2 {r['fit_r2']:.3f} below {min_r2}")
        if r["n_peaks"] < min_peaks:
            reasons.append(f"{r['n_peaks']} peaks, fewer than {min_peaks}")
        if r["growing"]:
            reasons.append("growing peaks (not a free decay)")
        elif r["zeta_at_bound"]:
            reasons.append(f"damping ratio at its bound ({r['zeta']:.3g})")
        if reasons:
            rejected.append({**w, "reason": "; ".join(reasons)})
        else:
            windows.append(w)
            fits.append(r)
    if not windows:
        if not spans:
            why = (
                f"no free-decay window: nowhere is the hub held (peak-to-peak below "
                f"{hold_ratio} x the link's deflection in {HOLD_WINDOW_S} s) while the link "
                f"rings above {RING_SNR:g} noise sigma for {MIN_WINDOW_S} s or more"
            )
        else:
            why = f"no free-decay window passes the quality gates ({len(rejected)} rejected: " + (
                "; ".join(f"{x['t_start']:.3f}-{x['t_end']:.3f} s {x['reason']}" for x in rejected[:5])
            ) + (" ..." if len(rejected) > 5 else "") + ")"  # fmt: skip
        raise NotIdentifiable(f"{source}: {why}", rejected=rejected)
    wn = np.array([w["omega_n"] for w in windows])
    zz = np.array([w["zeta"] for w in windows])
    best = fits[int(np.argmax([f["fit_r2"] for f in fits]))]
    ld_wn = float(np.median([f["log_decrement"]["omega_n"] for f in fits]))
    ld_z = float(np.median([f["log_decrement"]["zeta"] for f in fits]))
    z_med = float(np.median(zz))
    return {
        "omega_n": float(np.median(wn)),
        "zeta": z_med,
        "omega_n_spread": _robust_spread(wn),
        "zeta_spread": _robust_spread(zz),
        "omega_d": float(np.median(wn) * math.sqrt(1 - z_med**2)),
        "windows": windows,
        "rejected": rejected,
        "log_decrement": {
            "omega_n": ld_wn,
            "zeta": ld_z,
            "delta": float(np.median([f["log_decrement"]["delta"] for f in fits])),
            "n_peaks": int(sum(f["n_peaks"] for f in fits)),
        },  # fmt: skip
        "fit_r2": float(np.median([f["fit_r2"] for f in fits])),
        "offset": best["offset"],
        "amplitude": best["amplitude"],
        "gates": {
            "min_r2": min_r2,
            "min_peaks": min_peaks,
            "hold_ratio": hold_ratio,
            "hold_window_s": HOLD_WINDOW_S,
            "ring_snr": RING_SNR,
            "min_window_s": MIN_WINDOW_S,
        },  # fmt: skip
    }


def model_link_inertia(model: Any, k: int = 1) -> tuple[float, str]:
    """Inertia of link ``k`` about its hub from a loaded model, with how it was found.

    A model that defines ``link_inertia(k)`` (the serial ``arm``) answers itself; a
    single-link model answers for ``k = 1`` with ``effective_Js()`` (``lumped``) or
    ``m L²/3 + m_p L² + J_p`` from its values (``beam``, ``assumed-modes``).

    Raises
    ------
    DataError
        If the model gives no inertia for link ``k``.
    """
    name = getattr(model, "name", type(model).__name__)
    if hasattr(model, "link_inertia"):
        return float(model.link_inertia(k)), f"model {name}: link_inertia({k})"
    if k != 1:
        raise DataError(f"model {name!r} has one link; it gives no inertia for link {k}")
    if hasattr(model, "effective_Js"):
        return float(model.effective_Js()), f"model {name}: Js + m_p L^2 + J_p"
    v = getattr(model, "values", {}) or {}
    if "m" in v and "L" in v:
        J = (
            v["m"] * v["L"] ** 2 / 3
            + v.get("payload_mass", 0.0) * v["L"] ** 2
            + v.get("payload_inertia", 0.0)
        )
        return float(J), f"model {name}: m L^2/3 + m_p L^2 + J_p"
    raise DataError(f"model {name!r} gives no link inertia (no link_inertia, Js or m and L)")


def _link_inertia(
    meta: dict[str, Any], J_s: float | None, m: float | None, L: float | None, model: Any = None,
    k: int = 1,
) -> tuple[float | None, str]:  # fmt: skip
    if J_s is not None:
        return J_s, "option"
    if model is not None:
        return model_link_inertia(model, k)
    params = meta.get("parameters", {}) if isinstance(meta, dict) else {}
    m = m if m is not None else params.get("m")
    L = L if L is not None else params.get("L")
    if m is not None and L is not None:
        return float(m) * float(L) ** 2 / 3, "m L^2/3" + (" (meta.json)" if "m" in params else "")
    return None, "unknown"


def _closed_loop_reason(log: Any) -> str | None:
    meta = log.meta or {}
    rig = meta.get("rig_metadata") or {}
    if meta.get("experiment") == "closed-loop":
        return "meta.json records a closed-loop experiment"
    if rig.get("closed_loop"):
        return f"the profile {meta.get('profile')!r} records a closed-loop rig"
    if meta.get("controller"):
        return "the log records a controller"
    ref = log.columns.get("reference")
    if ref is not None and np.all(np.isfinite(ref)):
        return "the log has a reference column (the input was computed by a controller)"
    return None


def identify_log(
    log: Any,
    *,
    kind: str = "auto",
    J_s: float | None = None,
    m: float | None = None,
    L: float | None = None,
    link: int = 1,
    t_start: float | None = None,
    t_end: float | None = None,
    model: Any = None,
    hold_ratio: float = HOLD_RATIO,
    min_r2: float = MIN_R2,
) -> dict[str, Any]:
    """Identify from a :class:`~flexlink.rig.io.RigLog`: free vibration or a voltage test.

    ``kind`` is ``free-vibration``, ``voltage`` or ``auto`` (a voltage test for an
    open-loop log whose hub moves under a logged voltage, else free vibration). ``link``
    picks the joint of a multi-joint log; ``model`` (a loaded model) gives the link's
    inertia for K_s.

    Raises
    ------
    NotIdentifiable
        When the data do not identify what was asked (no free-decay window passes the
        gates; a closed-loop log given as a voltage test).
    """
    full = log
    log = log.joint(link) if hasattr(log, "joint") else log
    meta = log.meta or {}
    if kind == "auto":
        if meta.get("experiment") == "free-vibration" or meta.get("hub_locked"):
            kind = "free-vibration"
        elif (
            log.voltage is not None
            and np.any(np.abs(log.voltage) > 1e-9)
            and np.ptp(log.theta) > 1e-3
            and _closed_loop_reason(log) is None
        ):
            kind = "voltage"
        else:
            kind = "free-vibration"
    out: dict[str, Any] = {"log": full.source, "kind": kind, "link": link}
    if kind == "free-vibration":
        others = [v["theta"] for v in (meta.get("other_joints") or {}).values() if "theta" in v]
        r = identify_free_vibration(log.t, log.alpha, log.theta, other_hubs=others,
                                    t_start=t_start, t_end=t_end, hold_ratio=hold_ratio, min_r2=min_r2,
                                    source=full.source)  # fmt: skip
        Js, how = _link_inertia(meta, J_s, m, L, model, link)
        out.update(r)
        out["J_s"] = Js
        out["J_s_source"] = how
        out["K_s"] = stiffness(r["omega_n"], Js) if Js is not None else None
    elif kind == "voltage":
        why = _closed_loop_reason(log)
        if why is not None:
            raise NotIdentifiable(
                f"{full.source}: a voltage test needs an open-loop log, and this one is closed "
                f"loop ({why}): the voltage follows the measured state, so the motor model "
                "cannot be separated from the controller"
            )
        if log.voltage is None:
            raise NotIdentifiable(f"{full.source}: no 'applied_voltage' column: not a voltage test")
        delay = int((meta.get("parameters") or {}).get("delay_samples", 0) or 0)
        sel = np.ones(len(log.t), bool)
        if t_start is not None:
            sel &= log.t >= t_start
        if t_end is not None:
            sel &= log.t <= t_end
        out.update(motor_step(log.t[sel], log.theta[sel], log.voltage[sel], delay_samples=delay,
                              source=full.source))  # fmt: skip
        out["delay_samples"] = delay
    else:
        raise DataError(f"unknown identification kind {kind!r} (free-vibration, voltage, auto)")
    return out


def frequency_response(
    omega: np.ndarray, magnitude: np.ndarray, phase: np.ndarray, *, db: bool = False,
    degrees: bool = True, min_r2: float = MIN_R2, source: str = "table",
) -> dict[str, Any]:  # fmt: skip
    """The first resonance of a frequency-response table: ω_n and ζ.

    Fits ``H(ω) = R / (ω_n² − ω² + 2jζω_nω) + C`` (complex residue R and background C) to
    the complex response over the band around the first magnitude peak (the peak ± three
    half-power bandwidths, at least 5 points), started from the peak and the half-power
    bandwidth ζ ≈ Δω / (2 ω_n).

    Raises
    ------
    NotIdentifiable
        No peak with its half-power points inside the table, or a fit r² below ``min_r2``.
    """
    from scipy.optimize import least_squares
    from scipy.signal import find_peaks

    w = np.asarray(omega, float)
    mag = np.asarray(magnitude, float)
    ph = np.asarray(phase, float)
    if not (len(w) == len(mag) == len(ph)) or len(w) < 5:
        raise DataError(f"{source}: omega, magnitude and phase need the same length (>= 5 rows)")
    if np.any(~np.isfinite(w)) or np.any(np.diff(w) <= 0):
        raise DataError(f"{source}: column 'omega' must be finite and increasing")
    amp = 10 ** (mag / 20) if db else mag
    phr = np.radians(ph) if degrees else ph
    H = amp * np.exp(1j * phr)
    pk, _ = find_peaks(amp)
    if pk.size == 0:
        raise NotIdentifiable(f"{source}: the magnitude has no peak: no resonance in the table")
    p = int(pk[0])
    half = amp[p] / math.sqrt(2)
    lo = p
    while lo > 0 and amp[lo] > half:
        lo -= 1
    hi = p
    while hi < len(w) - 1 and amp[hi] > half:
        hi += 1
    if amp[lo] > half or amp[hi] > half:
        raise NotIdentifiable(
            f"{source}: the first peak at {w[p]:.4g} rad/s has no half-power points inside the "
            "table: not a resolved resonance"
        )
    wn0 = float(w[p])
    z0 = max((w[hi] - w[lo]) / (2 * wn0), 1e-4)
    bw = w[hi] - w[lo]
    band = (w >= wn0 - 3 * bw) & (w <= wn0 + 3 * bw)
    if band.sum() < 5:
        band = np.zeros(len(w), bool)
        band[max(0, p - 3) : p + 4] = True
    wb, Hb = w[band], H[band]
    R0 = H[p] * (2j * z0 * wn0**2)

    def res(x: np.ndarray) -> np.ndarray:
        wn, z, rr, ri, cr, ci = x
        model = (rr + 1j * ri) / (wn**2 - wb**2 + 2j * z * wn * wb) + (cr + 1j * ci)
        e = model - Hb
        return np.concatenate([e.real, e.imag])

    x0 = np.array([wn0, min(z0, 0.5), R0.real, R0.imag, 0.0, 0.0])
    fit = least_squares(res, x0, bounds=([wb[0], 1e-6, -np.inf, -np.inf, -np.inf, -np.inf],
                                         [wb[-1], 0.99, np.inf, np.inf, np.inf, np.inf]))  # fmt: skip
    wn, z = float(fit.x[0]), float(fit.x[1])
    den = float(np.sum(np.abs(Hb - Hb.mean()) ** 2))
    r2 = 1 - float(np.sum(fit.fun**2)) / den if den > 0 else math.nan
    if not (r2 >= min_r2):
        raise NotIdentifiable(
            f"{source}: the single-mode fit of the first resonance has r2 {r2:.3f} below {min_r2}"
        )
    return {"kind": "frequency-response", "omega_n": wn, "zeta": z, "r2": r2,
            "band": [float(wb[0]), float(wb[-1])], "n_points": int(band.sum()),
            "peak_omega": wn0, "half_power_zeta": float(z0)}  # fmt: skip
