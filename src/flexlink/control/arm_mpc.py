"""MPC with hard limits for the nonlinear ``arm`` (issue 12's rules), solved by OSQP.

The prediction model is :class:`~flexlink.control.arm.ArmLQR`'s design model: the arm
linearised at the target pose, modally truncated below half the Nyquist rate
(:func:`~flexlink.control.arm.reduce_arm`) and ZOH-discretised at the sample period
(``z⁺ = Φ z + Γ ũ``, ``z = T (x − x*)``, ``ũ = u − u*``). At every sample:

.. code-block:: text

    min  Σ_{k=0}^{N-1} (z_k' Q z_k + ũ_k' R ũ_k) dt + z_N' S z_N + Σ_k (ρ₁ s_k + ρ₂ s_k²)
    s.t. z_{k+1} = Φ z_k + Γ ũ_k,  z_0 = T (x − x*)
         |u*_j + ũ_{k,j}| ≤ u_max,j                       (hard, every input j)
         |α*_l + C_α,l z_k| ≤ α_max + s_k,  s_k ≥ 0       (k = 1..N, every link l, softened)

with ``(Q, R)`` the LQR's Bryson weights and ``S`` its Riccati solution, so without
active constraints the first move is exactly the LQR's ``u* − K (x − x*)``. Condensed
(the inputs and slacks are the variables), set up once; each sample updates the
linear cost and the bounds and warm-starts from the previous plan shifted by one
sample. Each sample first solves the hard problem (``s = 0``) on an OSQP instance of
its own without the slack variables; only if it is infeasible or does not converge the
softened one. Both are solved in whitened inputs ``v = L' ũ`` (``L L' = P``, the
Cholesky factor of the condensed Hessian), so OSQP sees the identity as Hessian: on the
condensed inputs themselves its ADMM iterations crawl against the dense deflection
rows (with a 1° limit, 20,000 iterations on some samples and "solved inaccurate"
first moves 2 N m from the optimum; whitened: at most a few hundred iterations and
the optimum, tested against scipy's SLSQP). Softening: an exact L1 penalty ``ρ₁`` (default 1e4 per rad and sample,
``SOFT_L1`` of :mod:`flexlink.control.mpc`) plus ``ρ₂`` (1e2) on the deflection slack,
so the QP always has a solution; a sample whose plan needs the slack is counted in
``softened_samples``. If OSQP fails the next move of the previous plan is applied
(``fallback_samples``). The returned command is projected on the input box (a change
of at most the solver tolerance); ``clamped_samples`` counts the samples where the
projection moved it by more than ``1e3 eps`` (0 when the limits are feasible).

The plant is the nonlinear arm (full-state feedback); the deflection limit holds on
the prediction model, and the nonlinear arm's ``|α_k|`` is reported as measured.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import DesignError
from ..sim.controller import Controller
from .arm import ArmLQR, _input_scale
from .mpc import SOFT_L1, SOFT_L2

__all__ = ["ArmMPC"]


class ArmMPC(Controller):
    """Linear MPC with hard input limits and softened deflection limits (module docstring).

    Parameters
    ----------
    sets, targets : mapping
        As :class:`~flexlink.control.arm.ArmLQR`.
    horizon : int, default 50
        Prediction horizon (samples).
    u_max : float or sequence, optional
        Hard limit of each ``|u_k|`` in the input's unit; default the Bryson input scale
        (1 A current, 10 V voltage, 5 N m torque).
    alpha_max : float or None, default 10° (rad)
        Limit of every link's ``|alpha_k|`` (softened); ``None``: no deflection limit.
    R : float, optional
        Input weight ``R = r I``, as for the LQR (default Bryson's).
    dt : float, default 1e-3
        Sample period (s).
    soft_l1, soft_l2 : float
        Slack penalties (per rad and sample).
    eps : float, default 1e-6
        OSQP's absolute and relative tolerance (then polished).
    """

    kind = "mpc"

    def __init__(
        self,
        sets: Mapping[str, Any],
        targets: Mapping[str, float],
        *,
        horizon: int = 50,
        u_max: Any = None,
        alpha_max: float | None = math.radians(10.0),
        R: Any = None,  # noqa: N803
        dt: float = 1e-3,
        soft_l1: float = SOFT_L1,
        soft_l2: float = SOFT_L2,
        eps: float = 1e-6,
        max_iter: int = 20000,
        omega_max: float | None = None,
    ) -> None:
        import osqp

        if int(horizon) < 2:
            raise DesignError(f"MPC horizon must be >= 2 samples, got {horizon}")
        if alpha_max is not None and not (math.isfinite(alpha_max) and alpha_max > 0):
            raise DesignError(f"MPC alpha_max must be > 0, got {alpha_max}")
        if not (soft_l1 > 0 and soft_l2 >= 0):
            raise DesignError("MPC softening penalties must be positive")
        lqr = ArmLQR(sets, targets, R=R, dt=dt, omega_max=omega_max)
        self.lqr = lqr
        cfg = lqr.model.cfg
        joints = [cfg.joints[int(nm.rpartition("_")[2]) - 1] for nm in lqr.outputs]
        if u_max is None:
            u_max = [_input_scale(j) for j in joints]
        self.u_max = np.broadcast_to(np.asarray(u_max, float), (len(joints),)).copy()
        if not np.all(np.isfinite(self.u_max) & (self.u_max > 0)):
            raise DesignError(f"MPC u_max must be > 0, got {u_max}")
        self.u_star = lqr.u_star
        if np.any(np.abs(self.u_star) >= self.u_max):
            raise DesignError(
                f"holding the target pose needs inputs {self.u_star.tolist()}, beyond u_max "
                f"{self.u_max.tolist()}"
            )
        self.alpha_max = None if alpha_max is None else float(alpha_max)
        self.soft_l1, self.soft_l2, self.eps = float(soft_l1), float(soft_l2), float(eps)
        self.horizon = N = int(horizon)
        red = lqr.reduction
        names = list(lqr.lin.outputs)
        a_idx = [i for i, nm in enumerate(names) if nm.startswith("alpha_")]
        self.c_alpha = red.C[a_idx]
        s = lqr.model.system
        out_names = s.output_names()
        y_star = np.asarray(s.outputs(lqr.x_star), float)
        self.alpha_star = np.array([y_star[out_names.index(names[i])] for i in a_idx])
        self.Phi, self.G = lqr.Phi, lqr.G
        self.Q, self.R = lqr.Q * dt, lqr.R * dt
        self.S = lqr.S
        self.K = lqr.K
        self._build(N)
        self._solver = osqp.OSQP()
        lo, hi = self._bounds(np.zeros(self.Phi.shape[0]))
        self._solver.setup(
            self._H, self._q0(np.zeros(self.Phi.shape[0])), self._Acon, lo, hi,
            eps_abs=eps, eps_rel=eps, polishing=True, polish_refine_iter=20,
            warm_starting=True, verbose=False, max_iter=max_iter, check_termination=5,
        )  # fmt: skip
        # the hard problem (deflection limits without slack) first, on an instance of its
        # own without the slack variables (as in flexlink.control.mpc); the softened one
        # above only when the hard one is infeasible or does not converge
        self._hard = None
        if self._ns:
            self._hard = osqp.OSQP()
            hlo, hhi = self._hard_bounds(lo, hi)
            self._hard.setup(
                sp.identity(self._nu, format="csc"), np.zeros(self._nu), self._Ahard,
                hlo, hhi, eps_abs=eps, eps_rel=eps, polishing=False, warm_starting=True,
                verbose=False, max_iter=max_iter, check_termination=5,
            )  # fmt: skip
        self.x_star = lqr.x_star
        self.inputs = lqr.inputs
        self.outputs = lqr.outputs
        self.references = lqr.references
        self.dt = dt
        self.model = lqr.model
        self.targets = lqr.targets
        self.closed_loop_poles = lqr.closed_loop_poles
        self.reset(np.zeros(0), np.zeros(0))

    # -- the condensed QP ---------------------------------------------------------------
    def _build(self, N: int) -> None:
        Phi, G, Q, R, S = self.Phi, self.G, self.Q, self.R, self.S
        n, m = G.shape
        Sx = np.zeros((N * n, n))
        Su = np.zeros((N * n, N * m))
        Pk = np.eye(n)
        blocks = [G]
        for _ in range(N - 1):
            blocks.append(Phi @ blocks[-1])
        for k in range(N):  # z_{k+1} = Φ^{k+1} z_0 + Σ_j Φ^{k-j} Γ ũ_j
            Pk = Phi @ Pk
            Sx[k * n : (k + 1) * n] = Pk
            for j in range(k + 1):
                Su[k * n : (k + 1) * n, j * m : (j + 1) * m] = blocks[k - j]
        import scipy.linalg as sla

        Qbar = sla.block_diag(*([Q] * (N - 1) + [S]))
        H = Su.T @ Qbar @ Su + np.kron(np.eye(N), R)
        P = H + H.T  # OSQP's 1/2 ũ' P ũ with P = 2 H
        # whitened inputs v = L' ũ (L L' = P): the QP's Hessian in v is the identity
        L = np.linalg.cholesky(P)
        self._Lt = L.T
        self._LiT = sla.solve_triangular(L, np.eye(N * m), lower=True).T  # ũ = L^-T v
        self._F = self._LiT.T @ (2.0 * Su.T @ Qbar @ Sx)  # the linear cost in v
        na = self.c_alpha.shape[0] if self.alpha_max is not None else 0
        ns = N if na else 0
        self._nu, self._ns, self._m = N * m, ns, m
        self._H = sp.block_diag(
            [sp.identity(N * m, format="csc")] + ([2.0 * self.soft_l2 * sp.eye(ns)] if ns else []),
            format="csc",
        )
        U_of_v = sp.csc_matrix(self._LiT)  # the input rows: ũ = L^-T v
        rows = [sp.hstack([U_of_v] + ([sp.csc_matrix((N * m, ns))] if ns else []))]
        if ns:
            Ca = np.kron(np.eye(N), self.c_alpha)  # (N na) x (N n)
            self._CaSx = Ca @ Sx
            CaSu = sp.csc_matrix(Ca @ Su @ self._LiT)
            E = sp.csc_matrix(np.kron(np.eye(N), np.ones((na, 1))))  # one slack per step
            rows.append(sp.hstack([CaSu, -E]))  # α − s ≤ α_max
            rows.append(sp.hstack([CaSu, E]))  # α + s ≥ −α_max
            rows.append(sp.hstack([sp.csc_matrix((ns, N * m)), sp.eye(ns)]))  # s ≥ 0
            self._Ahard = sp.vstack([U_of_v, CaSu], format="csc")
        self._Acon = sp.vstack(rows, format="csc")

    def _q0(self, z0: np.ndarray) -> np.ndarray:
        return np.r_[self._F @ z0, self.soft_l1 * np.ones(self._ns)]

    def _bounds(self, z0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N = self.horizon
        lo = [np.tile(-self.u_max - self.u_star, N)]
        hi = [np.tile(self.u_max - self.u_star, N)]
        if self._ns:
            free = self._CaSx @ z0 + np.tile(self.alpha_star, N)
            am = self.alpha_max - 10 * self.eps
            inf = np.full(free.size, np.inf)
            lo += [-inf, -am - free, np.zeros(self._ns)]
            hi += [am - free, inf, np.full(self._ns, np.inf)]
        return np.concatenate(lo), np.concatenate(hi)

    def _hard_bounds(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The hard instance's bounds (inputs; deflection rows with both bounds) from
        those of the softened problem."""
        nu, na = self._nu, self._ns * self.c_alpha.shape[0]
        return np.r_[lo[:nu], lo[nu + na : nu + 2 * na]], np.r_[hi[:nu], hi[nu : nu + na]]

    def solve(self, z0: np.ndarray, *, shift: bool = True) -> tuple[np.ndarray, dict[str, Any]]:
        """The first move ``ũ_0`` (deviation from ``u*``) for the design state ``z0``; the
        plan kept for the next warm start is shifted by one sample (``shift=False``: as
        solved, for a next solve at the same state)."""
        z0 = np.asarray(z0, float)
        lo, hi = self._bounds(z0)
        q = self._q0(z0)
        start = self._warm_start(q)
        res = None
        if self._hard is not None:
            hlo, hhi = self._hard_bounds(lo, hi)
            self._hard.update(q=q[: self._nu], l=hlo, u=hhi)
            self._hard.warm_start(x=start[: self._nu])
            res = self._hard.solve(raise_error=False)
            if res.info.status_val == 1 and np.all(np.isfinite(res.x)):
                res.x = np.r_[res.x, np.zeros(self._ns)]  # no slack needed
            else:  # infeasible, or not converged ("solved inaccurate" is not the optimum)
                res = None
        if res is None:
            self._solver.update(q=q, l=lo, u=hi)
            self._solver.warm_start(x=start)
            res = self._solver.solve(raise_error=False)
        ok = res.info.status_val in (1, 2) and np.all(np.isfinite(res.x))
        m = self._m
        if ok:
            z = res.x
            U = self._LiT @ z[: self._nu]
            du = U[:m].copy()
            slack = float(np.max(z[self._nu :])) if self._ns else 0.0
            Sl = z[self._nu :]
            if not shift:
                self._plan = np.r_[U, Sl]
            elif self._ns:
                self._plan = np.r_[U[m:], U[-m:], Sl[1:], Sl[-1:]]
            else:
                self._plan = np.r_[U[m:], U[-m:]]
        else:
            slack = 0.0
            if self._plan is None:
                du = -self.lqr.K_design @ z0
            else:
                du = self._plan[:m].copy()
        return du, {"ok": bool(ok), "status": res.info.status, "slack": slack}

    def _warm_start(self, q: np.ndarray) -> np.ndarray:
        """The solver's start ``[v, s]``: the kept plan in whitened inputs ``v = L' ũ``,
        or without one the unconstrained optimum, which in ``v`` is ``-q`` (no slack)."""
        if self._plan is None:
            return np.r_[-q[: self._nu], np.zeros(self._ns)]
        return np.r_[self._Lt @ self._plan[: self._nu], self._plan[self._nu :]]

    # -- the Controller contract --------------------------------------------------------
    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        """Clear the counters; with the initial state ``y0``, plan from it once (when the
        loop is armed, before the first sample) so the first sample starts warm."""
        self._plan = None
        self.solve_times: list[float] = []
        self.softened_samples = 0
        self.fallback_samples = 0
        self.clamped_samples = 0
        self.events: list[dict[str, Any]] = []
        y0 = np.asarray(y0, float)
        if y0.shape == self.x_star.shape and np.all(np.isfinite(y0)):
            self.solve(self.lqr.reduction.T @ (y0 - self.x_star), shift=False)

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:  # noqa: D102
        t0 = time.perf_counter()
        z0 = self.lqr.reduction.T @ (np.asarray(y, float) - self.x_star)
        du, info = self.solve(z0)
        u = self.u_star + du
        ua = np.clip(u, -self.u_max, self.u_max)
        self.solve_times.append(time.perf_counter() - t0)
        if np.max(np.abs(ua - u)) > 1e3 * self.eps * max(1.0, float(np.max(self.u_max))):
            self.clamped_samples += 1
        if not info["ok"]:
            self.fallback_samples += 1
            self.events.append({"t": float(t), "event": "fallback", "status": info["status"]})
        elif info["slack"] > 1e-6:
            self.softened_samples += 1
            self.events.append({"t": float(t), "event": "softened", "slack_rad": info["slack"]})
        return ua

    def solve_time_stats(self) -> dict[str, float]:
        """``{"median": ..., "max": ...}`` of the per-sample solve times of the last run (s)."""
        if not self.solve_times:
            return {"median": math.nan, "max": math.nan}
        a = np.asarray(self.solve_times)
        return {"median": float(np.median(a)), "max": float(np.max(a))}

    def assumptions(self) -> dict[str, Any]:  # noqa: D102
        return {
            "feedback": "full state",
            "sensors": list(self.inputs),
            "estimator": None,
            "design_model": self.lqr.reduction.to_dict(),
            "constraints": {
                "u_max": self.u_max.tolist(),
                "alpha_max_deg": None if self.alpha_max is None else math.degrees(self.alpha_max),
                "softening": {"l1": self.soft_l1, "l2": self.soft_l2},
            },
            "horizon": self.horizon,
        }

    def to_dict(self) -> dict[str, Any]:  # noqa: D102
        return {**super().to_dict(), "horizon": self.horizon, "K_terminal": self.K.tolist(),
                "targets": self.targets}  # fmt: skip
