"""flexlink: modelling, simulation and control of flexible-link manipulators.

The package is layered, lowest first: ``bondgraph`` (the engine) → ``models`` →
``sim`` → ``metrics`` → ``control`` → ``rig`` → ``study`` → ``cli``. The names
below are the public API; each is imported on first use, so ``import flexlink``
stays fast (it loads no numpy, scipy, SymPy or python-control by itself).

Examples
--------
>>> import flexlink
>>> lin = flexlink.load_model("lumped").linearize()
>>> K, S, E = flexlink.lqr(lin, "diag(150,1,1,3)", 1)
>>> K.shape
(1, 4)
>>> bool(flexlink.controllability(lin).controllable)
True
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .errors import (
    CausalityError,
    DataError,
    DesignError,
    FlexlinkError,
    ModelError,
    ModelFileError,
    ParameterError,
    RigError,
    ShapeError,
    UnknownModelError,
)

__version__ = "0.1.0"

#: public name -> (module, attribute), imported on first access
_LAZY: dict[str, tuple[str, str]] = {
    # models
    "load_model": ("flexlink.models.registry", "load_model"),
    "list_models": ("flexlink.models.registry", "list_models"),
    "get_spec": ("flexlink.models.registry", "get_spec"),
    "LinearModel": ("flexlink.core.linear", "LinearModel"),
    # design and analysis (python-control's call forms)
    "lqr": ("flexlink.control.lqr", "lqr"),
    "dlqr": ("flexlink.control.lqr", "dlqr"),
    "lqe": ("flexlink.control.lqr", "lqe"),
    "place": ("flexlink.control.place", "place"),
    "ctrb": ("flexlink.control.analysis", "ctrb"),
    "obsv": ("flexlink.control.analysis", "obsv"),
    "controllability": ("flexlink.control.analysis", "controllability"),
    "observability": ("flexlink.control.analysis", "observability"),
    "StateFeedback": ("flexlink.control.controller", "StateFeedback"),
    "auto_design": ("flexlink.control.auto", "auto_design"),
    "loop_margins": ("flexlink.control.robust", "loop_margins"),
    "Specs": ("flexlink.control.specs", "Specs"),
    # simulation
    "step_response": ("flexlink.control.simulate", "step_response"),
    "simulate": ("flexlink.sim", "simulate"),
    "simulate_closed_loop": ("flexlink.sim", "simulate_closed_loop"),
    "StepOptions": ("flexlink.sim.options", "StepOptions"),
    "Controller": ("flexlink.sim.controller", "Controller"),
    # metrics
    "step_metrics": ("flexlink.metrics", "step_metrics"),
    "StepMetrics": ("flexlink.metrics", "StepMetrics"),
}

__all__ = [
    "__version__",
    # errors
    "FlexlinkError",
    "ModelError",
    "ModelFileError",
    "ParameterError",
    "CausalityError",
    "UnknownModelError",
    "ShapeError",
    "DesignError",
    "DataError",
    "RigError",
    # models
    "load_model",
    "list_models",
    "get_spec",
    "LinearModel",
    # design and analysis
    "lqr",
    "dlqr",
    "lqe",
    "place",
    "ctrb",
    "obsv",
    "controllability",
    "observability",
    "StateFeedback",
    "auto_design",
    "loop_margins",
    "Specs",
    # simulation
    "step_response",
    "simulate",
    "simulate_closed_loop",
    "StepOptions",
    "Controller",
    # metrics
    "step_metrics",
    "StepMetrics",
]

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from .control.analysis import controllability, ctrb, observability, obsv
    from .control.auto import auto_design
    from .control.controller import StateFeedback
    from .control.lqr import dlqr, lqe, lqr
    from .control.place import place
    from .control.robust import loop_margins
    from .control.simulate import step_response
    from .control.specs import Specs
    from .core.linear import LinearModel
    from .metrics import StepMetrics, step_metrics
    from .models.registry import get_spec, list_models, load_model
    from .sim import simulate, simulate_closed_loop
    from .sim.controller import Controller
    from .sim.options import StepOptions


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'flexlink' has no attribute {name!r}")
    mod, attr = _LAZY[name]
    value = getattr(importlib.import_module(mod), attr)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
