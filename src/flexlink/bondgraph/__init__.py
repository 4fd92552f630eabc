"""The bond-graph engine: elements, bonds, capsules, causality and equations.

Its linear result is a :class:`flexlink.core.linear.LinearModel` (the core module every
layer shares, bond graph or not).
"""

from .diagnostics import Diagnostic, linear_diagnostics
from .elements import Input
from .graph import BondGraph, Capsule
from .params import Parameter, ParameterSet, parse_assignments

__all__ = [
    "BondGraph",
    "Capsule",
    "Input",
    "Diagnostic",
    "linear_diagnostics",
    "Parameter",
    "ParameterSet",
    "parse_assignments",
]
