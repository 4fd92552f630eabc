"""The options of one step experiment, in SI units, as one small frozen object.

:class:`StepOptions` replaces the clump of keyword arguments (target, horizon,
grid, delay, actuator limit, sample rate) that used to travel through every
closed-loop, batch, Monte Carlo and design signature. Degrees appear only at the
edges (CLI options, plots, reports): convert there with :meth:`StepOptions.from_deg`.

Examples
--------
>>> import math
>>> o = StepOptions.from_deg(80.0, t_end=5.0)
>>> round(math.degrees(o.target), 6), o.dt, o.vmax
(80.0, 0.001, None)
>>> o.replace(vmax=10.0).vmax
10.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from ..errors import FlexlinkError

__all__ = ["StepOptions", "OptionsError"]


class OptionsError(FlexlinkError, ValueError):
    """A step option is out of range (names the option)."""


@dataclass(frozen=True)
class StepOptions:
    """One step experiment.

    Parameters
    ----------
    target : float
        Step size of the reference, rad (a dict of references per output for MIMO
        loops is given to the simulator separately).
    t_end : float, default 5.0
        Horizon, s.
    dt : float, default 1e-3
        Simulation grid, s.
    delay : float, default 0.0
        Transport delay between controller and plant, s (whole steps of ``dt``).
    vmax : float or None
        Actuator limit (|u| ≤ vmax, in the plant input's unit: V, A or N m).
    sample_rate : float or None
        Controller rate, Hz (``None``: continuous controller).
    """

    target: float = math.radians(80.0)
    t_end: float = 5.0
    dt: float = 1e-3
    delay: float = 0.0
    vmax: float | None = None
    sample_rate: float | None = None

    def __post_init__(self) -> None:
        def positive(name: str, v: Any, allow_none: bool = False, allow_zero: bool = False):
            if v is None and allow_none:
                return
            ok = (
                isinstance(v, int | float)
                and math.isfinite(v)
                and (v > 0 or (allow_zero and v == 0))
            )
            if not ok:
                raise OptionsError(f"step option {name} must be a finite number > 0, got {v!r}")

        if not (isinstance(self.target, int | float) and math.isfinite(self.target)):
            raise OptionsError(f"step option target must be a finite number, got {self.target!r}")
        positive("t_end", self.t_end)
        positive("dt", self.dt)
        positive("delay", self.delay, allow_zero=True)
        positive("vmax", self.vmax, allow_none=True)
        positive("sample_rate", self.sample_rate, allow_none=True)
        if self.dt > self.t_end:
            raise OptionsError(f"step option dt = {self.dt} s exceeds t_end = {self.t_end} s")

    @classmethod
    def from_deg(cls, target_deg: float, **kw: Any) -> StepOptions:
        """Build from a target in degrees (the CLI and report edge)."""
        return cls(target=math.radians(float(target_deg)), **kw)

    @property
    def target_deg(self) -> float:
        """The target in degrees (for the edges only)."""
        return math.degrees(self.target)

    def replace(self, **kw: Any) -> StepOptions:
        """A copy with some options changed."""
        return replace(self, **kw)
