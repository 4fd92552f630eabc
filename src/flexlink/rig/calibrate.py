"""Calibration checks a rig needs before its data can be trusted.

1. Encoder: with the hub at a mark, zero the count; turn the hub one full revolution in
   the positive direction (counter-clockwise seen from above) back to the mark; the count
   change gives the counts per revolution and its sign the encoder direction.
2. Strain-gauge offset: link at rest, hub still: the mean reading (volts).
3. Strain-gauge gain: hold the tip at a known deflection (a gauge block at the tip; the
   deflection angle is the tip displacement / L) and read the mean volts; the gain is
   ``alpha_known / (V - offset)`` in rad/V.

The operator's actions go through a :class:`Fixture`: :class:`OperatorFixture` prompts a
person at a real rig; :class:`VirtualFixture` performs them on a
:class:`~flexlink.rig.virtual.VirtualRig` so the procedure runs unattended.

Examples
--------
>>> from flexlink.rig.virtual import VirtualRig
>>> rig = VirtualRig(seed=0)
>>> cal, checks = calibrate(rig, VirtualFixture(rig), n_samples=200)
>>> cal.counts_per_rev, cal.encoder_sign, round(cal.sg_offset, 2), round(1 / cal.sg_gain, 1)
(4096.0, 1, 0.05, 16.5)
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import RigError
from .base import Calibration, Rig

__all__ = [
    "Fixture",
    "OperatorFixture",
    "VirtualFixture",
    "calibrate",
    "rest_offsets",
    "calibration_from_log",
]


class Fixture(ABC):
    """The operator's hands: put the rig into the states the checks need."""

    @abstractmethod
    def hub_at_mark(self) -> None:
        """Hub at the reference mark, link at rest."""
        ...

    @abstractmethod
    def hub_one_revolution(self) -> None:
        """Hub turned one full revolution in the positive direction, back at the mark."""
        ...

    @abstractmethod
    def tip_deflected(self, alpha: float) -> None:
        """Tip held at deflection ``alpha`` (rad)."""
        ...

    def release(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Link released, hub free (nothing to do unless the fixture holds the link)."""


class OperatorFixture(Fixture):
    """Prompts a person (``ask`` defaults to :func:`input`)."""

    def __init__(self, ask: Callable[[str], str] = input):
        self.ask = ask

    def hub_at_mark(self) -> None:
        self.ask("Motor off. Put the hub at its reference mark, link at rest; press Enter. ")

    def hub_one_revolution(self) -> None:
        self.ask("Turn the hub one full revolution counter-clockwise (seen from above) "
                 "back to the mark; press Enter. ")  # fmt: skip

    def tip_deflected(self, alpha: float) -> None:
        self.ask(f"Hold the tip at a deflection of {math.degrees(alpha):.2f} deg "
                 "(gauge block); press Enter. ")  # fmt: skip

    def release(self) -> None:
        self.ask("Release the link; press Enter. ")


class VirtualFixture(Fixture):
    """Performs the operator's actions on a :class:`~flexlink.rig.virtual.VirtualRig`."""

    def __init__(self, rig: Any):
        if not hasattr(rig, "plant"):
            raise RigError("VirtualFixture needs a VirtualRig")
        self.rig = rig

    def _set(self, theta: float, alpha: float) -> None:
        pl = self.rig.plant
        pl.reset(0.0)
        if alpha:
            f = np.zeros(pl.nq - 1)
            f[-2] = 1.0
            w = np.linalg.solve(pl.K[1:, 1:], f)
            pl.x[1 : pl.nq] = w * (alpha * pl.p.L / w[-2])
        pl.x[0] = theta

    def hub_at_mark(self) -> None:
        self._set(0.0, 0.0)

    def hub_one_revolution(self) -> None:
        self._set(2 * math.pi, 0.0)

    def tip_deflected(self, alpha: float) -> None:
        self._set(0.0, alpha)

    def release(self) -> None:
        self._set(0.0, 0.0)


def _mean_reading(rig: Rig, n: int) -> tuple[float, float, float]:
    counts, volts = [], []
    for _ in range(n):
        r = rig.read()
        counts.append(r.encoder_counts)
        volts.append(r.sg_volts)
        if rig.paced:
            time.sleep(rig.dt)
    v = np.asarray(volts)
    return float(np.median(counts)), float(v.mean()), float(v.std())


def calibrate(
    rig: Rig,
    fixture: Fixture,
    *,
    known_deflection_deg: float = 5.0,
    n_samples: int = 1000,
    nominal_counts_per_rev: float | None = 4096.0,
    counts_tolerance: float = 0.01,
) -> tuple[Calibration, dict[str, Any]]:
    """Run the encoder and strain-gauge checks; return the calibration and a check report.

    Parameters
    ----------
    known_deflection_deg : float
        The tip deflection of the gain check (degrees).
    n_samples : int
        Readings averaged per check.
    nominal_counts_per_rev : float or None
        The encoder's data-sheet resolution; a measured value off by more than
        ``counts_tolerance`` (relative) fails the check (the count is still reported).

    Raises
    ------
    RigError
        If the encoder does not count, or the strain gauge does not respond.
    """
    rig.write(0.0)
    fixture.hub_at_mark()
    c0, v0, s0 = _mean_reading(rig, n_samples)
    fixture.hub_one_revolution()
    c1, _, _ = _mean_reading(rig, max(10, n_samples // 10))
    dc = c1 - c0
    if dc == 0:
        raise RigError("encoder check: the count did not change over one revolution (wiring?)")
    sign = 1 if dc > 0 else -1
    cpr = float(abs(dc))
    fixture.hub_at_mark()
    offset = v0
    alpha_k = math.radians(known_deflection_deg)
    fixture.tip_deflected(alpha_k)
    _, vk, sk = _mean_reading(rig, n_samples)
    fixture.release()
    dv = vk - offset
    if abs(dv) < 10 * max(s0, 1e-9) / math.sqrt(n_samples):
        raise RigError(
            f"strain-gauge check: reading did not change with a {known_deflection_deg} deg tip "
            f"deflection ({vk:.4g} V vs {offset:.4g} V at rest)"
        )
    gain = alpha_k / dv
    cal = Calibration(counts_per_rev=cpr, encoder_sign=sign, sg_offset=offset, sg_gain=gain)
    ok_counts = (
        nominal_counts_per_rev is None
        or abs(cpr - nominal_counts_per_rev) <= counts_tolerance * nominal_counts_per_rev
    )
    checks = {
        "encoder": {
            "counts_per_rev": cpr,
            "direction": sign,
            "nominal": nominal_counts_per_rev,
            "ok": bool(ok_counts),
        },  # fmt: skip
        "strain_gauge_offset": {"volts": offset, "noise_std_volts": s0, "n": n_samples},
        "strain_gauge_gain": {
            "rad_per_volt": gain,
            "volts_per_rad": 1 / gain,
            "known_deflection_deg": known_deflection_deg,
            "volts": vk,
        },  # fmt: skip
    }
    return cal, checks


def rest_offsets(
    log: Any, *, window_s: float = 0.2, still_rad: float = math.radians(0.05)
) -> dict[str, Any]:
    """Strain-gauge zero from a recorded log: the mean deflection where nothing moves.

    The rest span is the longest run of samples (at least ``window_s``) in which every hub
    and every deflection stays within ``still_rad`` or 8 noise σ, whichever is larger (peak
    to peak over a sliding ``window_s``). Returns ``t_start``, ``t_end`` and, per deflection column, its mean
    there (rad): the offset to subtract.

    Raises
    ------
    DataError
        If the log has no such span.
    """
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    from ..errors import DataError

    t = log.t
    w = max(3, int(round(window_s / log.dt)))
    cols = [c for c in log.columns if c.split("_")[0] in ("theta", "alpha")]
    still = np.ones(len(t), bool)
    for c in cols:
        v = log.columns[c]
        d = np.diff(v)
        noise = 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2)
        lim = max(still_rad, 8 * noise)  # a noisy gauge: 8 sigma peak to peak
        still &= (maximum_filter1d(v, w) - minimum_filter1d(v, w)) <= lim
    edges = np.flatnonzero(np.diff(np.r_[0, still.astype(np.int8), 0]))
    spans = [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]
    spans = [s for s in spans if s[1] - s[0] >= w]
    if not spans:
        raise DataError(
            f"{log.source}: no rest span: hubs and links never stay within "
            f"{math.degrees(still_rad):.3g} deg for {window_s} s; record a few seconds at rest"
        )
    a, b = max(spans, key=lambda s: s[1] - s[0])
    offs = {c: float(np.mean(log.columns[c][a:b])) for c in cols if c.startswith("alpha")}
    return {"t_start": float(t[a]), "t_end": float(t[b - 1]), "alpha_offset_rad": offs}


def calibration_from_log(log: Any, base: Calibration | None = None) -> tuple[Calibration, dict]:
    """A calibration whose strain-gauge offset zeroes the log's deflection at rest.

    With ``base`` (the calibration the log was imported with), the offset in volts becomes
    ``base.sg_offset + offset_rad / base.sg_gain``; counts per revolution, direction and gain
    are kept (a recorded log cannot check them).
    """
    from ..errors import DataError

    base = base or Calibration()
    r = rest_offsets(log)
    offs = r["alpha_offset_rad"]
    if not offs:
        raise DataError(f"{log.source}: no deflection column (alpha) to calibrate")
    key = "alpha" if "alpha" in offs else sorted(offs)[0]
    info = getattr(getattr(log, "mapping", None), "info", {}).get(key)
    raw = ("sg_volts" in log.columns) or (info is not None and info.unit == "V")
    sg_offset = base.sg_offset + offs[key] / base.sg_gain if raw else base.sg_offset
    cal = Calibration(counts_per_rev=base.counts_per_rev, encoder_sign=base.encoder_sign,
                      sg_offset=sg_offset, sg_gain=base.sg_gain)  # fmt: skip
    note = ("sg_offset corrected from the gauge volts" if raw else
            f"{key} was recorded in rad, not volts: sg_offset kept; subtract the offsets")  # fmt: skip
    return cal, {"rest": r, "from_column": key, "base": base.to_dict(), "note": note}
