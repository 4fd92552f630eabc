"""Finite-element matrices of a planar beam: Euler-Bernoulli, Rayleigh and Timoshenko.

Each two-node element has the degrees of freedom ``[w1, psi1, w2, psi2]``: transverse
displacement ``w`` and cross-section rotation ``psi`` (``psi = dw/dx`` for
Euler-Bernoulli and Rayleigh). Global DOF ``2 i`` is ``w`` of node ``i`` and ``2 i + 1``
its rotation, nodes ``0 .. N`` from the root.

- Euler-Bernoulli: Hermite-cubic stiffness ``EI/l^3 [...]`` and consistent mass
  ``rhoA l/420 [...]`` (e.g. Przemieniecki, *Theory of Matrix Structural Analysis*, 1968).
- Rayleigh: adds the consistent rotary-inertia matrix ``rhoI/(30 l) [...]``.
- Timoshenko: the interdependent-interpolation element (Friedman & Kosmatka, Computers &
  Structures 47 (1993) 473-481; Przemieniecki's shear-deformable element), with
  ``phi = 12 EI / (kappa G A l^2)``: exact static stiffness and consistent translational
  and rotary mass; ``phi = 0`` gives back the Rayleigh element.

Examples
--------
>>> M, K = element_matrices("euler-bernoulli", l=1.0, EI=1.0, rhoA=420.0)
>>> K[0].tolist(), M[0].tolist()
([12.0, 6.0, -12.0, 6.0], [156.0, 22.0, 54.0, -13.0])
>>> Mg, Kg = assemble(3, M, K)
>>> Mg.shape
(8, 8)
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.optimize import brentq

from ..errors import ParameterError

__all__ = [
    "THEORIES",
    "eb_stiffness",
    "eb_mass",
    "rotary_mass",
    "timoshenko_matrices",
    "element_matrices",
    "assemble",
    "clamped_free_betas",
]

THEORIES = ("euler-bernoulli", "rayleigh", "timoshenko")


def eb_stiffness(l: float, EI: float) -> np.ndarray:  # noqa: N803
    """Euler-Bernoulli element stiffness (4 x 4)."""
    return (EI / l**3) * np.array(
        [
            [12.0, 6 * l, -12.0, 6 * l],
            [6 * l, 4 * l**2, -6 * l, 2 * l**2],
            [-12.0, -6 * l, 12.0, -6 * l],
            [6 * l, 2 * l**2, -6 * l, 4 * l**2],
        ]
    )


def eb_mass(l: float, rhoA: float) -> np.ndarray:  # noqa: N803
    """Consistent translational mass of a Hermite-cubic element (4 x 4)."""
    return (rhoA * l / 420.0) * np.array(
        [
            [156.0, 22 * l, 54.0, -13 * l],
            [22 * l, 4 * l**2, 13 * l, -3 * l**2],
            [54.0, 13 * l, 156.0, -22 * l],
            [-13 * l, -3 * l**2, -22 * l, 4 * l**2],
        ]
    )


def rotary_mass(l: float, rhoI: float) -> np.ndarray:  # noqa: N803
    """Consistent rotary-inertia matrix ``rhoI * int N'^T N' dx`` (Rayleigh term)."""
    return (rhoI / (30.0 * l)) * np.array(
        [
            [36.0, 3 * l, -36.0, 3 * l],
            [3 * l, 4 * l**2, -3 * l, -(l**2)],
            [-36.0, -3 * l, 36.0, -3 * l],
            [3 * l, -(l**2), -3 * l, 4 * l**2],
        ]
    )


def timoshenko_matrices(
    l: float,
    EI: float,  # noqa: N803
    rhoA: float,  # noqa: N803
    rhoI: float,  # noqa: N803
    kGA: float,  # noqa: N803
) -> tuple[np.ndarray, np.ndarray]:
    """Mass and stiffness of the interdependent-interpolation Timoshenko element.

    Parameters
    ----------
    l : float
        Element length (m).
    EI, rhoA, rhoI, kGA : float
        Bending stiffness, mass per length, rotary inertia per length and shear
        stiffness ``kappa G A``.
    """
    phi = 12.0 * EI / (kGA * l**2)
    c = 1.0 + phi
    K = (EI / (c * l**3)) * np.array(
        [
            [12.0, 6 * l, -12.0, 6 * l],
            [6 * l, (4 + phi) * l**2, -6 * l, (2 - phi) * l**2],
            [-12.0, -6 * l, 12.0, -6 * l],
            [6 * l, (2 - phi) * l**2, -6 * l, (4 + phi) * l**2],
        ]
    )
    p2 = phi * phi
    m11 = 13 / 35 + 7 * phi / 10 + p2 / 3
    m12 = (11 / 210 + 11 * phi / 120 + p2 / 24) * l
    m13 = 9 / 70 + 3 * phi / 10 + p2 / 6
    m14 = -(13 / 420 + 3 * phi / 40 + p2 / 24) * l
    m22 = (1 / 105 + phi / 60 + p2 / 120) * l**2
    m24 = -(1 / 140 + phi / 60 + p2 / 120) * l**2
    Mt = (rhoA * l / c**2) * np.array(
        [
            [m11, m12, m13, m14],
            [m12, m22, -m14, m24],
            [m13, -m14, m11, -m12],
            [m14, m24, -m12, m22],
        ]
    )
    r11 = 6 / 5
    r12 = (1 / 10 - phi / 2) * l
    r22 = (2 / 15 + phi / 6 + p2 / 3) * l**2
    r24 = (-1 / 30 - phi / 6 + p2 / 6) * l**2
    Mr = (rhoI / (c**2 * l)) * np.array(
        [
            [r11, r12, -r11, r12],
            [r12, r22, -r12, r24],
            [-r11, -r12, r11, -r12],
            [r12, r24, -r12, r22],
        ]
    )
    return Mt + Mr, K


def element_matrices(
    theory: str,
    *,
    l: float,
    EI: float,  # noqa: N803
    rhoA: float,  # noqa: N803
    rhoI: float = 0.0,  # noqa: N803
    kGA: float | None = None,  # noqa: N803
) -> tuple[np.ndarray, np.ndarray]:
    """Element ``(M, K)`` for ``theory`` in :data:`THEORIES`.

    ``rhoI`` is used by ``rayleigh`` and ``timoshenko``; ``kGA`` only by ``timoshenko``.
    """
    if not (l > 0 and EI > 0 and rhoA > 0):
        raise ParameterError(
            f"beam element needs l > 0, EI > 0, rhoA > 0; got l={l!r}, EI={EI!r}, rhoA={rhoA!r}"
        )
    if theory == "euler-bernoulli":
        return eb_mass(l, rhoA), eb_stiffness(l, EI)
    if theory == "rayleigh":
        return eb_mass(l, rhoA) + rotary_mass(l, rhoI), eb_stiffness(l, EI)
    if theory == "timoshenko":
        if kGA is None or not kGA > 0:
            raise ParameterError(f"timoshenko element needs kappa*G*A > 0, got {kGA!r}")
        return timoshenko_matrices(l, EI, rhoA, rhoI, kGA)
    raise ParameterError(f"parameter 'theory' = {theory!r} is not among the choices {THEORIES}")


def assemble(N: int, Me: np.ndarray, Ke: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix]:  # noqa: N803
    """Global mass and stiffness (CSR, size ``2 (N + 1)``) of ``N`` identical elements in series.

    Element ``e`` connects nodes ``e`` and ``e + 1``; the result is banded (half-bandwidth 3).
    """
    if N < 1:
        raise ParameterError(f"parameter 'N' = {N} is out of range: must be >= 1")
    n = 2 * (N + 1)
    base = 2 * np.arange(N)
    idx = base[:, None] + np.arange(4)[None, :]  # (N, 4) global DOFs of each element
    rows = np.repeat(idx, 4, axis=1).ravel()
    cols = np.tile(idx, (1, 4)).ravel()
    Mg = sp.coo_matrix((np.tile(Me.ravel(), N), (rows, cols)), shape=(n, n)).tocsr()
    Kg = sp.coo_matrix((np.tile(Ke.ravel(), N), (rows, cols)), shape=(n, n)).tocsr()
    return Mg, Kg


def clamped_free_betas(n: int) -> np.ndarray:
    """The first ``n`` roots ``beta_k L`` of ``1 + cos(x) cosh(x) = 0`` (clamped-free beam).

    Examples
    --------
    >>> [round(float(b), 4) for b in clamped_free_betas(3)]
    [1.8751, 4.6941, 7.8548]
    """

    # written as cos(x) + 1/cosh(x) = 0 to stay finite for large x
    def f(x: float) -> float:
        return math.cos(x) + 1.0 / math.cosh(x)

    out = []
    for k in range(1, n + 1):
        lo, hi = (k - 1) * math.pi + 1e-9, k * math.pi
        # each interval ((k-1) pi, k pi) holds exactly one root
        out.append(brentq(f, lo, hi, xtol=1e-14, rtol=1e-15, maxiter=200))
    return np.array(out)
