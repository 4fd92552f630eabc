"""The beam finite-element library: element matrices, assembly, the link on its hub,
the banded mass solver and modal damping (used by ``beam``, ``beam_bg``,
``assumed-modes``, the rig plant and ``arm``).

Finite-element matrices of a planar beam: Euler-Bernoulli, Rayleigh and Timoshenko.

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
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla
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
    "section_properties",
    "link_element_matrices",
    "BeamStructure",
    "beam_structure",
    "MassSolver",
    "modal_damping_term",
    "modal_damping_matrix",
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


# ---------------------------------------------------------------------------
# a link of N equal elements for a parameter set, on its hub
# ---------------------------------------------------------------------------
def link_element_matrices(
    values: Mapping[str, Any],
) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Element ``(Me, Ke)`` of one of ``N`` equal elements of a link, and its section.

    ``values`` is a resolved ``beam`` parameter set (``N``, ``L``, ``theory`` and the
    :func:`section_properties` keys).

    Examples
    --------
    >>> v = {"N": 2, "L": 1.0, "theory": "euler-bernoulli", "width": 0.02,
    ...      "thickness": 0.001, "E": 2e11, "rho": 7800.0}
    >>> Me, Ke, s = link_element_matrices(v)
    >>> Me.shape, round(float(Ke[0, 0]) * 0.5**3 / s["EI"], 9)
    ((4, 4), 12.0)
    """
    N = int(values["N"])
    s = section_properties(values)
    theory = values["theory"]
    Me, Ke = element_matrices(
        theory,
        l=float(values["L"]) / N,
        EI=s["EI"],
        rhoA=s["rhoA"],
        rhoI=s["rhoI"] if theory != "euler-bernoulli" else 0.0,
        kGA=s["kGA"] if theory == "timoshenko" else None,
    )
    return Me, Ke, s


@dataclass
class BeamStructure:
    """Second-order structure ``M q'' + K q`` over the kept DOFs, with output rows.

    Attributes
    ----------
    M, K : scipy.sparse.csr_matrix or ndarray
        Mass and stiffness over the kept DOFs.
    dofs : list of str
        DOF names (``hub.theta``, ``node1.w`` ...).
    hub : int or None
        Index of the hub rotation DOF (None when clamped).
    tip_w : ndarray
        Row vector: absolute tip transverse displacement ``w(L)`` from ``q``.
    root_curvature : ndarray
        Row vector: bending curvature ``kappa(0)`` from ``q``.
    n_rigid : int
        Number of rigid-body modes of ``(M, K)`` (1 with a hub that turns, else 0).
    """

    M: Any
    K: Any
    dofs: list[str]
    hub: int | None
    tip_w: np.ndarray
    root_curvature: np.ndarray
    n_rigid: int


def section_properties(values: Mapping[str, Any]) -> dict[str, float]:
    """Section ``A``, ``I``, ``EI``, ``rhoA``, ``rhoI``, ``kGA`` of a rectangular link.

    ``values`` holds ``width``, ``thickness``, ``E``, ``rho`` and (for ``kGA``) ``G`` and
    ``shear_factor``; ``kGA`` is NaN without ``G``.

    Examples
    --------
    >>> s = section_properties({"width": 0.02, "thickness": 0.001, "E": 2e11, "rho": 7800.0})
    >>> round(s["EI"], 6), round(s["rhoA"], 6)
    (0.333333, 0.156)
    """
    b, h = values["width"], values["thickness"]
    I = b * h**3 / 12.0  # noqa: E741
    A = b * h
    return {
        "A": A,
        "I": I,
        "EI": values["E"] * I,
        "rhoA": values["rho"] * A,
        "rhoI": values["rho"] * I,
        "kGA": values["shear_factor"] * values["G"] * A if "G" in values else float("nan"),
    }


def beam_structure(values: Mapping[str, Any]) -> BeamStructure:
    """Assemble the finite-element ``M``, ``K`` of the link on its hub (direct assembly)."""
    N = int(values["N"])
    Me, Ke, s = link_element_matrices(values)
    Mg, Kg = assemble(N, Me, Ke)
    n = Mg.shape[0]
    tip_w_dof, tip_psi_dof = n - 2, n - 1
    Mg = Mg.tolil()
    Mg[tip_w_dof, tip_w_dof] += values["payload_mass"]
    Mg[tip_psi_dof, tip_psi_dof] += values["payload_inertia"]
    hub_mode = values["hub"]
    if hub_mode == "clamped":
        keep = np.arange(2, n)
        hub = None
    else:
        Mg[1, 1] += values["J_hub"]
        keep = np.arange(1, n)
        hub = 0
    Mg = Mg.tocsr()
    M = Mg[keep][:, keep].tocsr()
    K = Kg[keep][:, keep].tocsr()
    names = ["hub.w", "hub.theta"] + [f"node{i}.{c}" for i in range(1, N + 1) for c in ("w", "psi")]
    dofs = [names[k] for k in keep]
    pos = {int(k): j for j, k in enumerate(keep)}
    tip_w = np.zeros(len(keep))
    tip_w[pos[tip_w_dof]] = 1.0
    # curvature at the root from the first element's end moment: M(0) = -(Ke u)[1],
    # kappa = M / EI (exact for Hermite cubics and the Timoshenko element)
    root = np.zeros(len(keep))
    for j in range(4):
        if j in pos:
            root[pos[j]] = -Ke[1, j] / s["EI"]
    return BeamStructure(
        M=M,
        K=K,
        dofs=dofs,
        hub=hub,
        tip_w=tip_w,
        root_curvature=root,
        n_rigid=0 if hub is None else 1,
    )


# ---------------------------------------------------------------------------
# mass solver and modal damping
# ---------------------------------------------------------------------------
def _bandwidth(M: sp.spmatrix) -> int:
    coo = M.tocoo()
    return int(np.max(np.abs(coo.row - coo.col))) if coo.nnz else 0


class MassSolver:
    """Cholesky ``M = U^T U`` of the mass matrix: banded when ``M`` is sparse, else dense.

    Banded triangular solves use LAPACK ``dtbtrs`` directly on Fortran-ordered blocks
    (scipy's ``solve_banded`` is a general pivoting solver, several times slower here).
    """

    def __init__(self, M: Any):
        self.n = M.shape[0]
        if sp.issparse(M):
            n = M.shape[0]
            u = _bandwidth(M)
            ab = np.zeros((u + 1, n))
            Md = M.todia()
            for off, row in zip(Md.offsets, Md.data, strict=True):
                if off >= 0:  # DIA data[k, j] = M[j - off, j]
                    ab[u - off, off:] = row[off:]
            self.u = u
            self.banded = True
            self.U = np.asfortranarray(sla.cholesky_banded(ab, lower=False))
        else:
            self.banded = False
            self.Ud = sla.cholesky(np.asarray(M, float), lower=False)

    def _tb(self, B: np.ndarray, trans: str, overwrite: bool) -> np.ndarray:
        if not self.banded:
            return sla.solve_triangular(
                self.Ud, B, trans=trans, overwrite_b=overwrite, check_finite=False
            )
        x, info = sla.lapack.dtbtrs(
            self.U, np.asfortranarray(B), uplo="U", trans=trans, overwrite_b=int(overwrite)
        )
        if info != 0:  # pragma: no cover - M is positive definite by construction
            raise ParameterError(f"mass matrix is singular (LAPACK dtbtrs info={info})")
        return x

    def solve_UT(self, B: np.ndarray, overwrite: bool = False) -> np.ndarray:  # noqa: N802
        """``U^-T B`` (``overwrite``: in the storage of a Fortran-ordered ``B``)."""
        return self._tb(B, "T", overwrite)

    def solve_U(self, B: np.ndarray, overwrite: bool = False) -> np.ndarray:  # noqa: N802
        """``U^-1 B`` (``overwrite``: in the storage of a Fortran-ordered ``B``)."""
        return self._tb(B, "N", overwrite)

    def solve(self, B: np.ndarray) -> np.ndarray:
        """``M^-1 B``."""
        return self.solve_U(self.solve_UT(B), overwrite=True)

    def solve_UT_rows(self, B: np.ndarray) -> np.ndarray:  # noqa: N802
        """``U^-T B`` in the storage of a C-ordered ``B``, row after row.

        LAPACK's banded solve wants columns contiguous; this forward substitution
        ``x_i = (b_i - sum_k U[i - k, i] x_(i - k)) / U[i, i]`` works on contiguous rows
        (for ``B = X^T`` of a Fortran-ordered ``X``: no transposed copy).
        """
        if not self.banded:
            B[...] = sla.solve_triangular(self.Ud, B, trans="T", check_finite=False)
            return B
        u, ab = self.u, self.U
        for i in range(self.n):
            row = B[i]
            for k in range(1, min(u, i) + 1):
                row -= ab[u - k, i] * B[i - k]
            row /= ab[u, i]
        return B

    def times_UT(self, X: np.ndarray, block: int = 256) -> np.ndarray:  # noqa: N802
        """``U^T X``, in the storage of ``X`` (a float array of ``n`` rows).

        Banded: row blocks from the bottom up, each from the rows above it, which are
        not yet overwritten (``(U^T)[j, j - k] = U[j - k, j] = ab[u - k, j]``).
        """
        if not self.banded:
            X[...] = self.Ud.T @ X
            return X
        u, ab = self.u, self.U
        for j1 in range(self.n, 0, -block):
            j0 = max(j1 - block, 0)
            new = ab[u, j0:j1, None] * X[j0:j1]
            for k in range(1, u + 1):
                lo = max(j0, k)
                new[lo - j0 :] += ab[u - k, lo:j1, None] * X[lo - k : j1 - k]
            X[j0:j1] = new
        return X


def _flexible_modes(C: np.ndarray, n_rigid: int) -> tuple[np.ndarray, np.ndarray]:
    """``(omega, Q)`` of the symmetric ``C = U^-T K U^-1`` (overwritten; lower triangle read).

    ``C = Q diag(omega^2) Q^T``; the ``n_rigid`` lowest (rigid-body) modes get ``omega = 0``.
    One LAPACK ``dsyevd`` in place (the mass-normalised modes are ``Phi = U^-1 Q``).
    """
    lam, Q = sla.eigh(C, lower=True, overwrite_a=True, check_finite=False, driver="evd")
    omega = np.sqrt(np.clip(lam, 0.0, None))
    omega[:n_rigid] = 0.0
    return omega, Q


def _symmetric_C(solver: MassSolver, UTK: np.ndarray, overwrite: bool = False) -> np.ndarray:  # noqa: N802
    """``C = U^-T K U^-1`` from ``UTK = U^-T K`` (Fortran order, for :func:`_flexible_modes`).

    ``C^T = U^-T (U^-T K)^T``: one triangular solve on the transpose of ``UTK``;
    ``overwrite``: in the storage of the Fortran-ordered ``UTK`` (row by row on its
    C-ordered transpose).
    """
    if overwrite and UTK.flags.f_contiguous:
        return solver.solve_UT_rows(UTK.T).T
    return solver.solve_UT(np.array(UTK.T, order="F"), overwrite=True)  # a copy: UTK kept


def modal_damping_term(
    solver: MassSolver, UTK: np.ndarray, zeta: float, n_rigid: int
) -> np.ndarray:
    """``M^-1 D`` for modal damping ``D = M Phi diag(2 zeta omega) Phi^T M``.

    ``Phi`` are the mass-normalised modes of ``(M, K)``; the ``n_rigid`` lowest (rigid-body)
    modes get no damping, so a rigid rotation is not resisted. With ``M = U^T U`` and the
    symmetric ``C = U^-T K U^-1 = Q diag(omega^2) Q^T`` (``UTK = U^-T K`` is given), the
    modes are ``Phi = U^-1 Q`` and ``M Phi = U^T Q``, so ``M^-1 D = (Phi diag(2 zeta omega))
    (U^T Q)^T``: one standard symmetric eigen-decomposition (instead of scipy's slower
    generalised one) and one matrix product.
    """
    omega, Q = _flexible_modes(_symmetric_C(solver, UTK), n_rigid)
    MPhi = solver.times_UT(Q.copy(order="F"))
    Phi = solver.solve_U(Q, overwrite=True)
    Phi *= 2.0 * zeta * omega
    return Phi @ MPhi.T


def modal_damping_matrix(M: Any, K: Any, zeta: float, n_rigid: int) -> np.ndarray:
    """The modal damping matrix ``D = M Phi diag(2 zeta omega) Phi^T M`` (dense, symmetric).

    ``Phi`` are the mass-normalised modes of ``(M, K)``; the ``n_rigid`` lowest get none.
    With ``M = U^T U`` (banded Cholesky when ``M`` is sparse), ``C = U^-T K U^-1 = Q
    diag(omega^2) Q^T`` and ``M Phi = U^T Q``: ``D = Y Y^T`` with ``Y = U^T Q diag(2 zeta
    omega)^(1/2)``, one symmetric rank-n update (BLAS ``dsyrk``, half a matrix product).
    The banded steps work in place, so the dense ``n x n`` arrays are few (they cost more
    to allocate than the banded arithmetic on them).

    Examples
    --------
    >>> D = modal_damping_matrix(np.eye(2), np.diag([0.0, 4.0]), 0.1, 1)
    >>> np.round(D, 12).tolist()
    [[0.0, 0.0], [0.0, 0.4]]
    """
    solver = MassSolver(M)
    Kd = K.toarray() if sp.issparse(K) else np.array(K, dtype=float)
    # K is symmetric: the C-ordered Kd read in Fortran order is K itself
    UTK = solver.solve_UT(Kd.T, overwrite=True)
    omega, Q = _flexible_modes(_symmetric_C(solver, UTK, overwrite=True), n_rigid)
    Q *= np.sqrt(2.0 * zeta * omega)
    Y = solver.times_UT(Q)
    D = sla.blas.dsyrk(1.0, Y, lower=0)
    return _fill_lower(D)


def _fill_lower(D: np.ndarray, block: int = 256) -> np.ndarray:
    """Copy the upper triangle of the square ``D`` into its lower one, in place."""
    n = D.shape[0]
    for j0 in range(0, n, block):
        j1 = min(j0 + block, n)
        blk = D[j0:j1, j0:j1]
        blk[np.tril_indices(j1 - j0, -1)] = blk.T[np.tril_indices(j1 - j0, -1)]
        D[j1:, j0:j1] = D[j0:j1, j1:].T
    return D
