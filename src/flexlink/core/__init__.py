"""The core every layer shares: the linear state-space model.

:class:`~flexlink.core.linear.LinearModel` is what a bond graph, the Lagrangian
``lumped`` model, the finite-element ``beam`` and the ``arm`` all linearise to, and
what simulation, design, the rig and the report consume. It depends on nothing in
flexlink but :mod:`flexlink.errors`.
"""

from .linear import LinearModel, as_dense, check_shapes

__all__ = ["LinearModel", "as_dense", "check_shapes"]
