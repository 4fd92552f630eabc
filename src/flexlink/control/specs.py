"""Time-domain specifications (Table 5.1) and a pass/fail table with margins.

Examples
--------
>>> s = Specs()
>>> t = s.check({"settling_time": 0.8, "overshoot_pct": 1.0, "steady_state_error_pct": 0.0,
...              "max_deflection_deg": -12.6, "peak_voltage": 17.1})
>>> t.passed
False
>>> [r.name for r in t.rows if not r.passed]
['max_deflection_deg', 'peak_voltage']
>>> round(t["settling_time"].margin, 3)
0.2
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from ..errors import DesignError

__all__ = ["Specs", "SpecRow", "SpecTable", "SPEC_UNITS"]

#: unit of each specification (for tables)
SPEC_UNITS: dict[str, str] = {
    "settling_time": "s",
    "overshoot_pct": "%",
    "steady_state_error_pct": "%",
    "max_deflection_deg": "deg",
    "peak_voltage": "V",
}


@dataclass(frozen=True)
class Specs:
    """Upper limits on step-response metrics; defaults are the thesis's Table 5.1.

    Every limit applies to the magnitude of the metric (deflection is signed in the
    metrics, voltage is a peak magnitude). ``None`` disables a limit.

    Parameters
    ----------
    settling_time : float or None, default 1.0
        Settling time (2 % band), s.
    overshoot_pct : float or None, default 3.0
        Percent overshoot.
    steady_state_error_pct : float or None, default 3.0
        Steady-state error, % of the target.
    max_deflection_deg : float or None, default 10.0
        Largest |tip deflection|, degrees.
    peak_voltage : float or None, default 10.0
        Largest |motor voltage|, V.
    """

    settling_time: float | None = 1.0
    overshoot_pct: float | None = 3.0
    steady_state_error_pct: float | None = 3.0
    max_deflection_deg: float | None = 10.0
    peak_voltage: float | None = 10.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise DesignError(f"spec {f.name!r} must be a finite number, got {v!r}")
            if v <= 0:
                raise DesignError(f"spec {f.name!r} must be positive, got {v!r}")

    def limits(self) -> dict[str, float]:
        """The active limits by metric name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name)}

    def tightened(self, margin: float) -> Specs:
        """Every limit multiplied by ``1 - margin`` (``margin=0.05``: 5 % inside)."""
        if not 0 <= margin < 1:
            raise DesignError(f"margin must be in [0, 1), got {margin}")
        return replace(self, **{k: v * (1 - margin) for k, v in self.limits().items()})

    def with_overrides(self, **changes: float | None) -> Specs:
        return replace(self, **changes)

    def check(self, metrics: Any) -> SpecTable:
        """A :class:`SpecTable` for ``metrics`` (a mapping or an object with ``to_dict``)."""
        m = metrics.to_dict() if hasattr(metrics, "to_dict") else dict(metrics)
        rows = []
        for name, limit in self.limits().items():
            if name not in m:
                raise DesignError(f"metrics lack {name!r}; have {sorted(m)}")
            v = m[name]
            value = float("nan") if v is None else float(v)
            mag = abs(value)
            if math.isfinite(mag):
                margin = (limit - mag) / limit
                passed = mag <= limit
            else:
                margin = -math.inf
                passed = False
            rows.append(SpecRow(name, value, float(limit), margin, bool(passed)))
        return SpecTable(rows)

    def passed_many(self, metrics: Mapping[str, Any]) -> np.ndarray:
        """Whether each case meets every spec: ``metrics`` maps names to arrays ``(N,)``
        (the batch form of ``check(m).passed``, same rule: ``|value| <= limit``, a
        non-finite value fails)."""
        ok: np.ndarray | None = None
        for name, limit in self.limits().items():
            if name not in metrics:
                raise DesignError(f"metrics lack {name!r}; have {sorted(metrics)}")
            mag = np.abs(np.asarray(metrics[name], dtype=float))
            row = np.isfinite(mag) & (mag <= limit)
            ok = row if ok is None else ok & row
        if ok is None:
            n = len(next(iter(metrics.values()))) if metrics else 0
            return np.ones(n, bool)
        return ok

    def to_dict(self) -> dict[str, float | None]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Specs:
        known = {f.name for f in fields(cls)}
        bad = set(d) - known
        if bad:
            raise DesignError(f"unknown spec(s) {sorted(bad)}; known: {sorted(known)}")
        return cls(**{k: (None if v is None else float(v)) for k, v in d.items()})


@dataclass(frozen=True)
class SpecRow:
    """One line of a :class:`SpecTable`; ``margin = (limit - |value|) / limit``."""

    name: str
    value: float
    limit: float
    margin: float
    passed: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "limit": self.limit,
            "unit": SPEC_UNITS.get(self.name, ""),
            "margin": self.margin,
            "passed": self.passed,
        }


@dataclass(frozen=True)
class SpecTable:
    """Pass/fail of every active spec."""

    rows: list[SpecRow] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.rows)

    @property
    def min_margin(self) -> float:
        return min((r.margin for r in self.rows), default=math.inf)

    def __getitem__(self, name: str) -> SpecRow:
        for r in self.rows:
            if r.name == name:
                return r
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """``{"passed": bool, "min_margin": float, "table": {name: {value, limit, ...}}}``."""
        return {
            "passed": self.passed,
            "min_margin": self.min_margin,
            "table": {r.name: r.to_dict() for r in self.rows},
        }

    def to_text(self) -> str:
        lines = [f"{'spec':<24}{'value':>10}{'limit':>10}{'margin':>9}  result"]
        for r in self.rows:
            lines.append(
                f"{r.name:<24}{r.value:>10.4g}{r.limit:>10.4g}{100 * r.margin:>8.1f}%  "
                f"{'pass' if r.passed else 'FAIL'}"
            )
        return "\n".join(lines)
