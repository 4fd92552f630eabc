"""Analysis and design of controllers for flexible-link models (thesis Chapter 5).

- :mod:`~flexlink.control.analysis`: ``ctrb``, ``obsv``, ``controllability``,
  ``observability`` (balanced PBH test with a margin).
- :mod:`~flexlink.control.place`, :mod:`~flexlink.control.lqr`: ``place``, ``lqr``,
  ``dlqr``, ``lqe`` in python-control's call forms (``lqr(sys, Q, R)`` or
  ``lqr(A, B, Q, R)``; ``K, S, E = lqr(...)``), ``parse_weight`` ("diag(q1,...)").
- :mod:`~flexlink.control.controller`: ``StateFeedback`` (u = K(x_ref - x), Figs.
  5.10/5.12), ``with_feedforward``, ``lqr_integral``, ``controller_from_dict``.
- :mod:`~flexlink.control.mapping`: ``map_gains``, ``thesis_mapping_spec``,
  ``map_controller`` (Sections 5.2-5.3).
- :mod:`~flexlink.control.observers`: ``FilteredDifferentiator``, ``luenberger``,
  ``kalman``, ``discrete_kalman`` (each an ``Observer`` for ``StateFeedback.controller``).
- :mod:`~flexlink.control.shaping`: ``zv``, ``zvd``, ``ei`` input shapers.
- :mod:`~flexlink.control.specs`: ``Specs`` (Table 5.1) and ``SpecTable``.
- :mod:`~flexlink.control.auto`: ``auto_design``.
- :mod:`~flexlink.control.robust`: ``loop_margins``, ``stiffness_sweep``,
  ``payload_sweep``, ``parameter_sweep``.
- :mod:`~flexlink.control.montecarlo`: ``monte_carlo``.
- :mod:`~flexlink.control.simulate`: ``step_response`` (through :mod:`flexlink.sim`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# light modules (numpy only) are imported now; ``lqr`` and ``place`` must be, because
# they re-bind their submodules' names (use importlib for the modules themselves)
from .analysis import controllability, ctrb, observability, obsv
from .lqr import LQEResult, LQRResult, dlqr, lqe, lqr, parse_weight
from .place import PlacementResult, place

#: the rest on first use, so that ``import flexlink.control`` stays fast
_LAZY: dict[str, str] = {
    "StateFeedback": "controller",
    "controller_from_dict": "controller",
    "lqr_integral": "controller",
    "with_feedforward": "controller",
    "map_controller": "mapping",
    "map_gains": "mapping",
    "thesis_mapping_spec": "mapping",
    "monte_carlo": "montecarlo",
    "FilteredDifferentiator": "observers",
    "kalman": "observers",
    "discrete_kalman": "observers",
    "luenberger": "observers",
    "loop_margins": "robust",
    "parameter_sweep": "robust",
    "payload_sweep": "robust",
    "stiffness_sweep": "robust",
    "Shaper": "shaping",
    "ei": "shaping",
    "zv": "shaping",
    "zvd": "shaping",
    "step_response": "simulate",
    "Specs": "specs",
    "auto_design": "auto",
}

if TYPE_CHECKING:  # pragma: no cover
    from .auto import auto_design
    from .controller import StateFeedback, controller_from_dict, lqr_integral, with_feedforward
    from .mapping import map_controller, map_gains, thesis_mapping_spec
    from .montecarlo import monte_carlo
    from .observers import FilteredDifferentiator, discrete_kalman, kalman, luenberger
    from .robust import loop_margins, parameter_sweep, payload_sweep, stiffness_sweep
    from .shaping import Shaper, ei, zv, zvd
    from .simulate import step_response
    from .specs import Specs


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'flexlink.control' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "ctrb",
    "obsv",
    "controllability",
    "observability",
    "place",
    "lqr",
    "dlqr",
    "lqe",
    "LQRResult",
    "LQEResult",
    "PlacementResult",
    "parse_weight",
    "StateFeedback",
    "with_feedforward",
    "lqr_integral",
    "controller_from_dict",
    "map_gains",
    "thesis_mapping_spec",
    "map_controller",
    "FilteredDifferentiator",
    "luenberger",
    "kalman",
    "discrete_kalman",
    "zv",
    "zvd",
    "ei",
    "Shaper",
    "Specs",
    "auto_design",
    "loop_margins",
    "stiffness_sweep",
    "payload_sweep",
    "parameter_sweep",
    "monte_carlo",
    "step_response",
]
