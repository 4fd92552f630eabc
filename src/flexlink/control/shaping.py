"""Input shaping of the reference: ZV, ZVD and EI shapers (Singer & Seering; Singhose).

A shaper is a train of impulses ``Σ Aᵢ δ(t - tᵢ)`` with ``Σ Aᵢ = 1``; convolving the
reference with it cancels the residual vibration of a mode of natural frequency
``ω_n`` and damping ratio ``ζ``. With ``K = exp(-ζπ/√(1-ζ²))`` and the half damped
period ``T = π / (ω_n √(1-ζ²))``:

- ZV:  ``A = [1, K] / (1 + K)``, ``t = [0, T]``;
- ZVD: ``A = [1, 2K, K²] / (1 + K)²``, ``t = [0, T, 2T]``;
- EI (tolerable vibration ``V``, default 5 %): ``A = [(1+V)/4, (1-V)/2 · K, (1+V)/4 · K²]``
  normalised, ``t = [0, T, 2T]``. This is exact for ``ζ = 0`` (Singhose et al. 1994)
  and the usual damped extension otherwise (the residual at ``ω_n`` is then ``V``
  up to ``O(ζ)``).

Shaping is applied to the reference, so it works with any controller: the shaped
step reference is a staircase of steps.

Examples
--------
>>> s = zv(10.0, 0.0)
>>> s.amplitudes.tolist(), [round(float(t), 6) for t in s.times]
([0.5, 0.5], [0.0, 0.314159])
>>> round(residual_vibration(s, 10.0, 0.0), 12)
0.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import DesignError

__all__ = ["Shaper", "zv", "zvd", "ei", "make_shaper", "residual_vibration"]


@dataclass(frozen=True)
class Shaper:
    """An impulse-train input shaper.

    Attributes
    ----------
    amplitudes : ndarray
        Impulse amplitudes (sum 1).
    times : ndarray
        Impulse times in s (first 0).
    kind : str
        ``"zv"``, ``"zvd"`` or ``"ei"``.
    omega_n, zeta : float
        The mode it was designed for.
    """

    amplitudes: np.ndarray
    times: np.ndarray
    kind: str = "custom"
    omega_n: float = float("nan")
    zeta: float = float("nan")

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def shape(self, t: Any, r: Any) -> np.ndarray:
        """Shape a reference given as a callable ``r(t)`` (vectorised), at times ``t``."""
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        for a, ti in zip(self.amplitudes, self.times, strict=True):
            tau = t - ti
            out = out + a * np.where(tau >= 0, np.asarray(r(np.maximum(tau, 0.0))), 0.0)
        return out

    def step(self, amplitude: float, t: Any, *, t0: float = 0.0) -> np.ndarray:
        """The shaped step of height ``amplitude`` at ``t0``, sampled at ``t`` (a staircase)."""
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        for a, ti in zip(self.amplitudes, self.times, strict=True):
            out = out + a * amplitude * (t >= t0 + ti - 1e-12)
        return out

    def as_signal(self, amplitude: float, *, t0: float = 0.0) -> Any:
        """The shaped step as a :mod:`flexlink.sim.signals` signal (a sum of ``Step``)."""
        from ..sim.signals import Step

        sig = None
        for a, ti in zip(self.amplitudes, self.times, strict=True):
            s = Step(float(a * amplitude), t0=float(t0 + ti))
            sig = s if sig is None else sig + s
        return sig

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "amplitudes": self.amplitudes.tolist(),
            "times": self.times.tolist(),
            "omega_n": self.omega_n,
            "zeta": self.zeta,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Shaper:
        return cls(
            np.asarray(d["amplitudes"], float),
            np.asarray(d["times"], float),
            str(d.get("kind", "custom")),
            float(d.get("omega_n", float("nan"))),
            float(d.get("zeta", float("nan"))),
        )


def _check(omega_n: float, zeta: float) -> tuple[float, float]:
    if not (math.isfinite(omega_n) and omega_n > 0):
        raise DesignError(f"shaper: omega_n must be positive and finite, got {omega_n}")
    if not (math.isfinite(zeta) and 0 <= zeta < 1):
        raise DesignError(f"shaper: zeta must be in [0, 1), got {zeta}")
    K = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    T = math.pi / (omega_n * math.sqrt(1 - zeta**2))
    return K, T


def zv(omega_n: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration shaper (two impulses)."""
    K, T = _check(omega_n, zeta)
    A = np.array([1.0, K]) / (1 + K)
    return Shaper(A, np.array([0.0, T]), "zv", omega_n, zeta)


def zvd(omega_n: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration-and-derivative shaper (three impulses; robust to ω_n errors)."""
    K, T = _check(omega_n, zeta)
    A = np.array([1.0, 2 * K, K * K]) / (1 + K) ** 2
    return Shaper(A, np.array([0.0, T, 2 * T]), "zvd", omega_n, zeta)


def ei(omega_n: float, zeta: float = 0.0, *, V: float = 0.05) -> Shaper:
    """Extra-insensitive shaper allowing residual vibration ``V`` at ``ω_n`` (default 5 %)."""
    if not 0 < V < 1:
        raise DesignError(f"shaper: EI tolerance V must be in (0, 1), got {V}")
    K, T = _check(omega_n, zeta)
    A = np.array([(1 + V) / 4, (1 - V) / 2 * K, (1 + V) / 4 * K * K])
    return Shaper(A / A.sum(), np.array([0.0, T, 2 * T]), "ei", omega_n, zeta)


def make_shaper(kind: str, omega_n: float, zeta: float = 0.0, **kw: float) -> Shaper:
    """``zv``, ``zvd`` or ``ei`` by name."""
    k = kind.lower()
    if k == "zv":
        return zv(omega_n, zeta)
    if k == "zvd":
        return zvd(omega_n, zeta)
    if k == "ei":
        return ei(omega_n, zeta, **kw)
    raise DesignError(f"unknown shaper {kind!r}; choose zv, zvd or ei")


def residual_vibration(shaper: Shaper, omega_n: float, zeta: float = 0.0) -> float:
    """Residual vibration ratio of ``shaper`` on a mode (ω_n, ζ) (1 = unshaped step).

    ``V = e^{-ζω t_N} |Σ Aᵢ e^{ζω tᵢ} e^{i ω_d tᵢ}|`` (Singer & Seering 1990).
    """
    wd = omega_n * math.sqrt(1 - zeta**2)
    tN = shaper.times[-1]
    s = np.sum(
        shaper.amplitudes * np.exp(zeta * omega_n * shaper.times) * np.exp(1j * wd * shaper.times)
    )
    return float(math.exp(-zeta * omega_n * tN) * abs(s))
