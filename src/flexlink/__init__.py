"""flexlink: modelling, simulation and control of flexible-link manipulators.

The package is layered, lowest first: ``bondgraph`` (the engine) → ``models`` →
``sim`` → ``metrics`` → ``control`` → ``rig`` → ``study`` → ``cli``. Heavy
modules are imported lazily so ``import flexlink`` stays fast.
"""

from __future__ import annotations

import importlib
from typing import Any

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

__all__ = [
    "__version__",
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
    "LinearModel",
    "load_model",
    "list_models",
]

_LAZY = {
    "LinearModel": ("flexlink.bondgraph.linear", "LinearModel"),
    "load_model": ("flexlink.models.registry", "load_model"),
    "list_models": ("flexlink.models.registry", "list_models"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(mod), attr)
    raise AttributeError(f"module 'flexlink' has no attribute {name!r}")
