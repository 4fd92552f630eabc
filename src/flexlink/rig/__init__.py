"""Rigs: the :class:`Rig` interface, the emulated :class:`VirtualRig`, logs, identification,
calibration and model-against-experiment comparison (docs/rig.md).

Software limits in the loop do not replace a hardware emergency stop.
"""

from __future__ import annotations

from .base import (
    LOG_COLUMNS,
    Calibration,
    CsvLogger,
    Rig,
    RunResult,
    SafetyLimits,
    SensorReading,
    Trip,
)
from .plant import RigParameters
from .virtual import VirtualRig

__all__ = [
    "Rig",
    "VirtualRig",
    "RigParameters",
    "SafetyLimits",
    "Calibration",
    "SensorReading",
    "Trip",
    "RunResult",
    "CsvLogger",
    "LOG_COLUMNS",
]
