"""``arm``: a planar serial chain of flexible links with full nonlinear rigid-body coupling.

Each link ``k`` is a beam in a *floating frame* attached to its root tangent: the frame's
origin is the root point ``R_k`` and its absolute angle is
``phi_k = theta_1 + sum_{j<k} (psi_j + theta_{j+1})`` where ``theta_k`` is the joint angle
(relative to link ``k-1``'s tip tangent) and ``psi_j`` is link ``j``'s elastic tip slope. In
its frame a material point at ``x`` sits at ``(x, w(x))``: linear elasticity, transverse
deflection only (no foreshortening, no geometric stiffening; ``docs/arm.md``). ``w`` is
discretised with the finite elements of ``beam`` (:mod:`flexlink.models.fe`, clamped at
the root) or with clamped-free assumed modes.

**Equations (derived once, structured numeric assembly).** Each link is one body with
coordinates ``p_k = (R_k, phi_k, e_k)``. Its kinetic energy depends on a few constant
integrals of the link (with the point masses it carries):
``m``, ``s_x = int rhoA x``, ``S0 = int rhoA N``, ``g = int (rhoA x N + rhoI N_beta)``,
``J = int (rhoA x^2 + rhoI)``, the mass matrix ``Me`` and its translational part ``Mte``
(all from the assembled FE matrices and the rigid translation/rotation vectors, so every
beam theory is handled alike). The body's mass matrix (``A`` the rotation by ``phi``,
``Jh`` the rotation by 90 degrees, ``u = (s_x, S0.e)``) and velocity terms are

``M_RR = m I``, ``M_Rphi = A Jh u``, ``M_Re = A ey S0^T``, ``M_phiphi = J + e^T Mte e``,
``M_phie = g^T``, ``M_ee = Me``;
``h_R = A(-phi'^2 u - 2 phi' (S0.e') ex)``, ``h_phi = 2 phi' e^T Mte e'``,
``h_e = -phi'^2 Mte e``

(d'Alembert on the point acceleration ``R'' + A(Jh ubar phi'' - ubar phi'^2
+ 2 phi' Jh (0, w') + (0, w''))``). The chain is a velocity transformation
``p' = B(z) z'``, ``p'' = B z'' + gamma(z, z')`` with the independent coordinates
``z = (theta_1, e_1, ..., theta_n, e_n)``; the equations of motion are
``B^T M_b B z'' = B^T (Q - h - M_b gamma) + Q_joints``, so the configuration-dependent mass
matrix, centrifugal and Coriolis terms all follow from the per-body expressions. Gravity
(``plane = vertical``) acts along ``-y``; energy is ``1/2 z'^T M z' + sum 1/2 e^T K e +
g sum (m R_y + s_x sin phi + S0.e cos phi)`` (+ ``1/2 La i^2`` for inductive drives).

Locked joints keep ``theta_k`` at the pose ``q_k`` (``joint_1 = locked``: the root clamped).
Driven joints take ``tau_k`` (N m), ``current_k`` (A; ``tau = eta_g eta_m Kg kt i``) or
``voltage_k`` (V; the armature of ``beam``: ``i = (V - km Kg theta_k') / Rm``, or a current
state when ``La > 0``); every joint has viscous friction ``b_k``. The joint torque acts
on ``theta_k`` and reacts on link ``k-1``'s tip.

Examples
--------
>>> from flexlink.models.registry import load_model
>>> lin = load_model("arm", {"N": 2}).linearize()
>>> lin.inputs, lin.outputs[:4]
(['tau_1', 'tau_2'], ['theta_1', 'theta_2', 'w_tip_1', 'w_tip_2'])
>>> lin.states[:3]
['theta_1', 'link1.node1.w', 'link1.node1.psi']
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla

from ..core.linear import LinearModel
from ..errors import ParameterError
from . import fe
from .arm_params import ArmConfig, arm_parameters, resolve_arm
from .assumed_modes import _gauss, mode_shapes
from .base import Model, ModelSpec

__all__ = [
    "SPEC",
    "ArmModel",
    "ArmSystem",
    "LinkBody",
    "link_body",
    "ArmSpec",
    "pose_map",
]

_JH = np.array([[0.0, -1.0], [1.0, 0.0]])


# ---------------------------------------------------------------------------
# one link: the constant integrals of its floating-frame kinetic energy
# ---------------------------------------------------------------------------
@dataclass
class LinkBody:
    """A link in its floating frame, with the point masses and inertias it carries.

    Attributes
    ----------
    L, m, sx, J : float
        Length, mass, first and second moments ``int rhoA x``, ``int (rhoA x^2 + rhoI)``
        about the root (point masses and rotor included).
    S0, g, cw, cpsi : ndarray (ne,)
        ``int rhoA N``; ``int (rhoA x N + rhoI N_beta)``; the tip deflection and tip slope
        rows (``w_tip = cw . e``, ``psi_tip = cpsi . e``).
    Me, Mte, Ke, De : ndarray (ne, ne)
        Elastic mass (translational plus rotary), its translational part, stiffness and
        modal damping of the link clamped at its root.
    names : list of str
        Elastic coordinate names (``node1.w``, ``node1.psi`` ... or ``mode1.q`` ...).
    """

    L: float
    m: float
    sx: float
    J: float
    S0: np.ndarray
    g: np.ndarray
    cw: np.ndarray
    cpsi: np.ndarray
    Me: np.ndarray
    Mte: np.ndarray
    Ke: np.ndarray
    De: np.ndarray
    names: list[str] = field(default_factory=list)

    @property
    def ne(self) -> int:
        return int(self.Me.shape[0])


def _fe_full(cfg: ArmConfig, k: int) -> tuple[np.ndarray, ...]:
    lk = cfg.links[k]
    N = lk.N
    l = lk.L / N
    theory = cfg.theory
    kw = dict(l=l, EI=lk.EI, rhoA=lk.rhoA, kGA=lk.kGA if theory == "timoshenko" else None)
    Me, Ke = fe.element_matrices(theory, rhoI=lk.rhoI, **kw)
    Mt, _ = fe.element_matrices(theory, rhoI=0.0, **kw)
    Mg, Kg = fe.assemble(N, Me, Ke)
    Mtg, _ = fe.assemble(N, Mt, Ke)
    n = 2 * (N + 1)
    x = np.linspace(0.0, lk.L, N + 1)
    u_tr = np.zeros(n)
    u_tr[0::2] = 1.0
    u_rot = np.zeros(n)
    u_rot[0::2] = x
    u_rot[1::2] = 1.0
    cw = np.zeros(n)
    cw[n - 2] = 1.0
    cpsi = np.zeros(n)
    cpsi[n - 1] = 1.0
    names = [f"node{i}.{c}" for i in range(1, N + 1) for c in ("w", "psi")]
    return Mg.toarray(), Mtg.toarray(), Kg.toarray(), u_tr, u_rot, cw, cpsi, names


def _am_full(cfg: ArmConfig, k: int) -> tuple[np.ndarray, ...]:
    lk = cfg.links[k]
    n = lk.n_modes
    L = lk.L
    xs, ws = _gauss(L, panels=8 * n + 8)
    phi, dphi, beta = mode_shapes(xs, L, n)
    S = np.vstack([np.ones_like(xs), xs, phi])
    dS = np.vstack([np.zeros_like(xs), np.ones_like(xs), dphi])
    Mt = lk.rhoA * (S * ws) @ S.T
    Mr = lk.rhoI * (dS * ws) @ dS.T
    K = np.zeros((n + 2, n + 2))
    Kq = lk.EI * (beta[:, None] ** 4) * ((phi * ws) @ phi.T)
    K[2:, 2:] = 0.5 * (Kq + Kq.T)
    phiL, dphiL, _ = mode_shapes(np.array([L]), L, n)
    cw = np.concatenate([[1.0, L], phiL[:, 0]])
    cpsi = np.concatenate([[0.0, 1.0], dphiL[:, 0]])
    u_tr = np.zeros(n + 2)
    u_tr[0] = 1.0
    u_rot = np.zeros(n + 2)
    u_rot[1] = 1.0
    names = [f"mode{i}.q" for i in range(1, n + 1)]
    return Mt + Mr, Mt, K, u_tr, u_rot, cw, cpsi, names


def link_body(cfg: ArmConfig, k: int) -> LinkBody:
    """The :class:`LinkBody` of link ``k`` (0-based) of a resolved arm."""
    build = _fe_full if cfg.discretisation == "fe" else _am_full
    M, Mt, K, u_tr, u_rot, cw_f, cpsi_f, names = build(cfg, k)
    M = M.copy()
    Mt = Mt.copy()
    last = k == cfg.n_links - 1
    m_tip = cfg.payload_mass if last else cfg.joints[k + 1].m_hub
    J_tip = cfg.payload_inertia if last else cfg.joints[k + 1].J_stator
    Mt += m_tip * np.outer(cw_f, cw_f)
    M += m_tip * np.outer(cw_f, cw_f) + J_tip * np.outer(cpsi_f, cpsi_f)
    # the rotor turns with the link's root tangent: it adds to J only
    J = float(u_rot @ M @ u_rot) + cfg.joints[k].J_rotor
    # a rigid link keeps only its root's translation and rotation: no elastic coordinates
    rigid = cfg.links[k].rigid
    keep = slice(2, 2) if rigid else slice(2, None)
    if rigid:
        names = []
    Me = M[keep, keep]
    Ke = K[keep, keep]
    zeta = cfg.links[k].zeta
    De = fe.modal_damping_matrix(Me, Ke, zeta, 0) if zeta > 0 and not rigid else np.zeros_like(Me)
    return LinkBody(
        L=cfg.links[k].L,
        m=float(u_tr @ Mt @ u_tr),
        sx=float(u_tr @ Mt @ u_rot),
        J=J,
        S0=(Mt @ u_tr)[keep].copy(),
        g=(M @ u_rot)[keep].copy(),
        cw=cw_f[keep].copy(),
        cpsi=cpsi_f[keep].copy(),
        Me=0.5 * (Me + Me.T),
        Mte=0.5 * (Mt[keep, keep] + Mt[keep, keep].T),
        Ke=0.5 * (Ke + Ke.T),
        De=De,
        names=names,
    )


# ---------------------------------------------------------------------------
# the chain: mass matrix, forces, energy, outputs
# ---------------------------------------------------------------------------
class ArmSystem:
    """The nonlinear equations of a resolved arm, ``x = (q, q', i)``.

    ``q`` are the independent coordinates that move: ``theta_k`` of joints that are not
    locked and every link's elastic coordinates ``e_k``; ``i`` the armature currents of
    voltage-driven joints with ``La_k > 0``.

    Parameters
    ----------
    cfg : ArmConfig
        The resolved parameters (:func:`flexlink.models.arm_params.resolve_arm`).
    """

    def __init__(self, cfg: ArmConfig):
        self.cfg = cfg
        n = cfg.n_links
        self.n = n
        self.bodies = [link_body(cfg, k) for k in range(n)]
        self.i_theta: list[int] = []
        self.e_idx: list[np.ndarray] = []
        pos = 0
        for b in self.bodies:
            self.i_theta.append(pos)
            self.e_idx.append(np.arange(pos + 1, pos + 1 + b.ne))
            pos += 1 + b.ne
        nz = pos
        self.nz = nz
        # absolute frame angles are linear in z: phi = Phi z
        Phi = np.zeros((n, nz))
        for k in range(n):
            if k > 0:
                Phi[k] = Phi[k - 1]
                Phi[k, self.e_idx[k - 1]] += self.bodies[k - 1].cpsi
            Phi[k, self.i_theta[k]] += 1.0
        self.Phi = Phi
        locked = [self.i_theta[k] for k in range(n) if cfg.joints[k].joint == "locked"]
        self.free = np.array([i for i in range(nz) if i not in locked], dtype=int)
        self.nq = len(self.free)
        self.z_pose = np.zeros(nz)
        for k in range(n):
            self.z_pose[self.i_theta[k]] = cfg.joints[k].q
        # stiffness, damping (modal, joint friction, back-emf of La = 0 voltage drives)
        Kz = np.zeros((nz, nz))
        Dz = np.zeros((nz, nz))
        for k, b in enumerate(self.bodies):
            ix = np.ix_(self.e_idx[k], self.e_idx[k])
            Kz[ix] = b.Ke
            Dz[ix] = b.De
            jk = cfg.joints[k]
            if jk.joint != "locked":
                Dz[self.i_theta[k], self.i_theta[k]] += jk.b
                if jk.joint == "driven" and jk.drive == "voltage" and jk.La == 0:
                    Dz[self.i_theta[k], self.i_theta[k]] += jk.torque_gain * jk.Kg * jk.km / jk.Rm
        self.Kz = Kz
        self.Dz = Dz
        # inputs: one per driven joint; F maps inputs (and currents) to joint torques
        self.inputs: list[str] = []
        self.input_joint: list[int] = []
        self.current_joint: list[int] = []
        F = []
        Fi = []
        for k, jk in enumerate(cfg.joints):
            if jk.joint != "driven":
                continue
            self.inputs.append(f"{jk.input_name_base}_{k + 1}")
            self.input_joint.append(k)
            col = np.zeros(nz)
            if jk.drive == "torque":
                col[self.i_theta[k]] = 1.0
            elif jk.drive == "current":
                col[self.i_theta[k]] = jk.torque_gain
            elif jk.La == 0:
                col[self.i_theta[k]] = jk.torque_gain / jk.Rm
            else:
                self.current_joint.append(k)
                ci = np.zeros(nz)
                ci[self.i_theta[k]] = jk.torque_gain
                Fi.append(ci)
            F.append(col)
        self.F = np.array(F).T if F else np.zeros((nz, 0))
        self.Fi = np.array(Fi).T if Fi else np.zeros((nz, 0))
        self.ni = len(self.current_joint)
        self.nx = 2 * self.nq + self.ni
        self.g = cfg.g
        self._precompute()

    # -- names ----------------------------------------------------------------
    def coordinate_names(self) -> list[str]:
        """Names of ``z`` (all coordinates, locked ones included)."""
        out = []
        for k, b in enumerate(self.bodies):
            out.append(f"theta_{k + 1}")
            out.extend(f"link{k + 1}.{nm}" for nm in b.names)
        return out

    def state_names(self) -> list[str]:
        """Names of ``x = (q, q', i)``."""
        z = self.coordinate_names()
        q = [z[i] for i in self.free]
        qd = [("d" + nm) if nm.startswith("theta_") else nm + "_dot" for nm in q]
        return q + qd + [f"motor{k + 1}.i" for k in self.current_joint]

    def output_names(self) -> list[str]:
        n = self.n
        r = range(1, n + 1)
        return (
            [f"theta_{k}" for k in r]
            + [f"w_tip_{k}" for k in r]
            + [f"alpha_{k}" for k in r]
            + ["x_tip", "y_tip"]
            + [f"dtheta_{k}" for k in r]
        )

    # -- kinematics and dynamics ------------------------------------------------
    def _z(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = self.z_pose.copy()
        zd = np.zeros(self.nz)
        z[self.free] = x[: self.nq]
        zd[self.free] = x[self.nq : 2 * self.nq]
        return z, zd

    def _precompute(self) -> None:
        """Constant arrays of the reduced form ``M(z) = M_c + Y^T G(z) Y``.

        ``Y`` (``3n x nz``, constant) stacks the rows that carry all configuration
        dependence: the frame angles ``phi = P z``, the tip deflections ``CW z`` and the
        first moments ``S0 z`` of every link. ``M_c`` (constant) holds the elastic blocks
        ``Me``, the links' ``J`` and ``g`` couplings; ``G(z)`` is a small ``3n x 3n`` matrix
        of scalar products of per-link 2-vectors (module docstring), so the mass matrix,
        its solves (Woodbury, :mod:`flexlink.models.arm_sim`) and the forces cost
        ``O(nz n)`` per evaluation plus one constant ``nz x nz`` product.
        """
        n, nz = self.n, self.nz
        bodies = self.bodies
        self._S0z = np.zeros((n, nz))
        self._CWz = np.zeros((n, nz))
        self._Gz = np.zeros((n, nz))
        self._Lind = np.zeros((n, nz))
        self._Mtez = np.zeros((nz, nz))
        Mc = np.zeros((nz, nz))
        for k, b in enumerate(bodies):
            ek = self.e_idx[k]
            self._S0z[k, ek] = b.S0
            self._CWz[k, ek] = b.cw
            self._Gz[k, ek] = b.g
            self._Lind[k, ek] = 1.0
            self._Mtez[np.ix_(ek, ek)] = b.Mte
            Mc[np.ix_(ek, ek)] = b.Me
        self._m = np.array([b.m for b in bodies])
        self._sx = np.array([b.sx for b in bodies])
        self._L = np.array([b.L for b in bodies])
        self._J = np.array([b.J for b in bodies])
        P = self.Phi
        Mc += P.T @ (self._J[:, None] * P) + P.T @ self._Gz + self._Gz.T @ P
        self._Mconst = Mc
        self._Y = np.vstack([P, self._CWz, self._S0z])
        # [Y; Mte] z in one product: phi, cw.e, S0.e and Mte e of every link
        self._YM = np.vstack([self._Y, self._Mtez])
        # mu[i, j] = mass of the links beyond both i and j; T[i, k] = 1 for i < k; tiled
        # over the (P, CW, S0) blocks of Y (the zero rows of U and V pick what applies)
        tri = np.triu(np.ones((n, n)), 1)
        mu = np.array([[self._m[max(i, j) + 1 :].sum() for j in range(n)] for i in range(n)])
        self._mu3 = np.tile(mu, (3, 3))
        self._T3 = np.tile(tri, (3, 3))
        self._diagP = (np.arange(n), np.arange(n))
        self._zz = np.empty((2, nz))  # rows z, z' (one contiguous [z; z'])
        self._KD = np.hstack([self.Kz, self.Dz])
        self._consts = [
            (float(b.L), float(b.sx), float(b.m), float(self.g) * float(b.m)) for b in bodies
        ]

    def _dyn(self, z: np.ndarray, zd: np.ndarray) -> tuple:
        """``G(z)`` of ``M = M_c + Y^T G Y``, the forces ``f(z, z')`` without inputs, and the
        tip point ``R`` and the per-link 2-vectors ``A J ubar``, ``e_y`` of its rows.

        The per-body expressions of the module docstring for every link: the few scalars
        per link run as plain floating-point code (numpy's per-call cost would dominate at
        this size), the ``nz``-sized products as array operations. The chain's ``B_R,k``
        and ``gamma_k`` are exclusive cumulative sums of per-link increments, so
        ``B_R^T m B_R`` and ``B_R^T W`` collapse to the constant weights ``mu`` (mass
        beyond both links) and ``T`` (link order) times scalar products of ``U`` and ``V``.
        """
        n = self.n
        zz = self._zz
        zz[0] = z
        zz[1] = zd
        yzm = self._YM @ zz.T
        Mtez = yzm[3 * n :, 0]
        eM = (self._Lind @ (z[:, None] * yzm[3 * n :])).tolist()  # e.Mte.e, e.Mte.e'
        y = yzm[: 3 * n].tolist()
        g = self.g
        cos, sin = math.cos, math.sin
        # W rows (P, CW, S0 blocks of Y) = [U | V]: U = (A J ubar; e_y; 0), V = (A J u; 0; e_y)
        W = [[0.0] * 4 for _ in range(3 * n)]
        w2s = [0.0] * n
        rR = [(0.0, 0.0)] * n
        rphi = [0.0] * n
        fy = [0.0] * (3 * n)
        g0 = g1 = 0.0  # gamma_k: the chain acceleration at link k's root
        R0 = R1 = 0.0
        for k, (L, sx, m, gm) in enumerate(self._consts):
            phi, w = y[k]
            cwe, cwed = y[n + k]
            s0e, s0ed = y[2 * n + k]
            c, s = cos(phi), sin(phi)
            w2 = w * w
            w2s[k] = w2
            Wk = W[k]
            Wk[0], Wk[1] = -c * cwe - s * L, -s * cwe + c * L
            Wk[2], Wk[3] = -c * s0e - s * sx, -s * s0e + c * sx
            W[n + k][0], W[n + k][1] = -s, c
            W[2 * n + k][2], W[2 * n + k][3] = -s, c
            a = -w2 * sx - 2.0 * w * s0ed
            bb = -w2 * s0e
            rR[k] = (-m * g0 - (c * a - s * bb), -m * g1 - (s * a + c * bb) - gm)
            rphi[k] = -2.0 * w * eM[k][1] - (Wk[2] * g0 + Wk[3] * g1)
            eyg = -s * g0 + c * g1
            if g:
                rphi[k] -= g * (sx * c - s0e * s)
                eyg += g * c
            fy[2 * n + k] = -eyg
            Aub0, Aub1 = c * L - s * cwe, s * L + c * cwe
            R0 += Aub0
            R1 += Aub1
            k2 = -2.0 * w * cwed
            g0 += -w2 * Aub0 + k2 * c
            g1 += -w2 * Aub1 + k2 * s
        # B_R^T rR: the forces of every link beyond k (a reversed running sum)
        s0 = s1 = 0.0
        for k in range(n - 1, -1, -1):
            Wk = W[k]
            fy[k] = Wk[0] * s0 + Wk[1] * s1 + rphi[k]
            fy[n + k] = W[n + k][0] * s0 + W[n + k][1] * s1
            s0 += rR[k][0]
            s1 += rR[k][1]
        Wa = np.array(W)
        U, V = Wa[:, :2], Wa[:, 2:]
        H = self._T3 * (U @ V.T)
        G = self._mu3 * (U @ U.T) + H + H.T
        G[self._diagP] += [e[0] for e in eM]
        fw = np.array(fy + w2s)
        f = self._Y.T @ fw[: 3 * n] + (self._Lind.T @ fw[3 * n :]) * Mtez
        f -= self._KD @ zz.ravel()
        return G, f, (np.array((R0, R1)), Wa[:n, :2], Wa[n : 2 * n, :2])

    def _chain(self, z: np.ndarray, zd: np.ndarray, *, need_mass: bool = True) -> tuple:
        """Mass matrix ``M(z)``, forces ``f(z, z')`` without inputs, the tip point and its
        rows over ``z`` (``x_tip, y_tip = R``, ``dR/dz = B_R``)."""
        G, f, (R, AJub, ey) = self._dyn(z, zd)
        M = self._Mconst + self._Y.T @ G @ self._Y if need_mass else None
        BR = AJub.T @ self.Phi + ey.T @ self._CWz
        return M, f, R, BR

    def _currents_torque(self, x: np.ndarray) -> np.ndarray:
        if not self.ni:
            return np.zeros(self.nz)
        return self.Fi @ x[2 * self.nq :]

    def rhs(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``x' = f(x, u)``."""
        z, zd = self._z(x)
        M, f, _, _ = self._chain(z, zd)
        f = f + self.F @ u + self._currents_torque(x)
        fr = self.free
        qdd = np.linalg.solve(M[np.ix_(fr, fr)], f[fr])
        out = np.empty(self.nx)
        out[: self.nq] = x[self.nq : 2 * self.nq]
        out[self.nq : 2 * self.nq] = qdd
        if self.ni:
            out[2 * self.nq :] = self._current_rates(x, u, zd)
        return out

    def _current_rates(self, x: np.ndarray, u: np.ndarray, zd: np.ndarray) -> np.ndarray:
        cur = x[2 * self.nq :]
        out = np.empty(self.ni)
        for j, k in enumerate(self.current_joint):
            jk = self.cfg.joints[k]
            V = u[self.input_joint.index(k)]
            out[j] = (V - jk.Rm * cur[j] - jk.km * jk.Kg * zd[self.i_theta[k]]) / jk.La
        return out

    def mass_matrix(self, x: np.ndarray) -> np.ndarray:
        """``M(q)`` over the free coordinates."""
        z, zd = self._z(x)
        M = self._chain(z, zd * 0.0)[0]
        return M[np.ix_(self.free, self.free)]

    def energy(self, x: np.ndarray) -> float:
        """Kinetic + elastic + gravitational (+ magnetic) energy; gravity's zero at the base."""
        z, zd = self._z(x)
        M = self._chain(z, zd * 0.0)[0]
        E = 0.5 * float(zd @ M @ zd) + 0.5 * float(z @ self.Kz @ z)
        if self.g:
            E += self.g * self._gravity_height(z)
        for j, k in enumerate(self.current_joint):
            E += 0.5 * self.cfg.joints[k].La * float(x[2 * self.nq + j]) ** 2
        return E

    def _gravity_height(self, z: np.ndarray) -> float:
        """``sum m_k y_cg,k`` (kg m): the mass-weighted height of every body."""
        phi = self.Phi @ z
        Ry = 0.0
        out = 0.0
        for k, b in enumerate(self.bodies):
            e = z[self.e_idx[k]]
            c, s = math.cos(phi[k]), math.sin(phi[k])
            s0e = float(b.S0 @ e)
            out += b.m * Ry + b.sx * s + s0e * c
            Ry += b.L * s + float(b.cw @ e) * c
        return out

    def outputs(self, x: np.ndarray) -> np.ndarray:
        """``theta_k, w_tip_k, alpha_k, x_tip, y_tip, dtheta_k`` at state ``x``."""
        z, zd = self._z(x)
        _, _, R, _ = self._chain(z, zd, need_mass=False)
        return self._outputs_from(z, zd, R)

    def _outputs_from(self, z: np.ndarray, zd: np.ndarray, R: np.ndarray) -> np.ndarray:
        th = np.array([z[i] for i in self.i_theta])
        wt = np.array([float(b.cw @ z[self.e_idx[k]]) for k, b in enumerate(self.bodies)])
        al = wt / np.array([b.L for b in self.bodies])
        dth = np.array([zd[i] for i in self.i_theta])
        out = np.concatenate([th, wt, al, R, dth])
        return out

    # -- operating point and linearisation --------------------------------------
    def initial_state(self, x0: Mapping[str, float] | None = None) -> np.ndarray:
        """At rest and undeflected at the pose; ``x0`` overrides ``theta_k``/``dtheta_k``."""
        x = np.zeros(self.nx)
        x[: self.nq] = self.z_pose[self.free]
        names = self.state_names()
        idx = {nm: i for i, nm in enumerate(names)}
        for name, val in (x0 or {}).items():
            if name not in idx:
                m = name.rsplit("_", 1)
                if len(m) == 2 and m[1].isdigit() and m[0] in ("theta", "dtheta"):
                    k = int(m[1])
                    if not 1 <= k <= self.n:
                        raise ParameterError(
                            f"--x0 {name}: joint {k} does not exist (n_links = {self.n})"
                        )
                    raise ParameterError(
                        f"--x0 {name}: joint {k} is locked (its angle is the pose q_{k})"
                    )
                raise ParameterError(
                    f"--x0 {name}: not a state of the arm; states: {', '.join(names)}"
                )
            x[idx[name]] = float(val)
        return x

    def static_equilibrium(self) -> tuple[np.ndarray, np.ndarray]:
        """``(x0, u0)``: at rest at the pose, links deflected by gravity, driven joints held.

        Without gravity the undeflected pose with ``u0 = 0``. With gravity, Newton on the
        elastic coordinates (joint angles fixed); ``u0`` holds the driven joints (free
        joints are not held: the pose is then not an equilibrium).
        """
        x = self.initial_state()
        u0 = np.zeros(len(self.inputs))
        if not self.g:
            return x, u0
        z = self.z_pose.copy()
        eall = np.concatenate(self.e_idx)
        zero = np.zeros(self.nz)
        for _ in range(30 if eall.size else 0):
            f = self._chain(z, zero, need_mass=False)[1]
            r = f[eall]
            h = 1e-7
            Jm = np.empty((eall.size, eall.size))
            for j, i in enumerate(eall):
                zp = z.copy()
                zp[i] += h
                zm = z.copy()
                zm[i] -= h
                Jm[:, j] = (
                    self._chain(zp, zero, need_mass=False)[1][eall]
                    - self._chain(zm, zero, need_mass=False)[1][eall]
                ) / (2 * h)
            step = np.linalg.solve(Jm, -r)
            z[eall] += step
            if np.max(np.abs(step)) < 1e-14 * max(1.0, np.max(np.abs(z[eall]))):
                break
        f = self._chain(z, zero, need_mass=False)[1]
        x[: self.nq] = z[self.free]
        for j, k in enumerate(self.input_joint):
            jk = self.cfg.joints[k]
            tau = -f[self.i_theta[k]]  # the torque that holds joint k
            if jk.drive == "torque":
                u0[j] = tau
            elif jk.drive == "current":
                u0[j] = tau / jk.torque_gain
            else:  # at rest: V = Rm i
                u0[j] = tau * jk.Rm / jk.torque_gain
                if k in self.current_joint:
                    x[2 * self.nq + self.current_joint.index(k)] = tau / jk.torque_gain
        return x, u0

    def linearize(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """``A, B, C, D`` about :meth:`static_equilibrium` (deviation variables)."""
        x0, u0 = self.static_equilibrium()
        nq, ni, fr = self.nq, self.ni, self.free
        z0, zd0 = self._z(x0)
        M, f0, R, BR = self._chain(z0, zd0)
        Mf = M[np.ix_(fr, fr)]
        lu = sla.cho_factor(Mf)
        nx = self.nx
        A = np.zeros((nx, nx))
        A[:nq, nq : 2 * nq] = np.eye(nq)
        if self.g:
            # position derivatives of M^-1 (gravity + elastic + held input): central
            # differences of the position-only acceleration (gravity loads, and M when the
            # pose is not an equilibrium)
            def acc(q: np.ndarray) -> np.ndarray:
                xx = x0.copy()
                xx[:nq] = q
                xx[nq : 2 * nq] = 0.0
                return self.rhs(0.0, xx, u0)[nq : 2 * nq]

            h = 1e-6
            for j in range(nq):
                qp = x0[:nq].copy()
                qp[j] += h
                qm = x0[:nq].copy()
                qm[j] -= h
                A[nq : 2 * nq, j] = (acc(qp) - acc(qm)) / (2 * h)
        else:
            A[nq : 2 * nq, :nq] = -sla.cho_solve(lu, self.Kz[np.ix_(fr, fr)])
        A[nq : 2 * nq, nq : 2 * nq] = -sla.cho_solve(lu, self.Dz[np.ix_(fr, fr)])
        B = np.zeros((nx, len(self.inputs)))
        if self.F.shape[1]:
            B[nq : 2 * nq] = sla.cho_solve(lu, self.F[fr])
        if ni:
            A[nq : 2 * nq, 2 * nq :] = sla.cho_solve(lu, self.Fi[fr])
            for j, k in enumerate(self.current_joint):
                jk = self.cfg.joints[k]
                A[2 * nq + j, 2 * nq + j] = -jk.Rm / jk.La
                col = int(np.where(fr == self.i_theta[k])[0][0])
                A[2 * nq + j, nq + col] = -jk.km * jk.Kg / jk.La
                B[2 * nq + j, self.input_joint.index(k)] = 1.0 / jk.La
        # outputs
        n = self.n
        ny = 4 * n + 2
        Cz = np.zeros((ny, self.nz))  # position part over z
        Czd = np.zeros((ny, self.nz))
        for k, b in enumerate(self.bodies):
            Cz[k, self.i_theta[k]] = 1.0
            Cz[n + k, self.e_idx[k]] = b.cw
            Cz[2 * n + k, self.e_idx[k]] = b.cw / b.L
            Czd[3 * n + 2 + k, self.i_theta[k]] = 1.0
        Cz[3 * n : 3 * n + 2] = BR
        C = np.zeros((ny, nx))
        C[:, :nq] = Cz[:, fr]
        C[:, nq : 2 * nq] = Czd[:, fr]
        D = np.zeros((ny, len(self.inputs)))
        y0 = self._outputs_from(z0, zd0, R)
        resid = self.rhs(0.0, x0, u0)
        scale = max(1.0, self.g)
        op = {
            "x0": x0,
            "u0": u0,
            "y0": y0,
            "equilibrium": bool(np.max(np.abs(resid), initial=0.0) < 1e-6 * scale),
        }
        return A, B, C, D, op


# ---------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------
class ArmModel(Model):
    """The ``arm`` model (see module docstring); :attr:`system` holds the nonlinear equations."""

    def __init__(self, cfg: ArmConfig):
        super().__init__("arm", cfg.values, description=SPEC_DESCRIPTION)
        self.cfg = cfg
        self._system: ArmSystem | None = None

    @property
    def system(self) -> ArmSystem:
        """The nonlinear equations (:class:`ArmSystem`, built on demand)."""
        if self._system is None:
            self._system = ArmSystem(self.cfg)
        return self._system

    def link_inertia(self, k: int = 1) -> float:
        """Rigid-body inertia about joint ``k`` (1-based) of link ``k`` and all it carries,
        at the pose ``q_k``, joint ``k``'s own rotor excluded (kg m²).

        This is the ``J_s`` of ``K_s = J_s ω²`` when link ``k`` rings with its hub held:
        the link's ``∫ rhoA x² + rhoI``, its tip mass and stator, and every outboard link,
        hub, rotor and the payload by the parallel-axis rule (``J_j + m_j |d|² + 2 s_j d·e_j``
        with ``d`` from joint ``k`` to link ``j``'s root and ``e_j`` its direction).

        Examples
        --------
        >>> from flexlink.models.registry import load_model
        >>> round(load_model("arm", {"params": "deluca"}).link_inertia(2), 6)
        0.033833
        """
        cfg = self.cfg
        if not (isinstance(k, int) and 1 <= k <= cfg.n_links):
            raise ParameterError(f"link {k!r} does not exist: the arm has {cfg.n_links} link(s)")
        phi = 0.0  # absolute direction of link j's root tangent, relative to link k's
        d = np.zeros(2)
        J = 0.0
        for j in range(k - 1, cfg.n_links):
            if j > k - 1:
                phi += cfg.joints[j].q
            body = link_body(cfg, j)
            e = np.array([np.cos(phi), np.sin(phi)])
            Jj = body.J - (cfg.joints[j].J_rotor if j == k - 1 else 0.0)
            J += Jj + body.m * float(d @ d) + 2.0 * body.sx * float(d @ e)
            d = d + body.L * e
        return float(J)

    def _build_linear(self) -> LinearModel:
        sysm = self.system
        A, B, C, D, op = sysm.linearize()
        roles = {"hub_angle_output": "theta_1", "tip_deflection_output": "alpha_1"}
        if self.cfg.joints[0].joint != "locked":
            roles["hub_angle"] = "theta_1"
        n_rigid = sum(1 for j in self.cfg.joints if j.joint != "locked")
        return LinearModel(
            A,
            B,
            C,
            D,
            states=sysm.state_names(),
            inputs=list(sysm.inputs),
            outputs=sysm.output_names(),
            name="arm",
            roles=roles,
            meta={
                "operating_point": {
                    k: np.asarray(v).tolist() if k != "equilibrium" else v for k, v in op.items()
                },
                "n_rigid": n_rigid,
                "discretisation": self.cfg.discretisation,
                "n_links": self.cfg.n_links,
            },
        )


SPEC_DESCRIPTION = (
    "Planar serial chain of 1-6 flexible links (floating frames, FE or assumed modes) with "
    "full nonlinear rigid-body coupling; params = deluca | 2dsfl | thesis"
)


@dataclass(frozen=True)
class ArmSpec(ModelSpec):
    """:class:`ModelSpec` whose ``load`` takes ``NAME_k`` link/joint parameters."""

    def load(self, overrides: Mapping[str, Any] | None = None) -> Model:
        return self.build(dict(overrides or {}))


def _build(overrides: dict[str, Any]) -> Model:
    return ArmModel(resolve_arm(overrides))


SPEC = ArmSpec(
    name="arm",
    description=SPEC_DESCRIPTION,
    parameters=arm_parameters(),
    build=_build,
)


def pose_map(
    sets: Mapping[str, Any] | None = None,
    *,
    joint: int = 2,
    angles: Any = None,
    n: int = 2,
) -> dict[str, Any]:
    """The first ``n`` natural frequencies of the arm linearised at each angle of ``joint``.

    The pose map of issue 10 (first two frequencies against the elbow angle 0 ... 180 deg)
    as data. Rigid-body modes (driven or free joints without feedback, ``omega_n = 0``)
    are left out: ``omega_k`` are the flexible modes, lowest first, from the eigenvalues
    of the linearisation (``|lambda|``, the undamped frequency when ``zeta = 0``).

    Parameters
    ----------
    sets : mapping, optional
        The arm's parameters (``--set`` values); default De Luca's arm.
    joint : int, default 2
        The joint (1-based) whose pose ``q_joint`` is swept.
    angles : array_like, optional
        Angles (rad); default 0 ... 180 deg in 5 deg steps.
    n : int, default 2

    Returns
    -------
    dict
        ``{"joint": k, "angle_deg": [...], "omega": [[omega_1, ..., omega_n], ...]}``
        (rad/s, one row per angle) and ``"sets"``.

    Examples
    --------
    >>> m = pose_map({"N": 2}, angles=[0.0, np.pi / 2])
    >>> m["angle_deg"], len(m["omega"][0])
    ([0.0, 90.0], 2)
    """
    base = dict(sets or {})
    cfg = resolve_arm(base)
    if not 1 <= int(joint) <= cfg.n_links:
        raise ParameterError(f"pose_map: joint {joint} does not exist (n_links = {cfg.n_links})")
    if n < 1:
        raise ParameterError(f"pose_map: n must be at least 1, got {n}")
    qs = np.deg2rad(np.arange(0.0, 180.0 + 1e-9, 5.0)) if angles is None else angles
    qs = np.asarray(qs, float).reshape(-1)
    rows = []
    for q in qs:
        A = ArmSystem(resolve_arm({**base, f"q_{int(joint)}": float(q)})).linearize()[0]
        ev = np.linalg.eigvals(A)
        scale = float(np.max(np.abs(ev))) if ev.size else 1.0
        osc = np.sort(np.abs(ev[ev.imag > 1e-7 * scale]))
        if osc.size < n:
            raise ParameterError(f"pose_map: the arm has {osc.size} flexible modes, asked for {n}")
        rows.append([float(w) for w in osc[:n]])
    return {
        "joint": int(joint),
        "angle_deg": [float(np.rad2deg(q)) for q in qs],
        "omega": rows,
        "sets": base,
    }
