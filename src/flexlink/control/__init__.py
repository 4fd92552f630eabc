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
  ``kalman``, ``lqg_closed_loop``.
- :mod:`~flexlink.control.shaping`: ``zv``, ``zvd``, ``ei`` input shapers.
- :mod:`~flexlink.control.specs`: ``Specs`` (Table 5.1) and ``SpecTable``.
- :mod:`~flexlink.control.auto`: ``auto_design``.
- :mod:`~flexlink.control.robust`: ``loop_margins``, ``stiffness_sweep``,
  ``payload_sweep``, ``parameter_sweep``.
- :mod:`~flexlink.control.montecarlo`: ``monte_carlo``.
- :mod:`~flexlink.control.simulate`: ``step_response`` (through :mod:`flexlink.sim`).
"""

from __future__ import annotations

from .analysis import controllability, ctrb, observability, obsv
from .auto import auto_design
from .controller import StateFeedback, controller_from_dict, lqr_integral, with_feedforward
from .lqr import LQEResult, LQRResult, dlqr, lqe, lqr, parse_weight
from .mapping import map_controller, map_gains, thesis_mapping_spec
from .montecarlo import monte_carlo
from .observers import FilteredDifferentiator, kalman, lqg_closed_loop, luenberger
from .place import PlacementResult, place
from .robust import loop_margins, parameter_sweep, payload_sweep, stiffness_sweep
from .shaping import Shaper, ei, zv, zvd
from .simulate import step_response
from .specs import Specs

# the functions ``lqr`` and ``place`` are re-bound above over their submodules' names;
# import the modules as ``flexlink.control.lqr`` via importlib if you need them.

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
    "lqg_closed_loop",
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
