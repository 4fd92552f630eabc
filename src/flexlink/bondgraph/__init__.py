"""The bond-graph engine: elements, bonds, capsules, causality and equations."""

from .diagnostics import Diagnostic, linear_diagnostics
from .elements import Input
from .graph import BondGraph, Capsule
from .linear import LinearModel, check_shapes
from .params import Parameter, ParameterSet, parse_assignments

__all__ = [
    "BondGraph",
    "Capsule",
    "Input",
    "Diagnostic",
    "linear_diagnostics",
    "LinearModel",
    "check_shapes",
    "Parameter",
    "ParameterSet",
    "parse_assignments",
]
