"""Rig backends and the factory the CLI uses.

A real data-acquisition card is one :class:`~flexlink.rig.base.Rig` subclass with four
methods. :class:`NIDAQRig` is the worked skeleton for National Instruments cards through
the ``nidaqmx`` package (an angular-encoder counter channel, one analog input for the
strain gauge, one analog output to the amplifier). It has not been run against hardware
here (no card and no ``nidaqmx`` in this environment): without the vendor library it
raises :class:`~flexlink.errors.RigError` at construction, it never pretends to run.

Examples
--------
>>> try:
...     NIDAQRig(device="Dev1")
... except RigError as exc:
...     print(str(exc)[:40])
NIDAQRig needs the vendor library 'nidaq
"""

from __future__ import annotations

import importlib
from typing import Any

from ..errors import RigError
from .base import Calibration, Rig, SafetyLimits, SensorReading

__all__ = ["NIDAQRig", "make_rig", "RIG_KINDS"]

#: --rig choices
RIG_KINDS = ("virtual", "nidaq")


class NIDAQRig(Rig):
    """Skeleton backend for an NI card through ``nidaqmx`` (untested: no hardware here).

    Parameters
    ----------
    device : str
        NI-MAX device name, e.g. ``"Dev1"``.
    encoder_counter, sg_channel, motor_channel : str
        Physical channels (counter, analog in, analog out).
    """

    name = "nidaq"

    def __init__(
        self,
        device: str = "Dev1",
        *,
        encoder_counter: str = "ctr0",
        sg_channel: str = "ai0",
        motor_channel: str = "ao0",
        rate_hz: float = 1000.0,
        limits: SafetyLimits | None = None,
        calibration: Calibration | None = None,
    ):
        super().__init__(rate_hz=rate_hz, limits=limits, calibration=calibration)
        try:
            self._nidaqmx = importlib.import_module("nidaqmx")
        except ImportError as exc:
            raise RigError(
                "NIDAQRig needs the vendor library 'nidaqmx' (pip install nidaqmx, plus NI-DAQmx "
                "drivers); it is not installed. Use --rig virtual to run on the emulated rig."
            ) from exc
        self.device = device
        self.channels = (encoder_counter, sg_channel, motor_channel)
        self._tasks: list[Any] = []

    def open(self) -> None:
        ni = self._nidaqmx
        enc, sg, mot = self.channels
        try:
            self._ci = ni.Task()
            self._ci.ci_channels.add_ci_ang_encoder_chan(
                f"{self.device}/{enc}", pulses_per_rev=int(self.calibration.counts_per_rev // 4)
            )
            self._ai = ni.Task()
            self._ai.ai_channels.add_ai_voltage_chan(f"{self.device}/{sg}", min_val=-5, max_val=5)
            self._ao = ni.Task()
            self._ao.ao_channels.add_ao_voltage_chan(
                f"{self.device}/{mot}", min_val=-10, max_val=10
            )
            self._tasks = [self._ci, self._ai, self._ao]
            for task in self._tasks:
                task.start()
            self._ao.write(0.0)
        except Exception as exc:  # the driver raises DaqError and OSError subclasses
            self.close()
            raise RigError(f"NIDAQRig {self.device}: cannot open the channels: {exc}") from exc

    def close(self) -> None:
        for task in self._tasks:
            try:
                if task is getattr(self, "_ao", None):
                    task.write(0.0)
                task.stop()
                task.close()
            except Exception:  # noqa: BLE001 - closing must not raise; 0 V was attempted first
                pass
        self._tasks = []

    def read(self) -> SensorReading:
        # the counter task reads degrees; convert back to counts of the calibration
        deg = float(self._ci.read())
        counts = int(round(deg / 360.0 * self.calibration.counts_per_rev))
        return SensorReading(counts, float(self._ai.read()))

    def write(self, volts: float) -> None:
        self._ao.write(float(volts))


def make_rig(
    kind: str,
    *,
    overrides: dict[str, Any] | None = None,
    seed: int = 0,
    paced: bool = False,
    hub_locked: bool = False,
    alpha0: float = 0.0,
    limits: SafetyLimits | None = None,
    calibration: Calibration | None = None,
    rate_hz: float = 1000.0,
) -> Rig:
    """Build the rig ``kind`` (``virtual`` or ``nidaq``)."""
    if kind == "virtual":
        from .plant import RigParameters
        from .virtual import VirtualRig

        return VirtualRig(
            RigParameters.from_overrides(overrides), seed=seed, paced=paced,
            hub_locked=hub_locked, alpha0=alpha0, limits=limits, calibration=calibration,
            rate_hz=rate_hz,
        )  # fmt: skip
    if kind == "nidaq":
        if hub_locked or alpha0:
            raise RigError("the free-vibration test on a real rig needs the hub held by a stiff "
                           "servo loop; release the link by hand and log with --voltage-step 0")  # fmt: skip
        dev = (overrides or {}).get("device", "Dev1")
        return NIDAQRig(str(dev), limits=limits, calibration=calibration, rate_hz=rate_hz)
    raise RigError(f"unknown rig {kind!r}; choose one of {', '.join(RIG_KINDS)}")
