"""The emulated rig: :class:`VirtualRig` implements :class:`~flexlink.rig.base.Rig` on the
nonlinear plant of :mod:`flexlink.rig.plant`, with the sensors of the thesis's rig.

Sensors: an optical encoder of ``counts_per_rev`` counts per revolution on the hub
(quantised by ``floor``), a strain gauge at the clamp reading
``alpha / sg_gain + sg_offset + noise`` volts and saturating at ``±sg_range``, and an
optional tachometer (``tach_gain`` V per rad/s of motor speed; 0 = none). The actuator
path is delayed by ``delay_samples`` control periods and saturated by the amplifier at
``±V_amp``. All randomness comes from one seed.

Examples
--------
>>> rig = VirtualRig(seed=1)
>>> res = rig.run(lambda t, th, al, r: 1.0, t_end=0.1)
>>> res.trip is None, res.n_samples
(True, 101)
"""

from __future__ import annotations

import collections
import math
from typing import Any

import numpy as np

from .base import Calibration, Rig, SafetyLimits, SensorReading
from .plant import Plant, RigParameters

__all__ = ["VirtualRig"]


class VirtualRig(Rig):
    """An emulated rig on a simulated clock (or paced to real time).

    Parameters
    ----------
    params : RigParameters, optional
        Physical and sensor values (defaults: the consistent rig, docs/rig.md).
    seed : int
        Seed of every random draw (strain-gauge noise).
    paced : bool
        Wait for real time between samples (default: run as fast as possible).
    hub_locked : bool
        Hold the hub at zero (free-vibration test).
    alpha0 : float
        Initial tip deflection (rad), released at t = 0 (with ``hub_locked``).
    rate_hz, limits, calibration
        As for :class:`~flexlink.rig.base.Rig`.
    """

    name = "virtual"

    def __init__(
        self,
        params: RigParameters | None = None,
        *,
        seed: int = 0,
        paced: bool = False,
        hub_locked: bool = False,
        alpha0: float = 0.0,
        rate_hz: float = 1000.0,
        limits: SafetyLimits | None = None,
        calibration: Calibration | None = None,
    ):
        super().__init__(rate_hz=rate_hz, limits=limits, calibration=calibration)
        self.params = params or RigParameters()
        self.params.validate()
        self.seed = int(seed)
        self._paced = bool(paced)
        self.hub_locked = bool(hub_locked)
        self.alpha0 = float(alpha0)
        self.plant = Plant(self.params, self.dt, hub_locked=self.hub_locked)
        self._rng = np.random.default_rng(self.seed)
        self._queue: collections.deque[float] = collections.deque()
        self._volts = 0.0
        self.open()

    @property
    def paced(self) -> bool:
        return self._paced

    def open(self) -> None:
        """Reset the plant to rest (or to the released deflection) and the RNG to the seed."""
        self.plant.reset(self.alpha0 if self.hub_locked else 0.0)
        self._rng = np.random.default_rng(self.seed)
        self._queue = collections.deque([0.0] * self.params.delay_samples)
        self._volts = 0.0

    def close(self) -> None:
        self._volts = 0.0

    def read(self) -> SensorReading:
        p = self.params
        pl = self.plant
        counts = math.floor(p.encoder_sign * pl.theta * p.counts_per_rev / (2 * math.pi) + 1e-9)
        v = pl.alpha / p.sg_gain + p.sg_offset
        if p.sg_noise > 0:
            v += p.sg_noise * float(self._rng.standard_normal())
        v = min(max(v, -p.sg_range), p.sg_range)
        tach = p.tach_gain * pl.theta_dot * p.Kg if p.tach_gain > 0 else None
        return SensorReading(int(counts), float(v), tach)

    def write(self, volts: float) -> None:
        self._volts = float(volts)

    def wait_next_sample(self, k: int) -> float:
        """Advance the plant one period with the (delayed) voltage; pace if asked."""
        if self.params.delay_samples:
            self._queue.append(self._volts)
            v = self._queue.popleft()
        else:
            v = self._volts
        self.plant.step(v)
        return super().wait_next_sample(k) if self._paced else 0.0

    # -- truth, for tests and documentation ---------------------------------------------
    def truth(self) -> dict[str, Any]:
        """The emulator's true values (what identification and calibration should recover)."""
        p = self.params
        w = float(self.plant.clamped_frequencies()[0]) if self.hub_locked else None
        return {
            "omega_clamped_fe": w,
            "omega_clamped_theory": p.clamped_frequency_theory(),
            "zeta": p.zeta,
            "J_s": p.m * p.L**2 / 3,
            "K_s": p.m * p.L**2 / 3 * p.clamped_frequency_theory() ** 2,
            "sg_offset": p.sg_offset,
            "sg_gain": p.sg_gain,
            "counts_per_rev": p.counts_per_rev,
            "encoder_sign": p.encoder_sign,
            **p.motor_truth(),
        }

    def metadata(self) -> dict[str, Any]:
        d = super().metadata()
        d.update(
            {
                "emulated": True,
                "seed": self.seed,
                "paced": self._paced,
                "hub_locked": self.hub_locked,
                "alpha0": self.alpha0,
                "parameters": self.params.to_dict(),
                "plant": "flexlink.rig.plant (finite-element Euler-Bernoulli link on a geared hub)",
            }
        )
        return d
