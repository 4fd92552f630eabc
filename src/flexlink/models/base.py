"""The model interface shared by bundled models and model files."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..bondgraph.diagnostics import Diagnostic, linear_diagnostics
from ..bondgraph.params import ParameterSet
from ..core.linear import LinearModel

__all__ = ["Model", "ModelSpec"]


class Model(ABC):
    """A model with its parameter values resolved, ready to linearise.

    Subclasses implement :meth:`_build_linear`; bond-graph models also set ``graph``.
    """

    def __init__(self, name: str, values: dict[str, Any], *, description: str = ""):
        self.name = name
        self.values = dict(values)
        self.description = description
        self.graph: Any = None  # a flexlink.bondgraph.BondGraph when the model is one
        self._linear: LinearModel | None = None

    def linearize(self) -> LinearModel:
        """The linear state-space model (cached)."""
        if self._linear is None:
            lin = self._build_linear()
            lin.params = dict(self.values)
            self._linear = lin
        return self._linear

    @abstractmethod
    def _build_linear(self) -> LinearModel:  # pragma: no cover - abstract
        ...

    def linearize_many(self, samples: Mapping[str, Any]) -> tuple[np.ndarray, ...] | None:
        """Stacked ``(A, B, C, D)`` of this model with parameters replaced by sample arrays.

        The batch hook of the Monte Carlo study: ``samples`` maps parameter names to
        arrays of shape ``(N,)`` (the other parameters keep this model's values); the
        result holds ``A (N, n, n)``, ``B (N, n, m)``, ``C (N, p, n)``, ``D (N, p, m)`` with
        this model's states, inputs and outputs, equal to loading and linearising each
        sample. Models with a vectorised parameter map override it; the default returns
        ``None``, and the caller then loads the samples one at a time.
        """
        return None

    def diagnostics(self) -> list[Diagnostic]:
        """Generic diagnostics plus the model's own flags (override :meth:`flags`)."""
        out = list(linear_diagnostics(self.linearize()))
        if self.graph is not None and hasattr(self.graph, "element_diagnostics"):
            out.extend(self.graph.element_diagnostics())
        out.extend(self.flags())
        return out

    def flags(self) -> list[Diagnostic]:
        """Model-specific findings (modelling choices that depart from physics)."""
        return []


@dataclass(frozen=True)
class ModelSpec:
    """A bundled model: its name, one-line description, parameters and builder."""

    name: str
    description: str
    parameters: ParameterSet
    build: Callable[[dict[str, Any]], Model]
    aliases: tuple[str, ...] = field(default_factory=tuple)

    def load(self, overrides: dict[str, Any] | None = None) -> Model:
        values = self.parameters.resolve(overrides)
        return self.build(values)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "parameters": self.parameters.to_list(),
        }
