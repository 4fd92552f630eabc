"""Identification from rig logs: the link's natural frequency and damping (free vibration),
the equivalent stiffness K_s = J_s ω² (Eq. 3.28), and motor/friction parameters (voltage
step or pulse).

Free vibration (hub held, link released): the logarithmic decrement of successive peaks
gives ζ = δ / sqrt(4π² + δ²) and the peak spacing the damped frequency ω_d; a
least-squares fit of ``A e^{-ζ ω_n t} cos(ω_d t + φ) + c`` (scipy ``least_squares``,
started from the decrement estimates) refines both. ``omega_n`` is the undamped
frequency ω_d / sqrt(1 − ζ²).

Motor (open-loop voltage): the rigid-body model ``τ_m θ̈ + θ̇ = K_v (V − V_c sgn θ̇)``
(viscous + back-emf damping, Coulomb friction as an equivalent voltage ``V_c``, with
sticking) is simulated on the logged voltage and fitted to the logged hub angle. With a
single voltage level ``K_v`` and ``V_c`` cannot be separated: the fit then reports
``K_v_eff = K_v (1 − V_c / V)`` and leaves ``V_c`` as None; a pulse (the voltage returns
to 0 and the hub coasts to rest) identifies all three.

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

from ..errors import DataError

__all__ = ["free_vibration", "motor_step", "stiffness", "identify_log"]


def free_vibration(
    t: np.ndarray, y: np.ndarray, *, min_peak_snr: float = 10.0, source: str = "log"
) -> dict[str, Any]:
    """ω_n and ζ of a decaying oscillation ``y(t)`` (log decrement and least squares).

    Parameters
    ----------
    min_peak_snr : float
        Peaks used for the decrement must exceed this many noise standard deviations
        (noise estimated from the last 10 % of the record's sample-to-sample differences).

    Raises
    ------
    DataError
        If fewer than three peaks stand above the noise.
    """
    from scipy.optimize import least_squares
    from scipy.signal import find_peaks

    t = np.asarray(t, float) - float(t[0])
    y = np.asarray(y, float)
    tail = y[int(0.9 * len(y)) :]
    c0 = float(np.mean(tail))
    x = y - c0
    noise = float(np.std(np.diff(tail)) / math.sqrt(2)) if len(tail) > 2 else 0.0
    # period guess from the FFT
    dt = float(np.median(np.diff(t)))
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    freqs = np.fft.rfftfreq(len(x), dt) * 2 * math.pi
    spec[0] = 0.0
    w_guess = float(freqs[int(np.argmax(spec))])
    if w_guess <= 0:
        raise DataError(f"{source}: no oscillation found in the tip-deflection signal")
    dist = max(1, int(0.6 * (2 * math.pi / w_guess) / dt))
    amp = np.abs(x)
    peaks, _ = find_peaks(amp, distance=dist // 2 or 1)
    peaks = peaks[amp[peaks] > max(min_peak_snr * noise, 1e-12)]
    pos = [p for p in peaks if x[p] > 0]
    if len(pos) < 3:
        raise DataError(
            f"{source}: column 'alpha': fewer than 3 oscillation peaks above the noise; "
            "not a free-vibration log?"
        )
    pos = np.asarray(pos)
    n = len(pos) - 1
    delta = math.log(x[pos[0]] / x[pos[-1]]) / n
    zeta_ld = delta / math.sqrt(4 * math.pi**2 + delta**2)
    wd_ld = 2 * math.pi / float(np.mean(np.diff(t[pos])))
    wn_ld = wd_ld / math.sqrt(1 - zeta_ld**2)
    # least squares on the record from the first positive peak on
    i0 = int(pos[0])
    tt, yy = t[i0:] - t[i0], y[i0:]

    def model(p: np.ndarray) -> np.ndarray:
        a, z, w, ph, c = p
        return a * np.exp(-z * w * tt) * np.cos(w * math.sqrt(max(1 - z * z, 1e-12)) * tt + ph) + c

    p0 = np.array([x[i0], zeta_ld, wn_ld, 0.0, c0])
    fit = least_squares(lambda p: model(p) - yy, p0, x_scale="jac",
                        bounds=([-np.inf, 0, 0, -np.pi, -np.inf], [np.inf, 0.99, np.inf, np.pi, np.inf]))  # fmt: skip  # noqa: E501
    a, z, w, ph, c = fit.x
    resid = fit.fun
    r2 = 1 - float(np.sum(resid**2) / np.sum((yy - yy.mean()) ** 2))
    return {
        "omega_n": float(w),
        "zeta": float(z),
        "omega_d": float(w * math.sqrt(1 - z * z)),
        "log_decrement": {"omega_n": wn_ld, "zeta": zeta_ld, "delta": delta, "n_peaks": len(pos)},
        "fit_r2": r2,
        "offset": float(c),
        "amplitude": float(a),
    }


def stiffness(omega_n: float, J_s: float) -> float:
    """Equivalent link stiffness ``K_s = J_s ω_n²`` (Eq. 3.28; for the held-hub test)."""
    return float(J_s * omega_n**2)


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


def _link_inertia(
    meta: dict[str, Any], J_s: float | None, m: float | None, L: float | None
) -> tuple[float | None, str]:  # noqa: E501
    if J_s is not None:
        return J_s, "option"
    params = meta.get("parameters", {}) if isinstance(meta, dict) else {}
    m = m if m is not None else params.get("m")
    L = L if L is not None else params.get("L")
    if m is not None and L is not None:
        return float(m) * float(L) ** 2 / 3, "m L^2/3" + (" (meta.json)" if "m" in params else "")
    return None, "unknown"


def identify_log(
    log: Any,
    *,
    kind: str = "auto",
    J_s: float | None = None,
    m: float | None = None,
    L: float | None = None,
) -> dict[str, Any]:
    """Identify from a :class:`~flexlink.rig.io.RigLog`: free vibration or a voltage test.

    ``kind`` is ``free-vibration``, ``voltage`` or ``auto`` (free vibration when the hub
    does not move, as in the held-hub test, or when ``meta.json`` says so).
    """
    meta = log.meta or {}
    if kind == "auto":
        if meta.get("experiment") == "free-vibration" or meta.get("hub_locked"):
            kind = "free-vibration"
        elif (
            log.voltage is not None
            and np.any(np.abs(log.voltage) > 1e-9)
            and np.ptp(log.theta) > 1e-3
        ):
            kind = "voltage"
        else:
            kind = "free-vibration"
    out: dict[str, Any] = {"log": log.source, "kind": kind}
    if kind == "free-vibration":
        r = free_vibration(log.t, log.alpha, source=log.source)
        Js, how = _link_inertia(meta, J_s, m, L)
        out.update(r)
        out["J_s"] = Js
        out["J_s_source"] = how
        out["K_s"] = stiffness(r["omega_n"], Js) if Js is not None else None
    elif kind == "voltage":
        if log.voltage is None:
            raise DataError(f"{log.source}: missing column 'applied_voltage' for a voltage test")
        delay = int((meta.get("parameters") or {}).get("delay_samples", 0) or 0)
        out.update(motor_step(log.t, log.theta, log.voltage, delay_samples=delay,
                              source=log.source))  # fmt: skip
        out["delay_samples"] = delay
    else:
        raise DataError(f"unknown identification kind {kind!r} (free-vibration, voltage, auto)")
    return out
