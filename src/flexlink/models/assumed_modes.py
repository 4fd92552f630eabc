"""``assumed-modes``: the link by clamped-free assumed modes on the same hub and motor as ``beam``.

Assumed-modes method (thesis Section 2.1.3; Cannon & Schmitz 1984, Hastings & Book 1987):
the absolute transverse displacement is ``w(x, t) = x theta(t) + sum_k phi_k(x) q_k(t)``
with the Euler-Bernoulli clamped-free eigenfunctions

``phi_k = cosh(b x) - cos(b x) - s_k (sinh(b x) - sin(b x))``, ``b = beta_k``,
``s_k = (cosh b L + cos b L) / (sinh b L + sin b L)``, ``1 + cos(b L) cosh(b L) = 0``,

relative to the hub frame (so the hub may turn). Lagrange's equations with
``T = 1/2 J_hub theta'^2 + 1/2 int rhoA w'^2 dx (+ tip payload)`` and
``U = 1/2 int EI w''^2 dx`` give ``M q'' + K q = f`` with ``q = [theta, q_1 .. q_n]``;
motor, gears, modal damping and outputs are those of ``beam``
(:func:`flexlink.models.beam.mechanical_linear_model`). The eigenfunctions are evaluated in
a cancellation-free form so that up to 30 modes stay accurate.

Examples
--------
>>> from flexlink.models.registry import load_model
>>> lin = load_model("assumed-modes", {"n_modes": 3}).linearize()
>>> lin.states
['hub.theta', 'mode1.q', 'mode2.q', 'mode3.q', 'hub.theta_dot', 'mode1.q_dot', 'mode2.q_dot', 'mode3.q_dot']
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..bondgraph.diagnostics import Diagnostic
from ..bondgraph.params import Parameter, ParameterSet
from ..core.linear import LinearModel
from .base import Model
from .beam import (
    LinkSpec,
    _check_mass_density,
    link_flags,
    link_parameters,
    mechanical_linear_model,
    motor_parameters,
)
from .fe import BeamStructure, clamped_free_betas
from .params_sets import second_moment

__all__ = ["SPEC", "AssumedModesModel", "mode_shapes", "assumed_modes_structure"]


def mode_shapes(x: np.ndarray, L: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clamped-free eigenfunctions ``phi_k(x)``, their slopes, and ``beta_k`` (k = 1..n).

    Normalised so that ``int_0^L phi_k^2 dx = L``. Returns arrays of shape ``(n, len(x))``.
    """
    bl = clamped_free_betas(n)
    beta = bl / L
    x = np.asarray(x, float)[None, :]
    b = beta[:, None]
    sh, s, c = np.sinh(bl), np.sin(bl), np.cos(bl)
    sigma = (np.cosh(bl) + c) / (sh + s)
    one_m = (-np.exp(-bl) + s - c) / (sh + s)  # 1 - sigma without cancellation
    one_m, sigma = one_m[:, None], sigma[:, None]
    ep = np.exp(b * x)
    em = np.exp(-b * x)
    bx = b * x
    phi = 0.5 * one_m * ep + 0.5 * (1 + sigma) * em - np.cos(bx) + sigma * np.sin(bx)
    dphi = b * (0.5 * one_m * ep - 0.5 * (1 + sigma) * em + np.sin(bx) + sigma * np.cos(bx))
    return phi, dphi, beta


def _gauss(L: float, panels: int, order: int = 12) -> tuple[np.ndarray, np.ndarray]:
    g, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(0.0, L, panels + 1)
    h = np.diff(edges)[:, None]
    xs = (edges[:-1, None] + 0.5 * h * (g[None, :] + 1.0)).ravel()
    ws = (0.5 * h * w[None, :]).ravel()
    return xs, ws


def assumed_modes_structure(values: dict[str, Any]) -> BeamStructure:
    """``M``, ``K`` (dense) of hub + ``n_modes`` clamped-free modes, with output rows."""
    n = int(values["n_modes"])
    L = float(values["L"])
    EI = values["E"] * second_moment(values["width"], values["thickness"])
    rhoA = values["m"] / L
    xs, ws = _gauss(L, panels=8 * n + 8)
    phi, _, beta = mode_shapes(xs, L, n)
    phiL, dphiL, _ = mode_shapes(np.array([L]), L, n)
    phiL, dphiL = phiL[:, 0], dphiL[:, 0]
    # generalised coordinates [theta, q1..qn]; shape functions [x, phi_1..phi_n]
    shapes = np.vstack([xs[None, :], phi])
    M = rhoA * (shapes * ws) @ shapes.T
    tipw = np.concatenate([[L], phiL])
    tipslope = np.concatenate([[1.0], dphiL])
    M += values["payload_mass"] * np.outer(tipw, tipw)
    M += values["payload_inertia"] * np.outer(tipslope, tipslope)
    K = np.zeros((n + 1, n + 1))
    # int EI phi_i'' phi_j'' = EI beta_i^4 int phi_i phi_j (clamped-free eigenfunctions)
    K[1:, 1:] = EI * (beta[:, None] ** 4) * ((phi * ws) @ phi.T)
    K[1:, 1:] = 0.5 * (K[1:, 1:] + K[1:, 1:].T)
    M[0, 0] += values["J_hub"]
    root_curv = np.concatenate([[0.0], 2.0 * beta**2])  # phi_k''(0) = 2 beta_k^2
    dofs = ["hub.theta"] + [f"mode{k}.q" for k in range(1, n + 1)]
    if values["hub"] == "clamped":
        sl = slice(1, None)
        return BeamStructure(
            M=M[sl, sl],
            K=K[sl, sl],
            dofs=dofs[1:],
            hub=None,
            tip_w=tipw[1:],
            root_curvature=root_curv[1:],
            n_rigid=0,
        )
    return BeamStructure(
        M=M, K=K, dofs=dofs, hub=0, tip_w=tipw, root_curvature=root_curv, n_rigid=1
    )


class AssumedModesModel(Model):
    """The ``assumed-modes`` model (see module docstring)."""

    def _build_linear(self) -> LinearModel:
        _check_mass_density(self.values)
        st = assumed_modes_structure(self.values)
        return mechanical_linear_model(st, self.values, name="assumed-modes")

    def flags(self) -> list[Diagnostic]:
        return link_flags(self.values)


def _parameters() -> ParameterSet:
    return ParameterSet(
        [
            Parameter(
                "n_modes",
                4,
                "",
                "number of clamped-free assumed modes",
                kind="integer",
                low=1,
                high=30,
            ),
            *link_parameters(),
            *motor_parameters(),
        ]
    )


def _build(values: dict[str, Any]) -> Model:
    _check_mass_density(values)
    return AssumedModesModel("assumed-modes", values, description=SPEC.description)


SPEC = LinkSpec(
    name="assumed-modes",
    description="Assumed-modes link (Sec. 2.1.3): rigid hub rotation plus n_modes clamped-free "
    "Euler-Bernoulli modes, on the same hub and motor as beam",
    parameters=_parameters(),
    build=_build,
)
