"""Robustness: loop margins at the plant input, and re-designed-free parameter sweeps.

- :func:`loop_margins`: gain and phase margins of ``L(s) = K (sI - A)⁻¹ B`` (the loop
  broken at the plant input, python-control's :func:`control.stability_margins`).
- :func:`parameter_sweep`: the controller is kept; the *model* is re-loaded with changed
  parameters through :func:`flexlink.models.registry.load_model` (any bundled model or
  file), and the closed-loop poles and step metrics are reported per case.
- :func:`stiffness_sweep` (±30 % link stiffness: ``Ks`` for ``lumped``, ``EI`` or ``E``
  for ``beam``/``assumed-modes``) and :func:`payload_sweep` (``payload_mass``).

Examples
--------
>>> import numpy as np
>>> A = np.array([[0.0, 1.0], [0.0, -1.0]]); B = np.array([[0.0], [1.0]])
>>> m = loop_margins(A, B, np.array([[1.0, 0.0]]))
>>> m.gain_margin, round(m.phase_margin_deg, 2)
(inf, 51.83)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DesignError
from ._util import as_gain, system_matrices

__all__ = [
    "LoopMargins",
    "loop_margins",
    "SweepCase",
    "parameter_sweep",
    "stiffness_sweep",
    "payload_sweep",
    "STIFFNESS_PARAMETERS",
]

#: parameter names tried, in order, as "the link stiffness" of a model
STIFFNESS_PARAMETERS: tuple[str, ...] = ("Ks", "EI", "E", "omega")


@dataclass
class LoopMargins:
    """Stability margins with the loop broken at the plant input.

    Attributes
    ----------
    gain_margin : float
        Absolute gain margin (``inf`` if the phase never crosses -180°).
    gain_margin_db : float
    phase_margin_deg : float
    gain_crossover : float
        Frequency (rad/s) where ``|L| = 1``.
    phase_crossover : float
        Frequency (rad/s) where the phase is -180°.
    """

    gain_margin: float
    gain_margin_db: float
    phase_margin_deg: float
    gain_crossover: float
    phase_crossover: float

    def to_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


def loop_margins(model: Any, B: Any = None, K: Any = None) -> LoopMargins:
    """Gain and phase margins of ``L(s) = K (sI - A)⁻¹ B`` (single-input plants).

    Parameters
    ----------
    model : LinearModel or array_like
        The plant, or ``A`` (then give ``B``).
    K : array_like or StateFeedback
        The state-feedback gain (1 x n) or a controller.
    """
    import control

    A, Bm, _ = system_matrices(model, B)
    if K is None:
        raise DesignError("loop_margins needs the gain K")
    if hasattr(K, "K"):
        K = K.K
    if Bm.shape[1] != 1:
        raise DesignError("loop_margins supports single-input plants only")
    Km = as_gain(K, 1, A.shape[0])
    L = control.ss(A, Bm, Km, np.zeros((1, 1)))
    gm, pm, wcg, wcp = _margins(control, L)
    gm = float(gm)
    return LoopMargins(
        gain_margin=gm,
        gain_margin_db=20 * math.log10(gm) if gm > 0 and math.isfinite(gm) else math.inf,
        phase_margin_deg=float(pm),
        gain_crossover=float(wcp),
        phase_crossover=float(wcg),
    )


def _margins(control: Any, L: Any) -> tuple[float, float, float, float]:
    # python-control's stability_margins returns (gm, pm, sm, w_gm(phase crossover),
    # w_pm(gain crossover), w_sm); margin() returns (gm, pm, wcg, wcp)
    gm, pm, _sm, w180, wc, _wsm = control.stability_margins(L)
    gm = float(gm) if gm is not None else math.inf
    if not math.isfinite(gm) or gm <= 0:
        gm = math.inf
    return gm, float(pm), float(w180), float(wc)


@dataclass
class SweepCase:
    """One case of a parameter sweep."""

    label: str
    overrides: dict[str, Any]
    eigenvalues: np.ndarray
    stable: bool
    metrics: dict[str, float] = field(default_factory=dict)
    specs: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "overrides": dict(self.overrides),
            "closed_loop_eigenvalues": [[e.real, e.imag] for e in self.eigenvalues],
            "stable": self.stable,
            "metrics": dict(self.metrics),
            "specs": self.specs,
        }


def parameter_sweep(
    model: str,
    controller: Any,
    cases: Sequence[Mapping[str, Any]],
    *,
    base_overrides: Mapping[str, Any] | None = None,
    labels: Sequence[str] | None = None,
    specs: Any = None,
    options: Any = None,
    simulate: bool = True,
) -> list[SweepCase]:
    """Closed-loop poles and step metrics of ``controller`` on perturbed models.

    Parameters
    ----------
    model : str
        Bundled model name or model file (re-loaded per case with the overrides).
    controller : StateFeedback
        Designed on the nominal model; the perturbed models must have the same states.
    cases : sequence of mappings
        Parameter overrides per case (on top of ``base_overrides``).
    options : StepOptions, optional
        The simulated step (default 80°, 5 s, 1 ms).
    """
    from ..models.registry import load_model
    from .specs import Specs

    specs = specs or Specs()
    out = []
    for i, ov in enumerate(cases):
        over = {**dict(base_overrides or {}), **dict(ov)}
        lin = load_model(model, over).linearize().dense()
        ev = controller.closed_loop_eigenvalues(lin)
        stable = bool(np.max(ev.real) < 0)
        metrics: dict[str, float] = {}
        table: dict[str, Any] = {}
        if simulate and stable:
            from .simulate import step_response

            _, m = step_response(lin, controller, options)
            metrics = m.to_dict()
            table = specs.check(metrics).to_dict()
        label = (
            labels[i]
            if labels
            else ", ".join(
                f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in ov.items()
            )
        )
        out.append(SweepCase(label, over, ev, stable, metrics, table))
    return out


def _spec_of(model: str) -> Any:
    from ..models.registry import get_spec

    return get_spec(model)


def stiffness_sweep(
    model: str,
    controller: Any,
    *,
    factors: Sequence[float] = (0.7, 1.0, 1.3),
    parameter: str | None = None,
    base_overrides: Mapping[str, Any] | None = None,
    **kw: Any,
) -> list[SweepCase]:
    """Link stiffness scaled by each factor (default ±30 %)."""
    spec = _spec_of(model)
    values = spec.parameters.resolve(dict(base_overrides or {}))
    if parameter is None:
        parameter = next((p for p in STIFFNESS_PARAMETERS if p in spec.parameters), None)
        if parameter is None:
            raise DesignError(
                f"model {model!r} has none of the stiffness parameters {STIFFNESS_PARAMETERS}"
            )
    nominal = float(values[parameter])
    cases = [{parameter: nominal * f} for f in factors]
    labels = [f"{parameter} x {f:g}" for f in factors]
    return parameter_sweep(
        model, controller, cases, base_overrides=base_overrides, labels=labels, **kw
    )


def payload_sweep(
    model: str,
    controller: Any,
    *,
    masses: Sequence[float] = (0.0, 0.025, 0.05),
    base_overrides: Mapping[str, Any] | None = None,
    **kw: Any,
) -> list[SweepCase]:
    """Tip payload ``payload_mass`` (kg) set to each value."""
    spec = _spec_of(model)
    if "payload_mass" not in spec.parameters:
        raise DesignError(f"model {model!r} has no 'payload_mass' parameter")
    cases = [{"payload_mass": float(m)} for m in masses]
    labels = [f"payload {m:g} kg" for m in masses]
    return parameter_sweep(
        model, controller, cases, base_overrides=base_overrides, labels=labels, **kw
    )
